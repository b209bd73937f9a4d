//! Four-input stereo synchronizer (left/right image, left/right camera_info), the job
//! `message_filters` does for stereo_image_proc, without any clock or DDS so that the live node
//! and the offline replay pair frames identically.
//!
//! Pairing of the two images:
//! * [`SyncPolicy::Exact`] (default, `approximate_sync: false`): left and right stamps are equal.
//! * [`SyncPolicy::ApproximateEpsilon`] (`approximate_sync: true`,
//!   `approximate_sync_tolerance_seconds > 0`): stamps differ by at most the tolerance; among all
//!   queued candidates the nearest pair goes first. A pair is committed as soon as it is within
//!   the tolerance, so choose a tolerance below half the frame period.
//! * [`SyncPolicy::ApproximateNearest`] (`approximate_sync: true`, tolerance `0.0`, like
//!   message_filters' ApproximateTime): a left image is paired with its nearest right image once a
//!   right image at least as new has been seen (and vice versa), so the nearest is certain.
//!
//! Output is monotonic per side, as in message_filters: once a pair is emitted, queued or late
//! images older than it can no longer be paired and are dropped as [`DropReason::NoPartner`].
//!
//! Camera info: each side's *latest* camera_info is used for every pair (the Isaac ROS decoder's
//! `cache_camera_info: true` behaviour): camera_info stamps are not matched, so drivers that stamp
//! camera_info differently from the image still work. A matched pair waits (in a bounded queue)
//! until both camera_infos have arrived, so the first frames of a bag are not lost to arrival
//! order.
//!
//! Accounting: every image (left or right) that enters is either part of exactly one emitted pair
//! or counted once in [`DropCounters`] with its reason; camera_info messages are consumed by the
//! cache and never counted as drops.

use std::collections::VecDeque;

use crate::drops::{DropCounters, DropReason};

/// Nanoseconds since the epoch of the stamp's clock (ROS time or sim time; never compared with
/// "now" here).
pub type StampNs = i64;

/// Converts a `builtin_interfaces/Time` (sec, nanosec) to nanoseconds.
pub fn stamp_ns(sec: i32, nanosec: u32) -> StampNs {
    i64::from(sec) * 1_000_000_000 + i64::from(nanosec)
}

/// What the synchronizer needs from an image: its header stamp and its size.
pub trait SyncImage {
    fn stamp_ns(&self) -> StampNs;
    /// (width, height) in pixels.
    fn dims(&self) -> (u32, u32);
}

/// What the synchronizer needs from a camera_info: the size of the image it describes.
pub trait SyncInfo {
    /// (width, height) of the images this camera_info describes.
    fn image_dims(&self) -> (u32, u32);
}

impl SyncImage for sssmnet_msgs::sensor_msgs::Image {
    fn stamp_ns(&self) -> StampNs {
        stamp_ns(self.header.stamp.sec, self.header.stamp.nanosec)
    }
    fn dims(&self) -> (u32, u32) {
        (self.width, self.height)
    }
}

impl SyncInfo for sssmnet_msgs::sensor_msgs::CameraInfo {
    /// The size of the published image: the ROI if one is set, else the full sensor size, divided
    /// by the binning (image_geometry's convention; binning 0 means 1).
    fn image_dims(&self) -> (u32, u32) {
        let (w, h) = if self.roi.width > 0 && self.roi.height > 0 {
            (self.roi.width, self.roi.height)
        } else {
            (self.width, self.height)
        };
        (w / self.binning_x.max(1), h / self.binning_y.max(1))
    }
}

/// How left and right images are paired.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SyncPolicy {
    /// Equal stamps.
    Exact,
    /// |left − right| ≤ tolerance, nearest first.
    ApproximateEpsilon { tolerance_ns: i64 },
    /// Nearest partner, committed once no later message can be nearer.
    ApproximateNearest,
}

impl SyncPolicy {
    /// The policy stereo_image_proc would pick from its parameters.
    pub fn from_params(approximate_sync: bool, tolerance_seconds: f64) -> Self {
        if !approximate_sync {
            SyncPolicy::Exact
        } else if tolerance_seconds > 0.0 {
            SyncPolicy::ApproximateEpsilon { tolerance_ns: (tolerance_seconds * 1e9).round() as i64 }
        } else {
            SyncPolicy::ApproximateNearest
        }
    }
}

