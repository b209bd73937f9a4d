//! The synchronizer's tests.

use super::*;

#[derive(Debug, Clone, PartialEq)]
struct Img {
    t: i64,
    w: u32,
    h: u32,
}
impl SyncImage for Img {
    fn stamp_ns(&self) -> StampNs {
        self.t
    }
    fn dims(&self) -> (u32, u32) {
        (self.w, self.h)
    }
}
#[derive(Debug, Clone, PartialEq)]
struct Info(u32, u32);
impl SyncInfo for Info {
    fn image_dims(&self) -> (u32, u32) {
        (self.0, self.1)
    }
}

fn img(t: i64) -> Img {
    Img { t, w: 64, h: 48 }
}
fn sync(policy: SyncPolicy) -> StereoSynchronizer<Img, Info> {
    let mut s = StereoSynchronizer::new(policy, 5);
    assert!(s.push_left_info(Info(64, 48)).is_empty());
    assert!(s.push_right_info(Info(64, 48)).is_empty());
    s
}
fn stamps(pairs: &[SyncedPair<Img, Info>]) -> Vec<(i64, i64)> {
    pairs.iter().map(|p| (p.left.t, p.right.t)).collect()
}

#[test]
fn exact_pairs_equal_stamps() {
    let mut s = sync(SyncPolicy::Exact);
    assert!(s.push_left_image(img(100)).is_empty());
    let out = s.push_right_image(img(100));
    assert_eq!(stamps(&out), vec![(100, 100)]);
    assert_eq!(out[0].stamp_ns, 100);
    assert_eq!(out[0].skew_ns, 0);
    assert!(s.push_left_image(img(200)).is_empty());
    assert!(s.push_right_image(img(201)).is_empty(), "1 ns apart is not exact");
    assert_eq!(s.stats().pairs, 1);
    assert_eq!(s.drops().total(), 0);
    s.flush();
    assert_eq!(s.drops().no_partner, 2);
}

#[test]
fn out_of_order_arrival_between_sides() {
    let mut s = sync(SyncPolicy::Exact);
    assert!(s.push_left_image(img(1)).is_empty());
    assert!(s.push_left_image(img(2)).is_empty());
    assert_eq!(stamps(&s.push_right_image(img(1))), vec![(1, 1)]);
    assert_eq!(stamps(&s.push_right_image(img(2))), vec![(2, 2)]);
    assert_eq!(s.drops().total(), 0);
}

#[test]
fn late_image_older_than_emitted_pair_is_dropped() {
    let mut s = sync(SyncPolicy::Exact);
    s.push_right_image(img(2));
    s.push_left_image(img(1)); // queued, waits for right 1
    assert_eq!(stamps(&s.push_left_image(img(2))), vec![(2, 2)]);
    // left 1 was older than the emitted pair: dropped with it.
    assert_eq!(s.drops().no_partner, 1);
    assert!(s.push_right_image(img(1)).is_empty());
    assert_eq!(s.drops().no_partner, 2);
}

#[test]
fn reordered_within_one_side_still_pairs() {
    let mut s = sync(SyncPolicy::Exact);
    s.push_left_image(img(3));
    s.push_left_image(img(2));
    assert_eq!(stamps(&s.push_right_image(img(2))), vec![(2, 2)]);
    assert_eq!(stamps(&s.push_right_image(img(3))), vec![(3, 3)]);
    assert_eq!(s.drops().total(), 0);
}

#[test]
fn epsilon_pairs_within_tolerance_nearest_first() {
    let ms = 1_000_000;
    let mut s = sync(SyncPolicy::from_params(true, 0.005));
    assert_eq!(s.policy(), SyncPolicy::ApproximateEpsilon { tolerance_ns: 5 * ms });
    assert!(s.push_left_image(img(0)).is_empty());
    assert!(s.push_left_image(img(33 * ms)).is_empty());
    // 31 ms is within 5 ms of 33 ms only: left 0 cannot pair any more.
    assert_eq!(stamps(&s.push_right_image(img(31 * ms))), vec![(33 * ms, 31 * ms)]);
    assert_eq!(s.drops().no_partner, 1);
    // 10 ms apart: outside the tolerance.
    assert!(s.push_left_image(img(66 * ms)).is_empty());
    assert!(s.push_right_image(img(76 * ms)).is_empty());
    // Right 76 and 100 are both queued candidates for left 100: the nearest (exact) wins.
    s.push_left_image(img(100 * ms));
    let out = s.push_right_image(img(100 * ms));
    assert_eq!(stamps(&out), vec![(100 * ms, 100 * ms)]);
    // 66 (left) and 76 (right) are older than the pair: dropped.
    assert_eq!(s.drops().no_partner, 3);
    let p = &s.push_left_image(img(133 * ms));
    assert!(p.is_empty());
    let out = s.push_right_image(img(131 * ms));
    assert_eq!(out[0].skew_ns, -2 * ms);
}

