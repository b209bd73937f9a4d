//! The receiving side shared by the node and the replay: a message pushed by topic is decoded,
//! validated and synchronized, and what comes out are frame pairs for [`super::frame::prepare`]
//! and [`super::frame::infer`]. Every rejected message is counted with its reason in the
//! synchronizer's [`DropCounters`], which `/diagnostics` and the replay summary report.

use sssmnet_msgs::compressed::decompress;
use sssmnet_msgs::image::validate_rgb_input;
use sssmnet_msgs::sensor_msgs::{CameraInfo, CompressedImage, Image};
use sssmnet_msgs::RosMessage;

use crate::drops::{DropCounters, DropReason};
use crate::sync::{StampNs, StereoSynchronizer, SyncImage, SyncPolicy, SyncStats, SyncedPair};

/// The four inputs, as stereo_image_proc names them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputTopic {
    LeftImage,
    RightImage,
    LeftInfo,
    RightInfo,
}

impl InputTopic {
    pub fn is_image(self) -> bool {
        matches!(self, InputTopic::LeftImage | InputTopic::RightImage)
    }

    /// `left` or `right`, for log lines.
    pub fn side(self) -> &'static str {
        match self {
            InputTopic::LeftImage | InputTopic::LeftInfo => "left",
            InputTopic::RightImage | InputTopic::RightInfo => "right",
        }
    }
}

/// A decoded input message.
#[derive(Debug, Clone)]
pub enum InputMessage {
    Image(Image),
    Info(Box<CameraInfo>),
}

/// An image and the time it was received (the bag's log time in replay).
#[derive(Debug, Clone)]
pub struct ReceivedImage {
    pub image: Image,
    pub log_time_ns: u64,
}

impl SyncImage for ReceivedImage {
    fn stamp_ns(&self) -> StampNs {
        self.image.stamp_ns()
    }
    fn dims(&self) -> (u32, u32) {
        self.image.dims()
    }
}

/// A synchronized pair and the receive time of its later image (the log time of its outputs).
#[derive(Debug, Clone)]
pub struct FramePair {
    pub pair: SyncedPair<Image, CameraInfo>,
    pub log_time_ns: u64,
}

/// Decode, validate, synchronize.
pub struct FrameProcessor {
    sync: StereoSynchronizer<ReceivedImage, CameraInfo>,
    validate_on_receive: bool,
    /// Image records are `sensor_msgs/CompressedImage` (image_transport `compressed`).
    compressed: bool,
}

impl FrameProcessor {
    /// `validate_on_receive`: the live node refuses an unusable image before it takes a queue slot
    /// (counted once; its partner then goes as `no_partner`); the replay lets it pair and counts both
    /// images of the pair when the conversion refuses it (every pair of the bag is accounted for).
    pub fn new(policy: SyncPolicy, queue_size: usize, validate_on_receive: bool) -> Self {
        Self { sync: StereoSynchronizer::new(policy, queue_size), validate_on_receive, compressed: false }
    }

    /// With `image_transport` `compressed`, image records given to [`Self::push_cdr`] are
    /// `sensor_msgs/CompressedImage` and are decoded here (a failure counts as `decode`).
    pub fn with_transport(mut self, image_transport: &str) -> Self {
        self.compressed = image_transport == "compressed";
        self
    }

    /// A message as CDR bytes (the replay's bag records); an undecodable one is counted.
    pub fn push_cdr(&mut self, topic: InputTopic, data: &[u8], log_time_ns: u64) -> Result<Vec<FramePair>, String> {
        let message = if topic.is_image() && self.compressed {
            CompressedImage::decode(data)
                .map_err(|e| e.to_string())
                .and_then(|c| decompress(&c).map_err(|e| e.to_string()))
                .map(InputMessage::Image)
        } else if topic.is_image() {
            Image::decode(data).map(InputMessage::Image).map_err(|e| e.to_string())
        } else {
            CameraInfo::decode(data).map(|i| InputMessage::Info(Box::new(i))).map_err(|e| e.to_string())
        };
        match message {
            Ok(m) => self.push(topic, m, log_time_ns),
            Err(e) => Err(self.undecodable(topic, &e)),
        }
    }

