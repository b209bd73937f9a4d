//! CameraInfo values no calibration gives are refused with the value and the bound: a focal
//! length of 1e-300 px (every depth 0) or a principal point at 1e30 px.

use sssmnet_msgs::geometry::{GeometryError, StereoGeometry};
use sssmnet_msgs::sensor_msgs::CameraInfo;

fn info(fx: f64, cx: f64, cy: f64, tx: f64) -> CameraInfo {
    CameraInfo {
        width: 640,
        height: 480,
        p: [fx, 0.0, cx, tx, 0.0, fx, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        ..Default::default()
    }
}

fn refusal(left: CameraInfo, right: CameraInfo) -> String {
    match StereoGeometry::from_camera_infos(&left, &right) {
        Err(e @ GeometryError::Implausible { .. }) => e.to_string(),
        other => panic!("expected an implausible-value refusal, got {other:?}"),
    }
}

#[test]
fn implausible_focal_lengths_and_principal_points_are_refused() {
    let e = refusal(info(1e-300, 320.0, 240.0, 0.0), info(500.0, 320.0, 240.0, -50.0));
    assert!(e.contains("left camera focal length P[0] = 1e-300"), "{e}");
    let e = refusal(info(500.0, 320.0, 240.0, 0.0), info(1e-300, 320.0, 240.0, -1e-301));
    assert!(e.contains("right camera focal length"), "{e}");
    let e = refusal(info(500.0, 1e30, 240.0, 0.0), info(500.0, 320.0, 240.0, -50.0));
    assert!(e.contains("principal point P[2] = 1e30"), "{e}");
    let e = refusal(info(500.0, 320.0, -1e30, 0.0), info(500.0, 320.0, 240.0, -50.0));
    assert!(e.contains("principal point P[6]"), "{e}");
    let e = refusal(info(1e12, 320.0, 240.0, 0.0), info(500.0, 320.0, 240.0, -50.0));
    assert!(e.contains("focal length"), "{e}");
    // Wide, narrow and off-centre but real rigs are kept.
    for (fx, cx) in [(2.0, 320.0), (5e6, 320.0), (500.0, -200.0), (500.0, 1200.0)] {
        StereoGeometry::from_camera_infos(&info(fx, cx, 240.0, 0.0), &info(fx, cx, 240.0, -fx * 0.1))
            .unwrap_or_else(|e| panic!("fx {fx} cx {cx}: {e}"));
    }
}
