//! `min_disparity` on a real pair: the network searches [min, min + range] by moving the right
//! view, so disparities below 0, which it cannot output, come out where they are. The right view
//! of the real Motorcycle pair moved `s` columns to the right takes `s` off every disparity, so
//! its nearer part of the scene goes negative; with `min_disparity` -s the node finds what it finds
//! on the pair as recorded, less `s`, and says so in the DisparityImage's range.

mod common;
mod live_common;

use sssmnet::checkpoint;
use sssmnet::image_io::DisparityMap;
use sssmnet_msgs::sensor_msgs::Image;
use sssmnet_msgs::std_msgs::Header;
use sssmnet_node::pipeline::convert::to_rgb;
use sssmnet_node::pipeline::frame::{geometry, infer, prepare};
use sssmnet_node::pipeline::settings::PipelineSettings;

use live_common::{make_pair, motorcycle, H, W};

/// Share of the pixels in `columns` and `keep` where `a` is within 1 px of `b`.
fn agreement(a: &DisparityMap, b: &DisparityMap, columns: std::ops::Range<usize>, keep: impl Fn(usize) -> bool) -> f64 {
    let idx: Vec<usize> = (0..a.data.len()).filter(|&i| columns.contains(&(i % a.width)) && keep(i)).collect();
    assert!(!idx.is_empty());
    idx.iter().filter(|&&i| (a.data[i] - b.data[i]).abs() <= 1.0).count() as f64 / idx.len() as f64
}

#[test]
fn a_negative_min_disparity_finds_the_disparities_below_zero() {
    tch::set_num_threads(1);
    let model = checkpoint::load(&common::repo_root().join("weights/realtime.safetensors"), tch::Device::Cpu).unwrap();
    let options = PipelineSettings::default().output;
    let (l, r) = motorcycle();
    let img = |px: &[u8]| Image::from_rgb8(Header::default(), W as u32, H as u32, px).unwrap();
    let run = |right: &[u8], min: i64| {
        infer(&model, &prepare(&make_pair(0, img(l), img(right)), min).unwrap(), &options).unwrap()
    };

    let recorded = run(r, 0);
    // The shift: the disparity of the nearest 30 % of the pixels, which then go below 0.
    let mut sorted: Vec<f32> = recorded.raw.data.iter().copied().filter(|d| d.is_finite()).collect();
    sorted.sort_by(f32::total_cmp);
    let s = sorted[sorted.len() * 7 / 10].round() as i64;
    assert!(s >= 4, "Motorcycle's disparities at {W}x{H} reach only {s} px");
    let moved = to_rgb(&img(r)).unwrap().shifted(s).to_bytes();
    let expected = DisparityMap { width: W, height: H, data: recorded.raw.data.iter().map(|d| d - s as f32).collect() };
    let negative = |i: usize| expected.data[i] < -1.5;
    // The columns whose match lies inside both views, away from the moved view's repeated edge.
    let columns = (s as usize + 8)..(W - 8);

    let searched = run(&moved, -s);
    let all = agreement(&searched.raw, &expected, columns.clone(), |_| true);
    let below_zero = agreement(&searched.raw, &expected, columns.clone(), negative);
    eprintln!(
        "shift {s} px: within 1 px of the recorded pair's {:.1} % ({:.1} % of those below 0)",
        100.0 * all,
        100.0 * below_zero
    );
    assert!(all > 0.85 && below_zero > 0.8, "min_disparity -{s}: {all:.3} agree, {below_zero:.3} of those below 0");
    let d = &searched.messages.disparity;
    let g = geometry(&make_pair(0, img(l), img(&moved))).unwrap();
    assert_eq!(d.min_disparity, g.correct_disparity(-s as f32));
    assert_eq!(d.max_disparity, g.correct_disparity((model.config().output_max_disparity() - s as f64) as f32));

    // Without it the network cannot output those disparities.
    let unmoved = run(&moved, 0);
    let below_zero = agreement(&unmoved.raw, &expected, columns, negative);
    assert!(below_zero < 0.1, "min_disparity 0 found {below_zero:.3} of the disparities below 0");
}