#[test]
fn nearest_waits_until_certain() {
    let mut s = sync(SyncPolicy::from_params(true, 0.0));
    assert_eq!(s.policy(), SyncPolicy::ApproximateNearest);
    s.push_left_image(img(100));
    // right 90 is older than left 100; a later right could be nearer: wait.
    assert!(s.push_right_image(img(90)).is_empty());
    // right 103 is nearer to left 100, but a later left could be nearer to 103: wait.
    assert!(s.push_right_image(img(103)).is_empty());
    // left 133 settles it: (100, 103) is the nearest pair.
    assert_eq!(stamps(&s.push_left_image(img(133))), vec![(100, 103)]);
    assert_eq!(s.drops().no_partner, 1); // right 90
                                         // (133, 140) waits for a left at least as new as 140; equal stamps never wait.
    assert!(s.push_right_image(img(140)).is_empty());
    assert_eq!(stamps(&s.push_left_image(img(166))), vec![(133, 140)]);
    assert_eq!(stamps(&s.push_right_image(img(166))), vec![(166, 166)]);
}

#[test]
fn missing_camera_info_waits_then_counts() {
    let mut s: StereoSynchronizer<Img, Info> = StereoSynchronizer::new(SyncPolicy::Exact, 2);
    for t in 1..=3 {
        s.push_left_image(img(t));
        assert!(s.push_right_image(img(t)).is_empty());
    }
    // Only the two newest matched pairs are kept waiting (queue_size 2).
    assert_eq!(s.drops().no_camera_info, 2);
    assert!(s.push_left_info(Info(64, 48)).is_empty());
    let out = s.push_right_info(Info(64, 48));
    assert_eq!(stamps(&out), vec![(2, 2), (3, 3)]);
    // A pair matched without a right camera_info ever arriving counts at flush.
    let mut s: StereoSynchronizer<Img, Info> = StereoSynchronizer::new(SyncPolicy::Exact, 5);
    s.push_left_info(Info(64, 48));
    s.push_left_image(img(1));
    s.push_right_image(img(1));
    s.flush();
    assert_eq!(s.drops().no_camera_info, 2);
    assert_eq!(s.drops().total(), 2);
}

#[test]
fn latest_camera_info_is_used() {
    let mut s = sync(SyncPolicy::Exact);
    s.push_left_info(Info(64, 48)); // replaces the first, stamps are not matched
    s.push_left_image(img(5));
    let out = s.push_right_image(img(5));
    assert_eq!(out.len(), 1);
    assert_eq!(s.stats().left_infos, 2);
}

#[test]
fn size_mismatch_left_right_and_info() {
    let mut s = sync(SyncPolicy::Exact);
    s.push_left_image(img(1));
    let out = s.push_right_image(Img { t: 1, w: 32, h: 48 });
    assert!(out.is_empty());
    assert_eq!(s.drops().size_mismatch, 2);
    // Images agree with each other but not with the camera_info.
    s.push_left_info(Info(640, 480));
    s.push_left_image(img(2));
    assert!(s.push_right_image(img(2)).is_empty());
    assert_eq!(s.drops().size_mismatch, 4);
    assert_eq!(s.drops().total(), 4);
}

#[test]
fn queue_overflow_counts_no_partner() {
    let mut s: StereoSynchronizer<Img, Info> = StereoSynchronizer::new(SyncPolicy::Exact, 3);
    s.push_left_info(Info(64, 48));
    s.push_right_info(Info(64, 48));
    for t in 1..=5 {
        assert!(s.push_left_image(img(t)).is_empty());
    }
    assert_eq!(s.drops().no_partner, 2); // 1 and 2 evicted
    assert!(s.push_right_image(img(2)).is_empty()); // already evicted -> waits, no partner
    assert_eq!(stamps(&s.push_right_image(img(4))), vec![(4, 4)]);
    // left 3 and right 2 were older than the pair.
    assert_eq!(s.drops().no_partner, 4);
    s.flush();
    assert_eq!(s.drops().no_partner, 5); // left 5
    let st = *s.stats();
    assert_eq!(st.left_images + st.right_images, 2 * st.pairs + s.drops().total());
}

#[test]
fn caller_reported_drops_are_counted() {
    let mut s = sync(SyncPolicy::Exact);
    s.record_drop(DropReason::Decode, 1);
    s.record_drop(DropReason::UnsupportedEncoding, 2);
    s.record_drop(DropReason::Superseded, 2);
    assert_eq!(s.drops().total(), 5);
    let names: Vec<_> = s.drops().iter().map(|(r, _)| r.as_str()).collect();
    assert_eq!(names.len(), 6);
    assert!(names.contains(&"superseded"));
}

#[test]
fn stamp_conversion() {
    assert_eq!(stamp_ns(1, 5), 1_000_000_005);
    assert_eq!(stamp_ns(-1, 0), -1_000_000_000);
}
