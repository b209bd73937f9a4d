//! Rectified stereo geometry from a left/right `CameraInfo` pair, in the conventions of ROS
//! `image_geometry::StereoCameraModel` and `stereo_image_proc`.
//!
//! Each camera's `P` projects into its rectified image: `P = [fx 0 cx Tx; 0 fy cy Ty; 0 0 1 0]`.
//! The left camera has `Tx = 0`; the right has `Tx = -fx * B` with `B` the baseline, so
//! `B = -P_r[3] / P_r[0]` is positive metres for a right camera to the right of the left one.
//!
//! Disparity of a point is `d = x_l - x_r` (pixels). When the rectified principal points differ,
//! stereo_image_proc publishes the *corrected* disparity `d' = d - (cx_l - cx_r)`, and depth is
//! then `Z = f * B / d'` with `f = fx` of the right camera. `stereo_msgs/DisparityImage` holds `d'`
//! and carries `f` and `t = B` alongside.

use nalgebra::Matrix3x4;
use thiserror::Error;

use crate::sensor_msgs::CameraInfo;

/// Why a `CameraInfo` pair does not describe a usable horizontal rectified stereo rig.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum GeometryError {
    #[error(
        "left camera is {left_width}x{left_height} but right camera is \
         {right_width}x{right_height}"
    )]
    SizeMismatch { left_width: u32, left_height: u32, right_width: u32, right_height: u32 },
    #[error("{camera} camera P[{index}] is {value}, not a finite number")]
    NonFiniteProjection { camera: &'static str, index: usize, value: f64 },
    #[error("{camera} camera focal length P[0] = {fx} must be > 0 (is the camera calibrated?)")]
    NonPositiveFocalLength { camera: &'static str, fx: f64 },
    #[error(
        "baseline -P_r[3]/P_r[0] = -({tx})/{fx} = {baseline} must be > 0 \
         (is the right CameraInfo really the right camera?)"
    )]
    NonPositiveBaseline { baseline: f64, tx: f64, fx: f64 },
    #[error(
        "{camera} camera {what} = {value:e} is outside [{min:e}, {max:e}] for a {width}x{height} image \
         (no rectified pinhole camera has it; is P in pixels?)"
    )]
    Implausible { camera: &'static str, what: &'static str, value: f64, min: f64, max: f64, width: u32, height: u32 },
}

/// Focal lengths outside `[FOCAL_MIN, FOCAL_MAX]` times the image size, and principal points
/// farther than `PRINCIPAL_MAX` image sizes from the image, are refused: a rectified pinhole image
/// of less than 1/1000 of its size per radian sees more than 179.9 degrees, and such values come
/// from a unit or scale mistake, never from a calibration (f = 1e-300 would make every depth 0).
const FOCAL_MIN: f64 = 1e-3;
const FOCAL_MAX: f64 = 1e5;
const PRINCIPAL_MAX: f64 = 100.0;

/// Validated geometry of a rectified horizontal stereo pair.
#[derive(Debug, Clone, PartialEq)]
pub struct StereoGeometry {
    width: u32,
    height: u32,
    left_projection: Matrix3x4<f64>,
    right_projection: Matrix3x4<f64>,
    focal_length: f64,
    baseline: f64,
    cx_offset: f64,
}

fn projection(info: &CameraInfo, camera: &'static str) -> Result<Matrix3x4<f64>, GeometryError> {
    if let Some((index, &value)) = info.p.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(GeometryError::NonFiniteProjection { camera, index, value });
    }
    let fx = info.p[0];
    if fx <= 0.0 {
        return Err(GeometryError::NonPositiveFocalLength { camera, fx });
    }
    let (width, height) = (info.width, info.height);
    let size = f64::from(width.max(height).max(1));
    let bound = |what, value: f64, min: f64, max: f64| {
        if (min..=max).contains(&value) {
            Ok(())
        } else {
            Err(GeometryError::Implausible { camera, what, value, min, max, width, height })
        }
    };
    bound("focal length P[0]", fx, FOCAL_MIN * size, FOCAL_MAX * size)?;
    bound("principal point P[2]", info.p[2], -PRINCIPAL_MAX * size, (PRINCIPAL_MAX + 1.0) * size)?;
    bound("principal point P[6]", info.p[6], -PRINCIPAL_MAX * size, (PRINCIPAL_MAX + 1.0) * size)?;
    Ok(Matrix3x4::from_row_slice(&info.p))
}

