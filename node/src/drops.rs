//! Why inputs are dropped, and the counters: one vocabulary for the synchronizer, the live
//! pipeline, the replay and `/diagnostics`.

use std::fmt;

use sssmnet_msgs::image::ImageError;

/// Why an input did not become part of a pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DropReason {
    /// Evicted from its queue, older than the last emitted pair, or left at end of stream.
    NoPartner,
    /// Matched, but a camera_info for one side never arrived in time.
    NoCameraInfo,
    /// Left and right sizes differ, or an image's size differs from its camera_info.
    SizeMismatch,
    /// Reported by the caller: encoding the backend cannot use.
    UnsupportedEncoding,
    /// Reported by the caller: the message could not be decoded.
    Decode,
    /// Reported by the caller: replaced by a newer pair before it was processed.
    Superseded,
}

impl DropReason {
    pub const ALL: [DropReason; 6] = [
        DropReason::NoPartner,
        DropReason::NoCameraInfo,
        DropReason::SizeMismatch,
        DropReason::UnsupportedEncoding,
        DropReason::Decode,
        DropReason::Superseded,
    ];

    /// Reasons only the synchronizer counts (the others are reported to it, or counted after it).
    pub fn arises_in_synchronizer(self) -> bool {
        matches!(self, DropReason::NoPartner | DropReason::NoCameraInfo)
    }

    /// Stable snake_case name, used as a diagnostics key.
    pub fn as_str(self) -> &'static str {
        // In the order of the variants.
        const NAMES: [&str; 6] =
            ["no_partner", "no_camera_info", "size_mismatch", "unsupported_encoding", "decode", "superseded"];
        NAMES[self as usize]
    }
}

impl fmt::Display for DropReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Number of dropped inputs per reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DropCounters {
    pub no_partner: u64,
    pub no_camera_info: u64,
    pub size_mismatch: u64,
    pub unsupported_encoding: u64,
    pub decode: u64,
    pub superseded: u64,
}

impl DropCounters {
    pub fn add(&mut self, reason: DropReason, n: u64) {
        *self.slot(reason) += n;
    }

    pub fn get(&self, reason: DropReason) -> u64 {
        match reason {
            DropReason::NoPartner => self.no_partner,
            DropReason::NoCameraInfo => self.no_camera_info,
            DropReason::SizeMismatch => self.size_mismatch,
            DropReason::UnsupportedEncoding => self.unsupported_encoding,
            DropReason::Decode => self.decode,
            DropReason::Superseded => self.superseded,
        }
    }

    /// Adds counts of pairs (the backend's) as images, 2 a pair, as the input side counts.
    pub fn add_pairs(&mut self, pairs: &DropCounters) {
        for (reason, n) in pairs.iter() {
            self.add(reason, 2 * n);
        }
    }

    pub fn total(&self) -> u64 {
        DropReason::ALL.iter().map(|r| self.get(*r)).sum()
    }

    /// (reason, count) for every reason, in a fixed order.
    pub fn iter(&self) -> impl Iterator<Item = (DropReason, u64)> + '_ {
        DropReason::ALL.iter().map(move |r| (*r, self.get(*r)))
    }

    fn slot(&mut self, reason: DropReason) -> &mut u64 {
        match reason {
            DropReason::NoPartner => &mut self.no_partner,
            DropReason::NoCameraInfo => &mut self.no_camera_info,
            DropReason::SizeMismatch => &mut self.size_mismatch,
            DropReason::UnsupportedEncoding => &mut self.unsupported_encoding,
            DropReason::Decode => &mut self.decode,
            DropReason::Superseded => &mut self.superseded,
        }
    }
}

/// The one mapping of image errors (`sssmnet_msgs::image`, at reception or at conversion) to
/// drop reasons.
impl From<&ImageError> for DropReason {
    fn from(e: &ImageError) -> Self {
        match e {
            ImageError::UnsupportedEncoding { .. } => DropReason::UnsupportedEncoding,
            _ => DropReason::Decode,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sssmnet_msgs::image::validate_rgb_input;
    use sssmnet_msgs::sensor_msgs::Image;

    fn img(encoding: &str, w: u32, h: u32, step: u32, len: usize) -> Image {
        Image { width: w, height: h, step, encoding: encoding.into(), data: vec![0; len], ..Default::default() }
    }

    fn check(image: &Image) -> Result<(), DropReason> {
        validate_rgb_input(image).map_err(|e| DropReason::from(&e))
    }

    #[test]
    fn image_errors_map_to_reasons() {
        assert!(check(&img("rgb8", 4, 2, 12, 24)).is_ok());
        assert!(check(&img("mono8", 4, 2, 8, 16)).is_ok(), "row padding is fine");
        assert_eq!(check(&img("yuv422", 4, 2, 8, 16)).unwrap_err(), DropReason::UnsupportedEncoding);
        assert_eq!(check(&img("rgb8", 4, 2, 11, 24)).unwrap_err(), DropReason::Decode);
        assert_eq!(check(&img("rgb8", 4, 2, 12, 23)).unwrap_err(), DropReason::Decode);
        assert_eq!(check(&img("rgb8", 0, 2, 12, 23)).unwrap_err(), DropReason::Decode);
        // The conversion requires exactly step * height bytes; so does reception.
        assert_eq!(check(&img("rgb8", 4, 2, 12, 25)).unwrap_err(), DropReason::Decode);
    }

    #[test]
    fn names_follow_the_variants() {
        let names: Vec<&str> = DropReason::ALL.iter().map(|r| r.as_str()).collect();
        assert_eq!(
            names,
            ["no_partner", "no_camera_info", "size_mismatch", "unsupported_encoding", "decode", "superseded"]
        );
    }

    #[test]
    fn counters_add_up() {
        let mut c = DropCounters::default();
        c.add(DropReason::Decode, 2);
        c.add(DropReason::Superseded, 1);
        assert_eq!((c.get(DropReason::Decode), c.total()), (2, 3));
        assert_eq!(c.iter().filter(|(_, n)| *n > 0).count(), 2);
    }
}
