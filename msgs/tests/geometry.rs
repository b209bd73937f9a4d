//! Stereo geometry from CameraInfo pairs, with known values and every rejection.

use sssmnet_msgs::geometry::{GeometryError, StereoGeometry};
use sssmnet_msgs::sensor_msgs::CameraInfo;

const FX: f64 = 995.0;
const BASELINE: f64 = 0.193;

fn info(cx: f64, tx: f64) -> CameraInfo {
    CameraInfo {
        width: 1280,
        height: 720,
        p: [FX, 0.0, cx, tx, 0.0, FX, 360.5, 0.0, 0.0, 0.0, 1.0, 0.0],
        ..CameraInfo::default()
    }
}

fn rig() -> StereoGeometry {
    StereoGeometry::from_camera_infos(&info(640.0, 0.0), &info(610.0, -FX * BASELINE)).unwrap()
}

#[test]
fn known_rig() {
    let g = rig();
    assert_eq!((g.width(), g.height()), (1280, 720));
    assert_eq!(g.focal_length(), FX);
    assert!((g.baseline() - BASELINE).abs() < 1e-15);
    assert_eq!(g.cx_offset(), 30.0);
    assert_eq!(g.right_projection()[(0, 3)], -FX * BASELINE);
    assert_eq!(g.left_projection()[(1, 2)], 360.5);
    assert_eq!(g.left_projection()[(2, 2)], 1.0);
}

#[test]
fn depth_from_corrected_disparity() {
    let g = rig();
    // f * T = 192.035: d' = 96.0175 px -> 2 m.
    assert!((g.depth_from_disparity(96.0175) - 2.0).abs() < 1e-5);
    assert!((g.depth_from_disparity(192.035) - 1.0).abs() < 1e-6);
    // A raw disparity of 126.0175 px is 96.0175 px once the 30 px principal-point offset is removed.
    assert!((g.correct_disparity(126.0175) - 96.0175).abs() < 1e-4);
    assert!((g.disparity_from_depth(2.0) - 96.0175).abs() < 1e-4);
    for d in [0.0, -1.0, f32::NAN, f32::INFINITY] {
        assert!(g.depth_from_disparity(d).is_nan(), "{d}");
    }
    assert!(g.disparity_from_depth(0.0).is_nan());
}

#[test]
fn depth_and_disparity_invert() {
    let g = rig();
    for z in [0.3f32, 1.0, 4.5, 20.0] {
        let back = g.depth_from_disparity(g.disparity_from_depth(z));
        assert!((back - z).abs() < 1e-5 * z, "{z} -> {back}");
    }
}

#[test]
fn rejects_bad_pairs() {
    let left = info(640.0, 0.0);
    let right = info(610.0, -FX * BASELINE);

    let small = CameraInfo { width: 640, ..right.clone() };
    assert_eq!(
        StereoGeometry::from_camera_infos(&left, &small),
        Err(GeometryError::SizeMismatch { left_width: 1280, left_height: 720, right_width: 640, right_height: 720 })
    );

    // Swapped cameras: the "right" Tx is 0, the baseline is not positive.
    assert_eq!(
        StereoGeometry::from_camera_infos(&right, &left),
        Err(GeometryError::NonPositiveBaseline { baseline: -0.0, tx: 0.0, fx: FX })
    );
    let mirrored = info(610.0, FX * BASELINE);
    assert!(matches!(
        StereoGeometry::from_camera_infos(&left, &mirrored),
        Err(GeometryError::NonPositiveBaseline { .. })
    ));

    let uncalibrated = CameraInfo { width: 1280, height: 720, ..CameraInfo::default() };
    assert_eq!(
        StereoGeometry::from_camera_infos(&left, &uncalibrated),
        Err(GeometryError::NonPositiveFocalLength { camera: "right", fx: 0.0 })
    );
    assert_eq!(
        StereoGeometry::from_camera_infos(&uncalibrated, &right),
        Err(GeometryError::NonPositiveFocalLength { camera: "left", fx: 0.0 })
    );

    let mut nan = right.clone();
    nan.p[6] = f64::NAN;
    assert!(matches!(
        StereoGeometry::from_camera_infos(&left, &nan),
        Err(GeometryError::NonFiniteProjection { camera: "right", index: 6, .. })
    ));
    let mut inf = right;
    inf.p[3] = f64::NEG_INFINITY;
    assert!(matches!(
        StereoGeometry::from_camera_infos(&left, &inf),
        Err(GeometryError::NonFiniteProjection { camera: "right", index: 3, .. })
    ));
}

#[test]
fn point_from_disparity_reprojects_to_its_pixel() {
    let g = rig();
    // d' = 96.0175 px -> Z = 2 m; X, Y from the left P (cx 640, cy 360.5).
    let [x, y, z] = g.point_from_disparity(740.0, 300.5, 96.0175).unwrap();
    assert!((z - 2.0).abs() < 1e-5);
    assert!((FX * x / z + 640.0 - 740.0).abs() < 1e-9);
    assert!((FX * y / z + 360.5 - 300.5).abs() < 1e-9);
    assert!(g.point_from_disparity(1.0, 1.0, 0.0).is_none());
    assert!(g.point_from_disparity(1.0, 1.0, -3.0).is_none());
    assert!(g.point_from_disparity(1.0, 1.0, f32::NAN).is_none());
}