impl StereoGeometry {
    /// Reads the rig from the rectified projection matrices. Errors if the image sizes differ,
    /// any `P` entry is not finite, either `fx <= 0`, or the baseline is not positive.
    pub fn from_camera_infos(left: &CameraInfo, right: &CameraInfo) -> Result<Self, GeometryError> {
        if (left.width, left.height) != (right.width, right.height) {
            return Err(GeometryError::SizeMismatch {
                left_width: left.width,
                left_height: left.height,
                right_width: right.width,
                right_height: right.height,
            });
        }
        let left_projection = projection(left, "left")?;
        let right_projection = projection(right, "right")?;
        let fx = right_projection[(0, 0)];
        let tx = right_projection[(0, 3)];
        let baseline = -tx / fx;
        if !(baseline > 0.0 && baseline.is_finite()) {
            return Err(GeometryError::NonPositiveBaseline { baseline, tx, fx });
        }
        Ok(Self {
            width: left.width,
            height: left.height,
            focal_length: fx,
            baseline,
            cx_offset: left_projection[(0, 2)] - right_projection[(0, 2)],
            left_projection,
            right_projection,
        })
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    /// Left rectified projection matrix `P_l` (3x4).
    pub fn left_projection(&self) -> &Matrix3x4<f64> {
        &self.left_projection
    }

    /// Right rectified projection matrix `P_r` (3x4).
    pub fn right_projection(&self) -> &Matrix3x4<f64> {
        &self.right_projection
    }

    /// `f`: the right camera's `fx` in pixels (`DisparityImage.f`).
    pub fn focal_length(&self) -> f64 {
        self.focal_length
    }

    /// `T = -P_r[3] / P_r[0]`: baseline in metres, always > 0 (`DisparityImage.t`).
    pub fn baseline(&self) -> f64 {
        self.baseline
    }

    /// `cx_l - cx_r` in pixels: what stereo_image_proc subtracts from raw disparity.
    pub fn cx_offset(&self) -> f64 {
        self.cx_offset
    }

    /// Corrected disparity `d' = d - (cx_l - cx_r)` from a raw `d = x_l - x_r`.
    pub fn correct_disparity(&self, raw: f32) -> f32 {
        (f64::from(raw) - self.cx_offset) as f32
    }

    /// Depth `Z = f * T / d'` in metres from a *corrected* disparity `d'` (the values in a
    /// `DisparityImage`). `d' <= 0` and non-finite `d'` have no depth and give NaN, so they
    /// can't be mistaken for a (negative or zero) distance.
    pub fn depth_from_disparity(&self, corrected: f32) -> f32 {
        if corrected > 0.0 && corrected.is_finite() {
            (self.focal_length * self.baseline / f64::from(corrected)) as f32
        } else {
            f32::NAN
        }
    }

    /// Corrected disparity `d' = f * T / Z` of a point at depth `Z` metres (e.g. to turn a depth
    /// range into `min_disparity`/`max_disparity`). `Z <= 0` and non-finite `Z` give NaN.
    pub fn disparity_from_depth(&self, depth: f32) -> f32 {
        if depth > 0.0 && depth.is_finite() {
            (self.focal_length * self.baseline / f64::from(depth)) as f32
        } else {
            f32::NAN
        }
    }
    /// The 3D point (metres, left rectified camera frame: x right, y down, z forward) seen at pixel
    /// `(u, v)` of the left image with *corrected* disparity `d'`, as image_geometry's
    /// `projectDisparityTo3d` gives it: `Z = f * T / d'`, `X = (u - cx) * Z / fx`,
    /// `Y = (v - cy) * Z / fy` with `fx, fy, cx, cy` of the left `P`. `None` without a depth.
    pub fn point_from_disparity(&self, u: f64, v: f64, corrected: f32) -> Option<[f64; 3]> {
        if !(corrected > 0.0 && corrected.is_finite()) {
            return None;
        }
        let p = &self.left_projection;
        let z = self.focal_length * self.baseline / f64::from(corrected);
        Some([(u - p[(0, 2)]) * z / p[(0, 0)], (v - p[(1, 2)]) * z / p[(1, 1)], z])
    }
}