/// Inputs seen and pairs emitted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SyncStats {
    pub left_images: u64,
    pub right_images: u64,
    pub left_infos: u64,
    pub right_infos: u64,
    pub pairs: u64,
}

/// A synchronized stereo frame.
#[derive(Debug, Clone, PartialEq)]
pub struct SyncedPair<I, C> {
    pub left: I,
    pub right: I,
    pub left_info: C,
    pub right_info: C,
    /// The left image's stamp; outputs are stamped with it (never with "now").
    pub stamp_ns: StampNs,
    /// right stamp − left stamp (0 for exact sync).
    pub skew_ns: i64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    Left,
    Right,
}

/// The synchronizer. `I` is the image type, `C` the camera_info type; both are cloned only for
/// camera_info (each pair gets a copy of the cached infos).
pub struct StereoSynchronizer<I, C> {
    policy: SyncPolicy,
    queue_size: usize,
    left: VecDeque<I>,
    right: VecDeque<I>,
    left_info: Option<C>,
    right_info: Option<C>,
    /// Matched pairs waiting for camera_info.
    pending: VecDeque<(I, I)>,
    /// Stamps of the last emitted (or pending) pair; older images cannot pair any more.
    last_matched: Option<(StampNs, StampNs)>,
    newest_seen: [Option<StampNs>; 2],
    drops: DropCounters,
    stats: SyncStats,
}

impl<I: SyncImage, C: SyncInfo + Clone> StereoSynchronizer<I, C> {
    /// `queue_size` bounds each image queue and the camera_info wait queue (0 is taken as 1).
    pub fn new(policy: SyncPolicy, queue_size: usize) -> Self {
        StereoSynchronizer {
            policy,
            queue_size: queue_size.max(1),
            left: VecDeque::new(),
            right: VecDeque::new(),
            left_info: None,
            right_info: None,
            pending: VecDeque::new(),
            last_matched: None,
            newest_seen: [None, None],
            drops: DropCounters::default(),
            stats: SyncStats::default(),
        }
    }

    pub fn policy(&self) -> SyncPolicy {
        self.policy
    }

    pub fn drops(&self) -> &DropCounters {
        &self.drops
    }

    pub fn stats(&self) -> &SyncStats {
        &self.stats
    }

    /// Counts drops that happen outside the synchronizer (decode errors, unsupported encodings,
    /// the newest-wins hand-off), so that one set of counters describes the whole input path.
    pub fn record_drop(&mut self, reason: DropReason, n: u64) {
        self.drops.add(reason, n);
    }

    pub fn push_left_image(&mut self, image: I) -> Vec<SyncedPair<I, C>> {
        self.push_image(Side::Left, image)
    }

    pub fn push_right_image(&mut self, image: I) -> Vec<SyncedPair<I, C>> {
        self.push_image(Side::Right, image)
    }

    pub fn push_left_info(&mut self, info: C) -> Vec<SyncedPair<I, C>> {
        self.stats.left_infos += 1;
        self.left_info = Some(info);
        self.release_pending()
    }

    pub fn push_right_info(&mut self, info: C) -> Vec<SyncedPair<I, C>> {
        self.stats.right_infos += 1;
        self.right_info = Some(info);
        self.release_pending()
    }

    /// End of stream: every image still queued counts as NoPartner, every matched pair still
    /// waiting for camera_info as NoCameraInfo.
    pub fn flush(&mut self) {
        let unpaired = (self.left.len() + self.right.len()) as u64;
        self.drops.add(DropReason::NoPartner, unpaired);
        self.drops.add(DropReason::NoCameraInfo, 2 * self.pending.len() as u64);
        self.left.clear();
        self.right.clear();
        self.pending.clear();
    }

