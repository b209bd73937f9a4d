//! `stereo_msgs`: the disparity output of a stereo matcher.

use serde::{Deserialize, Serialize};

use super::sensor_msgs::{Image, RegionOfInterest};
use super::std_msgs::Header;
use super::RosMessage;
use crate::cdr::{CdrCodec, CdrError, CdrReader, CdrWriter};
use crate::definitions;

/// `stereo_msgs/msg/DisparityImage`, in stereo_image_proc's conventions: `image` is `32FC1`
/// disparity in pixels, already corrected for the principal-point offset (`d' = d - (cx_l -
/// cx_r)`), so depth is `Z = f * t / d'`. Values outside `[min_disparity, max_disparity]` are
/// invalid (stereo_image_proc writes `min_disparity - 1`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct DisparityImage {
    pub header: Header,
    pub image: Image,
    /// Focal length in pixels.
    pub f: f32,
    /// Baseline in world units (metres).
    pub t: f32,
    /// Sub-window of (potentially) valid disparity values.
    pub valid_window: RegionOfInterest,
    pub min_disparity: f32,
    pub max_disparity: f32,
    /// Smallest disparity increment the matcher resolves (e.g. 1/16 for SGBM).
    pub delta_d: f32,
}

impl CdrCodec for DisparityImage {
    fn write_cdr(&self, w: &mut CdrWriter) {
        self.header.write_cdr(w);
        self.image.write_cdr(w);
        w.write_f32(self.f);
        w.write_f32(self.t);
        self.valid_window.write_cdr(w);
        w.write_f32(self.min_disparity);
        w.write_f32(self.max_disparity);
        w.write_f32(self.delta_d);
    }

    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Self {
            header: Header::read_cdr(r)?,
            image: Image::read_cdr(r)?,
            f: r.read_f32()?,
            t: r.read_f32()?,
            valid_window: RegionOfInterest::read_cdr(r)?,
            min_disparity: r.read_f32()?,
            max_disparity: r.read_f32()?,
            delta_d: r.read_f32()?,
        })
    }
}

impl RosMessage for DisparityImage {
    const TYPE_NAME: &'static str = "stereo_msgs/msg/DisparityImage";
    const DDS_TYPE_NAME: &'static str = "stereo_msgs::msg::dds_::DisparityImage_";
    const TYPE_HASH: Option<&'static str> =
        Some("RIHS01_1ec1ff6b5bace919e4544a37f2d96ead9f81783701b7b7a4d97a09325ecf2711");

    fn definition() -> String {
        definitions::DISPARITY_IMAGE.full_text()
    }

    fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::with_capacity(self.image.data.len() + 512);
        self.write_cdr(&mut w);
        w.into_bytes()
    }
}
