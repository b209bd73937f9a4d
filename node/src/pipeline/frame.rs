//! One synchronized stereo frame, checked and decoded for the network, and the inference on it.
//! Shared by the live node and the offline replay, so both treat every frame the same way.

use sssmnet::image_io::{DisparityMap, RgbImage};
use sssmnet::Model;
use sssmnet_msgs::geometry::{GeometryError, StereoGeometry};
use sssmnet_msgs::image::ImageError;
use sssmnet_msgs::sensor_msgs::{CameraInfo, Image};
use sssmnet_msgs::std_msgs::Header;

use super::convert::{frame_messages, to_rgb, FrameMessages, OutputOptions};
use crate::drops::DropReason;
use crate::sync::{StampNs, SyncedPair};

/// Why a synchronized pair could not be processed; each maps to a drop reason.
#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    #[error("{side} image: {source}")]
    Image { side: &'static str, source: ImageError },
    #[error("camera_info: {0}")]
    Geometry(#[from] GeometryError),
    #[error("images are {left_w}x{left_h} (left) and {right_w}x{right_h} (right), camera_info says {info_w}x{info_h}")]
    SizeMismatch { left_w: u32, left_h: u32, right_w: u32, right_h: u32, info_w: u32, info_h: u32 },
    #[error("model: {0}")]
    Model(#[from] sssmnet::Error),
}

impl FrameError {
    pub fn drop_reason(&self) -> DropReason {
        match self {
            Self::Image { source, .. } => DropReason::from(source),
            Self::SizeMismatch { .. } => DropReason::SizeMismatch,
            Self::Geometry(GeometryError::SizeMismatch { .. }) => DropReason::SizeMismatch,
            _ => DropReason::Decode,
        }
    }
}

/// A pair ready for the network.
#[derive(Debug, Clone)]
pub struct PreparedFrame {
    pub header: Header,
    pub stamp_ns: StampNs,
    pub left: RgbImage,
    pub right: RgbImage,
    pub geometry: StereoGeometry,
}

pub fn prepare(pair: &SyncedPair<Image, CameraInfo>) -> Result<PreparedFrame, FrameError> {
    let (l, r, info) = (&pair.left, &pair.right, &pair.left_info);
    if (l.width, l.height) != (r.width, r.height) || (l.width, l.height) != (info.width, info.height) {
        return Err(FrameError::SizeMismatch {
            left_w: l.width,
            left_h: l.height,
            right_w: r.width,
            right_h: r.height,
            info_w: info.width,
            info_h: info.height,
        });
    }
    let geometry = StereoGeometry::from_camera_infos(&pair.left_info, &pair.right_info)?;
    let left = to_rgb(l).map_err(|source| FrameError::Image { side: "left", source })?;
    let right = to_rgb(r).map_err(|source| FrameError::Image { side: "right", source })?;
    Ok(PreparedFrame { header: l.header.clone(), stamp_ns: pair.stamp_ns, left, right, geometry })
}

/// The network's outputs for one frame: raw left-view maps and the messages built from them.
#[derive(Debug, Clone)]
pub struct Inference {
    /// Disparity in pixels, d = u_l - u_r (not corrected for the principal-point offset).
    pub raw: DisparityMap,
    pub confidence: DisparityMap,
    pub messages: FrameMessages,
}

pub fn infer(model: &Model, frame: &PreparedFrame, options: &OutputOptions) -> Result<Inference, FrameError> {
    let (raw, confidence) = model.predict_images(&frame.left, &frame.right)?;
    let max_search = model.config().output_max_disparity();
    let messages = frame_messages(&frame.header, &frame.left, &frame.geometry, &raw, &confidence, max_search, options)
        .map_err(|source| FrameError::Image { side: "output", source })?;
    Ok(Inference { raw, confidence, messages })
}
