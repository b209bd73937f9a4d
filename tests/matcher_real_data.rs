//! The semi-global matcher on real Middlebury data, scored against ground truth (which only
//! scores here): its confident labels are accurate, its left-right check rejects occluded pixels,
//! a known constant shift is recovered, and the row and segment fills label textureless walls.

use std::path::Path;

use sssmnet::dataset::StereoSample;
use sssmnet::image_io::{DisparityMap, RgbImage};
use sssmnet::matcher::{match_pair, SgmConfig};
use sssmnet::metrics::{label_quality, non_occluded};
use sssmnet::plane_fill::fill_segments;
use sssmnet::proxy::fill_rows;

/// A Middlebury scene's pair 1-5 with ground truth at the evaluation size (third size).
fn middlebury(scene: &str) -> StereoSample {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/middlebury").join(scene);
    let specs = sssmnet::dataset::discover(&dir).expect("scene folder");
    specs.iter().find(|p| p.gt_left.is_some()).expect("pair 1-5 has ground truth").load(0.6667).unwrap()
}

#[test]
fn confident_labels_are_accurate_and_dense_on_a_real_scene() {
    let s = middlebury("Art");
    let (gl, gr) = (s.gt_left.as_ref().unwrap(), s.gt_right.as_ref().unwrap());
    let p = match_pair(&s.left, &s.right, &SgmConfig::default()).unwrap();
    let noc = non_occluded(gl, gr);
    // Measured: 84.8 % of the non-occluded pixels labelled, 6.25 % of those off by more than 1 px
    // (OpenCV SGBM-3way with its own left-right check: about 72 % at 12.5 % on the dev scenes).
    let q = label_quality(&p.left, gl, Some(&noc));
    assert!(q.density > 78.0 && q.bad_1 < 9.0, "left view, non-occluded: {q:?}");
    // The right view's labels come from the same aggregated cost (measured 67.7 % at 9.8 %).
    let qr = label_quality(&p.right, gr, None);
    assert!(qr.density > 60.0 && qr.bad_1 < 13.0, "right view, all pixels: {qr:?}");
}

#[test]
fn the_left_right_check_rejects_most_occluded_pixels() {
    let s = middlebury("Art");
    let (gl, gr) = (s.gt_left.as_ref().unwrap(), s.gt_right.as_ref().unwrap());
    let p = match_pair(&s.left, &s.right, &SgmConfig::default()).unwrap();
    // Pixels with ground truth that fail the ground truth's own left-right check: seen by the left
    // camera only. Measured: 11.5 % of them keep a label (and those are mostly wrong).
    let occluded: Vec<bool> = non_occluded(gl, gr).iter().zip(&gl.data).map(|(&n, g)| !n && g.is_finite()).collect();
    let q = label_quality(&p.left, gl, Some(&occluded));
    assert!(q.pixels > 10_000, "Art has large occlusions: {q:?}");
    assert!(q.density < 20.0, "occluded pixels kept: {q:?}");
    let without_check =
        match_pair(&s.left, &s.right, &SgmConfig { lr_max_diff: f32::MAX, ..SgmConfig::default() }).unwrap();
    let loose = label_quality(&without_check.left, gl, Some(&occluded));
    assert!(loose.density > 2.0 * q.density, "the check is what rejects them: {loose:?} vs {q:?}");
}

/// Columns `x0..x0 + width` of an image.
fn columns(img: &RgbImage, x0: usize, width: usize) -> RgbImage {
    let w = img.width;
    let data =
        (0..img.height).flat_map(|v| img.data[(v * w + x0) * 3..(v * w + x0 + width) * 3].iter().copied()).collect();
    RgbImage { width, height: img.height, data }
}

#[test]
fn a_constant_shift_is_recovered() {
    // left(u) = I(u), right(u) = I(u + k): every left pixel u >= k is seen at u - k, so d = k.
    let image = middlebury("Books").left;
    let k = 7;
    let width = image.width - k;
    let (left, right) = (columns(&image, 0, width), columns(&image, k, width));
    let p = match_pair(&left, &right, &SgmConfig::default()).unwrap();
    let inside: Vec<f32> =
        (0..left.height).flat_map(|v| p.left.data[v * width + k..(v + 1) * width].to_vec()).collect();
    let kept: Vec<f32> = inside.iter().copied().filter(|d| d.is_finite()).collect();
    let exact = kept.iter().filter(|d| (*d - k as f32).abs() < 0.1).count();
    let rounded = kept.iter().filter(|d| d.round() == k as f32).count();
    let mean = kept.iter().map(|d| (*d - k as f32).abs()).sum::<f32>() / kept.len() as f32;
    // Measured: 99.8 % labelled, 99.97 % of those at k after rounding, mean |d - k| 0.065 px (the
    // parabola's sub-pixel bias), 79 % within 0.1 px.
    assert!(kept.len() as f64 > 0.99 * inside.len() as f64, "labelled {} of {}", kept.len(), inside.len());
    assert!(rounded as f64 > 0.999 * kept.len() as f64, "{rounded} of {} round to {k}", kept.len());
    assert!(mean < 0.1 && exact as f64 > 0.7 * kept.len() as f64, "mean |d - k| {mean}, {exact} within 0.1 px");
}