    fn push_image(&mut self, side: Side, image: I) -> Vec<SyncedPair<I, C>> {
        let t = image.stamp_ns();
        let idx = side as usize;
        match side {
            Side::Left => self.stats.left_images += 1,
            Side::Right => self.stats.right_images += 1,
        }
        self.newest_seen[idx] = Some(self.newest_seen[idx].map_or(t, |s| s.max(t)));
        if let Some(last) = self.last_matched {
            let last_t = if side == Side::Left { last.0 } else { last.1 };
            if t <= last_t {
                // Too late: its partner slot is already in the past (message_filters behaviour).
                self.drops.add(DropReason::NoPartner, 1);
                return Vec::new();
            }
        }
        let queue = match side {
            Side::Left => &mut self.left,
            Side::Right => &mut self.right,
        };
        // Keep the queue sorted by stamp so eviction takes the oldest even with reordering.
        let pos = queue.partition_point(|q| q.stamp_ns() <= t);
        queue.insert(pos, image);
        while queue.len() > self.queue_size {
            queue.pop_front();
            self.drops.add(DropReason::NoPartner, 1);
        }
        self.match_images();
        self.release_pending()
    }

    /// Moves every acceptable (left, right) match, nearest first, into `pending`.
    fn match_images(&mut self) {
        while let Some((i, j)) = self.best_match() {
            let (Some(l), Some(r)) = (self.left.remove(i), self.right.remove(j)) else {
                break; // indices come from best_match, so both exist
            };
            let (tl, tr) = (l.stamp_ns(), r.stamp_ns());
            self.last_matched = Some((tl, tr));
            // Older images on either side can no longer pair (monotonic output).
            let old_left = self.left.iter().take_while(|q| q.stamp_ns() <= tl).count();
            let old_right = self.right.iter().take_while(|q| q.stamp_ns() <= tr).count();
            self.left.drain(..old_left);
            self.right.drain(..old_right);
            self.drops.add(DropReason::NoPartner, (old_left + old_right) as u64);
            if l.dims() != r.dims() {
                self.drops.add(DropReason::SizeMismatch, 2);
                continue;
            }
            self.pending.push_back((l, r));
            while self.pending.len() > self.queue_size {
                self.pending.pop_front();
                self.drops.add(DropReason::NoCameraInfo, 2);
            }
        }
    }

    fn best_match(&self) -> Option<(usize, usize)> {
        let dist = |i: usize, j: usize| (self.left[i].stamp_ns() - self.right[j].stamp_ns()).saturating_abs();
        // Index of the nearest queued partner of each image (for ApproximateNearest).
        let nearest_right = |i: usize| (0..self.right.len()).min_by_key(|&j| dist(i, j));
        let nearest_left = |j: usize| (0..self.left.len()).min_by_key(|&i| dist(i, j));
        let newest_left = self.newest_seen[Side::Left as usize];
        let newest_right = self.newest_seen[Side::Right as usize];
        let mut best: Option<(i64, usize, usize)> = None;
        for i in 0..self.left.len() {
            for j in 0..self.right.len() {
                let d = dist(i, j);
                let ok = match self.policy {
                    SyncPolicy::Exact => d == 0,
                    SyncPolicy::ApproximateEpsilon { tolerance_ns } => d <= tolerance_ns,
                    // Mutually nearest, and no later arrival can be nearer: a message at least
                    // as new as each one has been seen on the other side.
                    SyncPolicy::ApproximateNearest => {
                        d == 0
                            || (nearest_right(i) == Some(j)
                                && nearest_left(j) == Some(i)
                                && newest_right.is_some_and(|s| s >= self.left[i].stamp_ns())
                                && newest_left.is_some_and(|s| s >= self.right[j].stamp_ns()))
                    }
                };
                if ok && best.is_none_or(|(bd, _, _)| d < bd) {
                    best = Some((d, i, j));
                }
            }
        }
        best.map(|(_, i, j)| (i, j))
    }

    fn release_pending(&mut self) -> Vec<SyncedPair<I, C>> {
        let mut out = Vec::new();
        let (Some(li), Some(ri)) = (&self.left_info, &self.right_info) else {
            return out;
        };
        while let Some((l, r)) = self.pending.pop_front() {
            if l.dims() != li.image_dims() || r.dims() != ri.image_dims() {
                self.drops.add(DropReason::SizeMismatch, 2);
                continue;
            }
            let (tl, tr) = (l.stamp_ns(), r.stamp_ns());
            self.stats.pairs += 1;
            out.push(SyncedPair {
                left: l,
                right: r,
                left_info: li.clone(),
                right_info: ri.clone(),
                stamp_ns: tl,
                skew_ns: tr - tl,
            });
        }
        out
    }
}

#[cfg(test)]
mod tests;
