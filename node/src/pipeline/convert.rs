//! Between ROS messages and the learning core: input images to RGB buffers, and the network's
//! disparity to `stereo_msgs/DisparityImage` (plus REP-118 depth and a confidence image).
//!
//! DisparityImage conventions (stereo_image_proc's, without its bugs):
//! - `header` is the left image's header (same stamp, same frame_id);
//! - `f` is the right camera_info's P[0]; `T` = -P[3]/P[0] of the right camera_info (metres, > 0);
//! - disparities are corrected for the principal-point offset: d' = d - (cx_l - cx_r), so that
//!   depth Z = f T / d';
//! - `min_disparity`/`max_disparity` are the corrected ends of the range the network searches;
//! - `delta_d` = 1/16 px: the output is continuous (soft argmin); 1/16 is the nominal step image_pipeline
//!   consumers expect and is finer than the network's measured accuracy;
//! - `valid_window` is computed after the image size is known (upstream computes it before): the
//!   columns left of the largest predicted disparity have no partner in the right view;
//! - invalid pixels (confidence below `confidence_threshold`) are NaN in disparity and depth.
//!
//! The point cloud (`points2`, with `publish_point_cloud`) is stereo_image_proc's
//! `point_cloud_node` output: organised (one point per left pixel, `height` x `width`), fields
//! `x`, `y`, `z` (float32, metres, left optical frame) and `rgb` (float32 holding the packed bytes
//! b, g, r, 0 at offsets 12..15) from the left image, point_step 16, little-endian. A pixel without
//! depth (invalid disparity, or farther than `point_cloud.max_range` when that is > 0) is a point
//! with NaN x, y, z (its colour kept); `is_dense` is false then.

use sssmnet::image_io::{to_byte, DisparityMap, RgbImage};
use sssmnet_msgs::geometry::StereoGeometry;
use sssmnet_msgs::image::{to_rgb_f32, ImageError};
use sssmnet_msgs::sensor_msgs::{Image, PointCloud2, PointField, RegionOfInterest};
use sssmnet_msgs::std_msgs::Header;
use sssmnet_msgs::stereo_msgs::DisparityImage;

/// Nominal sub-pixel step advertised in `delta_d`.
pub const DELTA_D: f32 = 1.0 / 16.0;

pub fn to_rgb(image: &Image) -> Result<RgbImage, ImageError> {
    let rgb = to_rgb_f32(image)?;
    Ok(RgbImage { width: rgb.width as usize, height: rgb.height as usize, data: rgb.data })
}

/// What to publish besides the disparity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OutputOptions {
    pub publish_depth: bool,
    pub publish_confidence: bool,
    /// In [0, 1]; 0 publishes a dense map.
    pub confidence_threshold: f64,
    /// Publish an organised XYZRGB `sensor_msgs/PointCloud2` on `points2`.
    pub publish_point_cloud: bool,
    /// Points farther than this (metres, along z) are NaN; 0 = no limit.
    pub point_cloud_max_range: f64,
}

/// The messages of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameMessages {
    pub disparity: DisparityImage,
    pub depth: Option<Image>,
    pub confidence: Option<Image>,
    pub points: Option<PointCloud2>,
}

/// Builds the output messages from the network's raw left-view disparity (pixels, d = u_l - u_r)
/// and its confidence. `search` is the range of disparities the network searches (`min_disparity`
/// to it plus the largest it can output); `left` (the left image, RGB in [0, 1]) colours the point
/// cloud.
#[allow(clippy::too_many_arguments)]
pub fn frame_messages(
    header: &Header,
    left: &RgbImage,
    geometry: &StereoGeometry,
    raw: &DisparityMap,
    confidence: &DisparityMap,
    search: (f64, f64),
    options: &OutputOptions,
) -> Result<FrameMessages, ImageError> {
    let (w, h) = (raw.width as u32, raw.height as u32);
    let mut corrected: Vec<f32> = raw.data.iter().map(|&d| geometry.correct_disparity(d)).collect();
    if options.confidence_threshold > 0.0 {
        for (d, c) in corrected.iter_mut().zip(&confidence.data) {
            if (*c as f64) < options.confidence_threshold {
                *d = f32::NAN;
            }
        }
    }
    let largest = raw.data.iter().copied().filter(|d| d.is_finite()).fold(0f32, f32::max);
    let x_offset = (largest.ceil().max(0.0) as u32).min(w.saturating_sub(1));
    let valid_window = RegionOfInterest { x_offset, y_offset: 0, height: h, width: w - x_offset, do_rectify: false };
    let image = Image::from_mono_f32(header.clone(), w, h, &corrected)?;
    let disparity = DisparityImage {
        header: header.clone(),
        image,
        f: geometry.focal_length() as f32,
        t: geometry.baseline() as f32,
        valid_window,
        min_disparity: geometry.correct_disparity(search.0 as f32),
        max_disparity: geometry.correct_disparity(search.1 as f32),
        delta_d: DELTA_D,
    };
    let depth = if options.publish_depth {
        let z: Vec<f32> = corrected.iter().map(|&d| geometry.depth_from_disparity(d)).collect();
        Some(Image::from_mono_f32(header.clone(), w, h, &z)?)
    } else {
        None
    };
    let confidence = if options.publish_confidence {
        Some(Image::from_mono_f32(header.clone(), w, h, &confidence.data)?)
    } else {
        None
    };
    let points = if options.publish_point_cloud {
        Some(point_cloud(header, geometry, left, w, h, &corrected, options.point_cloud_max_range))
    } else {
        None
    };
    Ok(FrameMessages { disparity, depth, confidence, points })
}

/// Bytes per point of the cloud: x, y, z, rgb (4 x float32).
pub const POINT_STEP: u32 = 16;

/// The organised XYZRGB cloud of corrected disparities `corrected` (row-major, `w` x `h`).
pub fn point_cloud(
    header: &Header,
    geometry: &StereoGeometry,
    left: &RgbImage,
    w: u32,
    h: u32,
    corrected: &[f32],
    max_range: f64,
) -> PointCloud2 {
    let field =
        |name: &str, offset: u32| PointField { name: name.to_owned(), offset, datatype: PointField::FLOAT32, count: 1 };
    let same_size = left.width == w as usize && left.height == h as usize;
    let mut data = Vec::with_capacity(corrected.len() * POINT_STEP as usize);
    let mut dense = true;
    for (i, &d) in corrected.iter().enumerate() {
        let (u, v) = ((i % w as usize) as f64, (i / w as usize) as f64);
        let point = geometry
            .point_from_disparity(u, v, d)
            .filter(|p| max_range <= 0.0 || p[2] <= max_range)
            .map(|p| p.map(|c| c as f32))
            .filter(|p| p.iter().all(|c| c.is_finite()));
        dense &= point.is_some();
        for c in point.unwrap_or([f32::NAN; 3]) {
            data.extend_from_slice(&c.to_le_bytes());
        }
        let rgb = if same_size { &left.data[i * 3..i * 3 + 3] } else { &[0.0; 3][..] };
        data.extend_from_slice(&[to_byte(rgb[2]), to_byte(rgb[1]), to_byte(rgb[0]), 0]);
    }
    PointCloud2 {
        header: header.clone(),
        height: h,
        width: w,
        fields: vec![field("x", 0), field("y", 4), field("z", 8), field("rgb", 12)],
        is_bigendian: false,
        point_step: POINT_STEP,
        row_step: POINT_STEP * w,
        data,
        is_dense: dense,
    }
}
