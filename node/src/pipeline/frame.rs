//! One synchronized stereo frame, checked and decoded for the network, and the inference on it.
//! Shared by the live node and the offline replay, so both treat every frame the same way.

use sssmnet::image_io::{DisparityMap, RgbImage};
use sssmnet::scene_memory::SceneDescriptor;
use sssmnet::Model;
use sssmnet_msgs::geometry::{GeometryError, StereoGeometry};
use sssmnet_msgs::image::ImageError;
use sssmnet_msgs::sensor_msgs::{CameraInfo, Image};
use sssmnet_msgs::std_msgs::Header;

use super::convert::{frame_messages, to_rgb, FrameMessages, OutputOptions};
use crate::drops::DropReason;
use crate::sync::{StampNs, SyncInfo, SyncedPair};

/// Why a synchronized pair could not be processed; each maps to a drop reason.
#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    #[error("{side} image: {source}")]
    Image { side: &'static str, source: ImageError },
    #[error("camera_info: {0}")]
    Geometry(#[from] GeometryError),
    #[error("images are {left_w}x{left_h} (left) and {right_w}x{right_h} (right), camera_info says {info_w}x{info_h}")]
    SizeMismatch { left_w: u32, left_h: u32, right_w: u32, right_h: u32, info_w: u32, info_h: u32 },
    #[error("{side} camera_info: {detail}")]
    Roi { side: &'static str, detail: String },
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
    /// Input samples (both views) that were not finite, replaced by 0 before inference: one NaN
    /// in a convolution's window spreads to every output pixel it reaches, so a few bad pixels
    /// would otherwise blank the whole disparity.
    pub non_finite_pixels: usize,
    /// Left-view pixels whose input was not finite (empty when none): their disparity is NaN
    /// (invalid), they have no measurement.
    pub invalid_left: Vec<bool>,
    /// The left view's appearance for the scene memory, computed once by the live pipeline's
    /// inference where the memory needs it (None otherwise, and from `prepare`).
    pub scene: Option<SceneDescriptor>,
    /// The smallest disparity searched (`min_disparity`): `right` is the received right view
    /// moved this many columns to the right, so that the network's range [0, max] covers
    /// [min, min + max]; inference adds it back.
    pub min_disparity: i64,
}

/// Replaces the non-finite samples of `img` by 0; returns per pixel whether it had any, and the
/// number of pixels that had.
fn sanitize(img: &mut RgbImage) -> (Vec<bool>, usize) {
    if img.data.iter().all(|v| v.is_finite()) {
        return (Vec::new(), 0);
    }
    let mut mask = vec![false; img.width * img.height];
    let mut n = 0;
    for (px, bad) in img.data.chunks_exact_mut(3).zip(mask.iter_mut()) {
        if px.iter().any(|v| !v.is_finite()) {
            px.iter_mut().for_each(|v| *v = if v.is_finite() { *v } else { 0.0 });
            *bad = true;
            n += 1;
        }
    }
    (mask, n)
}

/// The camera of the published image as image_geometry's `PinholeCameraModel` defines it for a
/// CameraInfo with a region of interest and binning: the image is the ROI (the full sensor when
/// the ROI is 0x0) divided by the binning (0 = 1), and P in its pixels is
/// `fx/bx, (cx - x_offset)/bx, Tx/bx` and `fy/by, (cy - y_offset)/by, Ty/by`. A ROI that does not
/// lie inside the sensor is refused.
pub fn published_camera(info: &CameraInfo, side: &'static str) -> Result<CameraInfo, FrameError> {
    let roi = &info.roi;
    let has_roi = roi.width > 0 && roi.height > 0;
    let (bx, by) = (info.binning_x.max(1), info.binning_y.max(1));
    if !has_roi && (bx, by) == (1, 1) {
        return Ok(info.clone());
    }
    let outside = |offset: u32, size: u32, full: u32| u64::from(offset) + u64::from(size) > u64::from(full);
    if has_roi && (outside(roi.x_offset, roi.width, info.width) || outside(roi.y_offset, roi.height, info.height)) {
        return Err(FrameError::Roi {
            side,
            detail: format!(
                "region of interest {}x{} at ({}, {}) is not inside the {}x{} sensor",
                roi.width, roi.height, roi.x_offset, roi.y_offset, info.width, info.height
            ),
        });
    }
    let (x0, y0) = if has_roi { (f64::from(roi.x_offset), f64::from(roi.y_offset)) } else { (0.0, 0.0) };
    let (fbx, fby) = (f64::from(bx), f64::from(by));
    let mut out = info.clone();
    let (w, h) = info.image_dims();
    out.width = w;
    out.height = h;
    let p = &mut out.p;
    // Row 0: fx, skew, cx, Tx; row 1: 0, fy, cy, Ty. The third row is unchanged.
    p[0] /= fbx;
    p[1] /= fbx;
    p[2] = (p[2] - x0) / fbx;
    p[3] /= fbx;
    p[5] /= fby;
    p[6] = (p[6] - y0) / fby;
    p[7] /= fby;
    out.binning_x = 1;
    out.binning_y = 1;
    out.roi = Default::default();
    Ok(out)
}

/// The stereo geometry of a pair's published cameras (what [`prepare`] computes, without decoding
/// the images).
pub fn geometry(pair: &SyncedPair<Image, CameraInfo>) -> Result<StereoGeometry, FrameError> {
    let left_info = published_camera(&pair.left_info, "left")?;
    let right_info = published_camera(&pair.right_info, "right")?;
    Ok(StereoGeometry::from_camera_infos(&left_info, &right_info)?)
}

/// The pair decoded for the network, the right view moved by `min_disparity` columns (see
/// [`PreparedFrame::min_disparity`]): inference and the trainer both see the moved pair.
pub fn prepare(pair: &SyncedPair<Image, CameraInfo>, min_disparity: i64) -> Result<PreparedFrame, FrameError> {
    let (l, r) = (&pair.left, &pair.right);
    let left_info = published_camera(&pair.left_info, "left")?;
    let right_info = published_camera(&pair.right_info, "right")?;
    let info = &left_info;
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
    let geometry = StereoGeometry::from_camera_infos(&left_info, &right_info)?;
    let mut left = to_rgb(l).map_err(|source| FrameError::Image { side: "left", source })?;
    let mut right = to_rgb(r).map_err(|source| FrameError::Image { side: "right", source })?;
    let (invalid_left, n_left) = sanitize(&mut left);
    let (_, n_right) = sanitize(&mut right);
    if min_disparity != 0 {
        right = right.shifted(min_disparity);
    }
    Ok(PreparedFrame {
        header: l.header.clone(),
        stamp_ns: pair.stamp_ns,
        left,
        right,
        geometry,
        non_finite_pixels: n_left + n_right,
        invalid_left,
        scene: None,
        min_disparity,
    })
}

/// The network's outputs for one frame: raw left-view maps and the messages built from them.
#[derive(Debug, Clone)]
pub struct Inference {
    /// Disparity in pixels, d = u_l - u_r of the received views (`min_disparity` added back; not
    /// corrected for the principal-point offset).
    pub raw: DisparityMap,
    pub confidence: DisparityMap,
    pub messages: FrameMessages,
}

pub fn infer(model: &Model, frame: &PreparedFrame, options: &OutputOptions) -> Result<Inference, FrameError> {
    let (mut raw, mut confidence) = model.predict_images(&frame.left, &frame.right)?;
    for (i, _) in frame.invalid_left.iter().enumerate().filter(|(_, bad)| **bad) {
        if let (Some(d), Some(c)) = (raw.data.get_mut(i), confidence.data.get_mut(i)) {
            (*d, *c) = (f32::NAN, 0.0);
        }
    }
    let min = frame.min_disparity as f64;
    if min != 0.0 {
        raw.data.iter_mut().for_each(|d| *d += min as f32);
    }
    let search = (min, min + model.config().output_max_disparity());
    let messages = frame_messages(&frame.header, &frame.left, &frame.geometry, &raw, &confidence, search, options)
        .map_err(|source| FrameError::Image { side: "output", source })?;
    Ok(Inference { raw, confidence, messages })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn info(w: u32, h: u32, fx: f64, cx: f64, cy: f64, tx: f64) -> CameraInfo {
        CameraInfo {
            width: w,
            height: h,
            p: [fx, 0.0, cx, tx, 0.0, fx, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
            ..Default::default()
        }
    }

    #[test]
    fn roi_and_binning_as_image_geometry_defines_them() {
        // A 2x2-binned 64x48 crop at (16, 8) of a 256x128 sensor.
        let mut full = info(256, 128, 200.0, 130.0, 70.0, -20.0);
        full.binning_x = 2;
        full.binning_y = 2;
        full.roi.x_offset = 16;
        full.roi.y_offset = 8;
        full.roi.width = 128;
        full.roi.height = 96;
        let c = published_camera(&full, "left").unwrap();
        assert_eq!((c.width, c.height), (64, 48));
        assert_eq!(&c.p[..8], &[100.0, 0.0, 57.0, -10.0, 0.0, 100.0, 31.0, 0.0]);
        let g = StereoGeometry::from_camera_infos(&c, &c.clone()).unwrap();
        assert!((g.baseline() - 0.1).abs() < 1e-12);
        // Binning alone, and a ROI past the sensor's edge.
        let mut binned = info(128, 96, 100.0, 64.0, 48.0, 0.0);
        binned.binning_x = 4;
        assert_eq!(published_camera(&binned, "left").unwrap().width, 32);
        full.roi.x_offset = 200;
        let e = published_camera(&full, "right").unwrap_err().to_string();
        assert!(e.contains("not inside the 256x128 sensor"), "{e}");
    }

    #[test]
    fn non_finite_samples_are_replaced_and_counted() {
        let mut img = RgbImage { width: 2, height: 2, data: vec![0.5; 12] };
        img.data[4] = f32::NAN;
        img.data[9] = f32::INFINITY;
        let (mask, n) = sanitize(&mut img);
        assert_eq!((mask, n), (vec![false, true, false, true], 2));
        assert!(img.data.iter().all(|v| v.is_finite()));
        assert_eq!(img.data[3..6], [0.5, 0.0, 0.5]);
    }
}
