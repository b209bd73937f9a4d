//! The bag's ground truth (`disparity_gt`, `right/disparity_gt`), kept as messages by stamp until
//! the geometry of their frame is known, and the conversion of disparity messages back to the
//! raw disparity the metrics compare.

use std::collections::HashMap;

use anyhow::Result;
use sssmnet::image_io::DisparityMap;
use sssmnet::metrics::{self, Evaluation};
use sssmnet_msgs::bag::BagReader;
use sssmnet_msgs::image::to_mono_f32;
use sssmnet_msgs::stereo_msgs::DisparityImage;
use sssmnet_msgs::RosMessage;

use super::Topics;

/// Ground truth by stamp, left and right views.
#[derive(Default)]
pub(super) struct GroundTruth {
    left: HashMap<i64, DisparityImage>,
    right: HashMap<i64, DisparityImage>,
}

impl GroundTruth {
    /// First pass over the bag: the ground truth topics.
    pub fn read(reader: &BagReader, topics: &Topics) -> Self {
        let mut gt = Self::default();
        for msg in reader.messages_on([&topics.ground_truth, &topics.ground_truth_right]).flatten() {
            if let Ok(d) = DisparityImage::decode(&msg.data) {
                let target = if msg.topic == topics.ground_truth { &mut gt.left } else { &mut gt.right };
                target.insert(d.header.stamp.as_nanos(), d);
            }
        }
        gt
    }

    /// The left and right ground truth of the frame stamped `stamp_ns` as raw disparity.
    pub fn maps(&self, stamp_ns: i64, cx_offset: f64) -> Result<(Option<DisparityMap>, Option<DisparityMap>)> {
        let of = |m: &HashMap<i64, DisparityImage>| {
            m.get(&stamp_ns).map(|m| raw_disparity(m, cx_offset, |v| v > 0.0)).transpose()
        };
        Ok((of(&self.left)?, of(&self.right)?))
    }

    /// The metrics of `raw` (left-view raw disparity) against the frame's ground truth, if any.
    pub fn evaluate(&self, raw: &DisparityMap, stamp_ns: i64, cx_offset: f64) -> Result<Option<Evaluation>> {
        let (gt, gt_right) = self.maps(stamp_ns, cx_offset)?;
        Ok(gt.map(|g| metrics::evaluate_pair(raw, &g, gt_right.as_ref())))
    }
}

/// The DisparityImage convention stores d' = d - (cx_l - cx_r); the metrics need raw d. Values
/// that are not finite, or that `keep` refuses, are unknown (NaN).
pub(super) fn raw_disparity(msg: &DisparityImage, cx_offset: f64, keep: fn(f32) -> bool) -> Result<DisparityMap> {
    let mono = to_mono_f32(&msg.image)?;
    let data =
        mono.data.iter().map(|&v| if v.is_finite() && keep(v) { v + cx_offset as f32 } else { f32::NAN }).collect();
    Ok(DisparityMap { width: mono.width as usize, height: mono.height as usize, data })
}