    /// Counts a message that could not be decoded; returns the line to log.
    pub fn undecodable(&mut self, topic: InputTopic, detail: &str) -> String {
        self.sync.record_drop(DropReason::Decode, 1);
        let what = if topic.is_image() { "image" } else { "camera_info" };
        format!("undecodable {} {what}: {detail}", topic.side())
    }

    /// A decoded message: images are validated (a refused one is counted and its reason returned
    /// for the log), then everything goes to the synchronizer.
    pub fn push(
        &mut self,
        topic: InputTopic,
        message: InputMessage,
        log_time_ns: u64,
    ) -> Result<Vec<FramePair>, String> {
        let pairs = match (topic, message) {
            (InputTopic::LeftImage | InputTopic::RightImage, InputMessage::Image(image)) => {
                if let (true, Err(e)) = (self.validate_on_receive, validate_rgb_input(&image)) {
                    self.sync.record_drop(DropReason::from(&e), 1);
                    return Err(format!("dropping {} image: {e}", topic.side()));
                }
                let received = ReceivedImage { image, log_time_ns };
                if topic == InputTopic::LeftImage {
                    self.sync.push_left_image(received)
                } else {
                    self.sync.push_right_image(received)
                }
            }
            (InputTopic::LeftInfo, InputMessage::Info(info)) => self.sync.push_left_info(*info),
            (InputTopic::RightInfo, InputMessage::Info(info)) => self.sync.push_right_info(*info),
            (topic, _) => return Err(self.undecodable(topic, "message of the other input type")),
        };
        Ok(pairs.into_iter().map(frame_pair).collect())
    }

    /// Counts drops that happen after synchronization (a pair that cannot be converted).
    pub fn record_drop(&mut self, reason: DropReason, n: u64) {
        self.sync.record_drop(reason, n);
    }

    /// End of stream: what is still queued is counted.
    pub fn flush(&mut self) {
        self.sync.flush();
    }

    pub fn drops(&self) -> &DropCounters {
        self.sync.drops()
    }

    pub fn stats(&self) -> &SyncStats {
        self.sync.stats()
    }

    pub fn policy(&self) -> SyncPolicy {
        self.sync.policy()
    }
}

fn frame_pair(p: SyncedPair<ReceivedImage, CameraInfo>) -> FramePair {
    FramePair {
        log_time_ns: p.left.log_time_ns.max(p.right.log_time_ns),
        pair: SyncedPair {
            left: p.left.image,
            right: p.right.image,
            left_info: p.left_info,
            right_info: p.right_info,
            stamp_ns: p.stamp_ns,
            skew_ns: p.skew_ns,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sssmnet_msgs::builtin_interfaces::Time;

    fn image(sec: i32, len: usize) -> Image {
        let mut i =
            Image { width: 2, height: 1, step: 2, encoding: "mono8".into(), data: vec![0; len], ..Default::default() };
        i.header.stamp = Time { sec, nanosec: 0 };
        i
    }

    fn info() -> CameraInfo {
        CameraInfo { width: 2, height: 1, ..Default::default() }
    }

    #[test]
    fn pairs_carry_the_later_log_time_and_refusals_are_counted() {
        let mut p = FrameProcessor::new(SyncPolicy::Exact, 5, true);
        assert!(p.push(InputTopic::LeftInfo, InputMessage::Info(Box::new(info())), 1).unwrap().is_empty());
        assert!(p.push(InputTopic::RightInfo, InputMessage::Info(Box::new(info())), 2).unwrap().is_empty());
        assert!(p.push(InputTopic::LeftImage, InputMessage::Image(image(1, 2)), 30).unwrap().is_empty());
        let out = p.push(InputTopic::RightImage, InputMessage::Image(image(1, 2)), 20).unwrap();
        assert_eq!(out.len(), 1);
        assert_eq!((out[0].log_time_ns, out[0].pair.stamp_ns), (30, 1_000_000_000));
        assert!(p.push(InputTopic::LeftImage, InputMessage::Image(image(2, 3)), 40).is_err());
        assert!(p.push_cdr(InputTopic::RightImage, &[1, 2, 3], 50).is_err());
        assert_eq!(p.drops().get(DropReason::Decode), 2);
    }
}
