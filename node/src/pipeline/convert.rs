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

use sssmnet::image_io::{DisparityMap, RgbImage};
use sssmnet_msgs::geometry::StereoGeometry;
use sssmnet_msgs::image::{to_rgb_f32, ImageError};
use sssmnet_msgs::sensor_msgs::{Image, RegionOfInterest};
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
}

/// The messages of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameMessages {
    pub disparity: DisparityImage,
    pub depth: Option<Image>,
    pub confidence: Option<Image>,
}

/// Builds the output messages from the network's raw left-view disparity (pixels, d = u_l - u_r)
/// and its confidence. `max_search` is the largest disparity the network can output.
pub fn frame_messages(
    header: &Header,
    geometry: &StereoGeometry,
    raw: &DisparityMap,
    confidence: &DisparityMap,
    max_search: f64,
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
        min_disparity: geometry.correct_disparity(0.0),
        max_disparity: geometry.correct_disparity(max_search as f32),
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
    Ok(FrameMessages { disparity, depth, confidence })
}