#[test]
fn filled_rows_label_the_walls_the_matcher_leaves_and_beat_the_network_there() {
    // Midd1: a white wall behind the objects that no matcher labels (BENCHMARKS.md, "2026-12-23,
    // later"), and where adaptation without labels moves the network's output at will.
    let s = middlebury("Midd1");
    let (gl, gr) = (s.gt_left.as_ref().unwrap(), s.gt_right.as_ref().unwrap());
    let p = match_pair(&s.left, &s.right, &SgmConfig::default()).unwrap();
    let mut filled = p.left.clone();
    fill_rows(&mut filled, 1.0);
    let noc = non_occluded(gl, gr);
    let new: Vec<bool> = noc
        .iter()
        .zip(p.left.data.iter().zip(&filled.data))
        .map(|(&n, (a, b))| n && a.is_nan() && b.is_finite())
        .collect();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let model = sssmnet::checkpoint::load(&root.join("weights/fast.safetensors"), tch::Device::Cpu).unwrap();
    let (network, _) = model.predict_images(&s.left, &s.right).unwrap();
    let (q_fill, q_net) = (label_quality(&filled, gl, Some(&new)), label_quality(&network, gl, Some(&new)));
    let before = label_quality(&p.left, gl, Some(&noc));
    let after = label_quality(&filled, gl, Some(&noc));
    eprintln!(
        "density {:.1} -> {:.1} %; the filled pixels: bad-1 {:.1} %, the network's {:.1} %",
        before.density, after.density, q_fill.bad_1, q_net.bad_1
    );
    // Measured: 54.2 -> 60.2 %; the filled pixels 18.2 % bad-1, the network's 72.2 %.
    assert!(after.density > before.density + 3.0, "{before:?} -> {after:?}");
    assert!(q_fill.bad_1 < 30.0 && q_fill.bad_1 < 0.5 * q_net.bad_1, "filled {q_fill:?}, network {q_net:?}");
}

#[test]
fn filled_segments_label_the_wall_the_rows_leave_and_beat_the_network_there() {
    // Midd1's wall again, on the float pair: after the row fill most of it is still unlabelled
    // (60 % of the non-occluded pixels labelled), but the few labels on it agree on one disparity.
    // Rounded to 8 bits, as the node's frames are, they no longer agree and the wall stays
    // unlabelled (BENCHMARKS.md, "2026-12-25, Stop 40"). Measured on the float pair:
    // 60.2 -> 98.1 %, the filled pixels 2.0 % bad-1, the network's 92.5 %; the right view 39.7 % of
    // its pixels filled, 0.9 % bad-1.
    let s = middlebury("Midd1");
    let (gl, gr) = (s.gt_left.as_ref().unwrap(), s.gt_right.as_ref().unwrap());
    let mut p = match_pair(&s.left, &s.right, &SgmConfig::default()).unwrap();
    fill_rows(&mut p.left, 1.0);
    fill_rows(&mut p.right, 1.0);
    let (mut left, mut right) = (p.left.clone(), p.right.clone());
    fill_segments(&mut left, &s.left, 0.7);
    fill_segments(&mut right, &s.right, 0.7);
    let new = |before: &DisparityMap, after: &DisparityMap| -> Vec<bool> {
        before.data.iter().zip(&after.data).map(|(a, b)| a.is_nan() && b.is_finite()).collect()
    };
    let (new_left, new_right) = (new(&p.left, &left), new(&p.right, &right));
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let model = sssmnet::checkpoint::load(&root.join("weights/fast.safetensors"), tch::Device::Cpu).unwrap();
    let (network, _) = model.predict_images(&s.left, &s.right).unwrap();
    let (q_fill, q_net) = (label_quality(&left, gl, Some(&new_left)), label_quality(&network, gl, Some(&new_left)));
    let q_right = label_quality(&right, gr, Some(&new_right));
    let right_added = 100.0 * new_right.iter().filter(|&&n| n).count() as f64 / new_right.len() as f64;
    let noc = non_occluded(gl, gr);
    let (before, after) = (label_quality(&p.left, gl, Some(&noc)), label_quality(&left, gl, Some(&noc)));
    eprintln!(
        "density {:.1} -> {:.1} %; the filled pixels: bad-1 {:.1} %, the network's {:.1} %; \
         right view: {:.1} % of its pixels filled, bad-1 {:.1} %",
        before.density, after.density, q_fill.bad_1, q_net.bad_1, right_added, q_right.bad_1
    );
    assert!(after.density > before.density + 20.0, "{before:?} -> {after:?}");
    assert!(q_fill.bad_1 < 5.0 && q_fill.bad_1 < 0.2 * q_net.bad_1, "filled {q_fill:?}, network {q_net:?}");
    assert!(right_added > 20.0 && q_right.bad_1 < 5.0, "right view: {right_added:.1} % filled, {q_right:?}");
}
