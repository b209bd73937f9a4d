//! The uniqueness constraint on a left-view disparity map, and the fill it allows (not in the
//! paper; classical stereo's occlusion handling). Left pixel x with disparity d(x) matches right
//! pixel m(x), x - d(x) rounded (`image_io::matched_column`), and a right pixel shows one surface
//! point: where several left pixels of a row claim the same one, the one that matches there best
//! (the lowest matching `cost`; on a tie the larger disparity, the nearer surface) keeps it and
//! the others *lose* it.
//! - At an occlusion the hidden background pixels lose to the foreground the right view sees.
//! - Where the foreground's estimate has bled over the occlusion, as window-based matching's
//!   does, the bled pixels (background texture looked up at the foreground's disparity) lose to
//!   the background pixels beside the occlusion, which match.
//! - A pixel whose match lies outside the right image has none: the columns the frame's edge
//!   hides from the right camera. Where the network puts its first columns near 0 instead, they
//!   keep right-view pixels no one else claims: a row's start that keeps its pixels but is
//!   narrower than the losing run after it is taken as those columns too (`edge_band`).
//!
//! A losing run gets the smaller disparity beside it: the background's, since a left-view
//! occlusion lies left of the surface that hides it; at the row's start, the median of the first
//! pixels after it (`EDGE_SAMPLES`); at its end, the one beside it. Measured on the dev scenes in
//! BENCHMARKS.md ("The visibility fill").

use crate::error::{Error, Result};
use crate::image_io::{matched_column, DisparityMap};

/// The columns the frame's edge hides at the row's start (`edge_band`) take the median of this
/// many finite disparities after them: from one pixel's estimate it would spread one error over
/// the whole band (dev scenes, BENCHMARKS.md).
pub const EDGE_SAMPLES: usize = 15;

/// Half-size of the window over which the census cost that settles a claim is averaged
/// (`census::Pair::cost_at`): 5x5 (dev scenes, BENCHMARKS.md).
pub const COST_WINDOW_HALF: usize = 2;

/// Per pixel (row-major), whether it loses the right-view pixel it matches to another pixel of
/// its row with a lower `cost` (one per pixel, row-major), or looks outside the right image.
/// Non-finite pixels claim nothing and lose nothing.
pub fn conflicts(disparity: &DisparityMap, cost: &[f32]) -> Result<Vec<bool>> {
    if cost.len() != disparity.data.len() {
        return Err(Error::Input(format!(
            "visibility: {} costs for a map of {} pixels",
            cost.len(),
            disparity.data.len()
        )));
    }
    // A width of 0 with data (never made by `from_tensor`): each pixel its own row.
    let width = disparity.width.max(1);
    let mut lost = vec![false; disparity.data.len()];
    let mut owner = vec![usize::MAX; width];
    let rows = disparity.data.chunks_exact(width).zip(cost.chunks_exact(width));
    for ((row, cost), lost) in rows.zip(lost.chunks_exact_mut(width)) {
        owner.fill(usize::MAX);
        for (x, &d) in row.iter().enumerate() {
            let Some(m) = matched_column(x, d, width) else {
                lost[x] = d.is_finite();
                continue;
            };
            let claimed = &mut owner[m];
            if *claimed == usize::MAX {
                *claimed = x;
                continue;
            }
            let held = *claimed;
            if cost[x] < cost[held] || (cost[x] == cost[held] && d > row[held]) {
                lost[held] = true;
                *claimed = x;
            } else {
                lost[x] = true;
            }
        }
    }
    Ok(lost)
}

/// Fills every run of pixels that lose their match (`conflicts`) with the smaller finite
/// disparity beside it, one at the row's end with the one before it, and the columns the frame's
/// edge hides (`edge_band`) with the median of the `EDGE_SAMPLES` finite disparities after them. A run with nothing finite to
/// take stays as it is. Returns which pixels were filled (row-major).
pub fn fill_conflicts(disparity: &mut DisparityMap, cost: &[f32]) -> Result<Vec<bool>> {
    let lost = conflicts(disparity, cost)?;
    let mut filled = vec![false; lost.len()];
    let width = disparity.width.max(1);
    let rows = disparity.data.chunks_exact_mut(width).zip(lost.chunks_exact(width));
    for ((row, l), f) in rows.zip(filled.chunks_exact_mut(width)) {
        fill_runs(row, l, f);
    }
    Ok(filled)
}

fn fill_runs(row: &mut [f32], lost: &[bool], filled: &mut [bool]) {
    let width = row.len();
    let edge = edge_band(lost);
    // A losing run from column 0 is in the edge band: every run below starts after column 0.
    let mut x = edge;
    while x < width {
        if !lost[x] {
            x += 1;
            continue;
        }
        let start = x;
        while x < width && lost[x] {
            x += 1;
        }
        let beside = |i: Option<usize>| i.map(|i| row[i]).filter(|d| d.is_finite());
        let value = match (beside(Some(start - 1)), beside((x < width).then_some(x))) {
            (Some(l), Some(r)) => Some(l.min(r)),
            (l, r) => l.or(r),
        };
        if let Some(v) = value {
            row[start..x].fill(v);
            filled[start..x].fill(true);
        }
    }
    // The frame's edge: filled last, from what the row's other fills leave after it.
    if edge > 0 {
        let mut seen: Vec<f32> = row[edge..].iter().copied().filter(|d| d.is_finite()).take(EDGE_SAMPLES).collect();
        if !seen.is_empty() {
            let mid = seen.len() / 2;
            let (_, median, _) = seen.select_nth_unstable_by(mid, f32::total_cmp);
            row[..edge].fill(*median);
            filled[..edge].fill(true);
        }
    }
}

/// The columns of a row the frame's edge hides, [0, end): a losing run from the first column on;
/// or the row's first losing run and the pixels before it, where those are fewer than it. At
/// column u the cost volume has no right-view feature beyond disparity u, so where the surface
/// after the edge lies farther out the network's first columns come out near 0: they claim
/// right-view pixels no one else claims and keep them, and without this the run after them
/// would take their disparity (Books' pair 1-2 on the stream, BENCHMARKS.md).
fn edge_band(lost: &[bool]) -> usize {
    let first = lost.iter().position(|&l| l).unwrap_or(lost.len());
    let end = first + lost[first..].iter().position(|&l| !l).unwrap_or(lost.len() - first);
    if first == 0 || first < end - first {
        end
    } else {
        0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map(rows: &[&[f32]]) -> DisparityMap {
        DisparityMap { width: rows[0].len(), height: rows.len(), data: rows.concat() }
    }

    #[test]
    fn a_visible_surface_is_left_alone_but_for_the_columns_the_frames_edge_hides() {
        // Fronto-parallel, slanted away (m grows by 1.5 a pixel), and a step down (a disocclusion
        // in the right view, not an occlusion in the left). The columns x < d - 0.5 look left of
        // the right image: no right pixel sees them, and they take the median of the pixels
        // seen after them.
        let mut d =
            map(&[&[3.0; 8], &[4.5, 4.0, 3.5, 3.0, 2.5, 2.0, 1.5, 1.0], &[5.0, 5.0, 5.0, 5.0, 1.0, 1.0, 1.0, 1.0]]);
        let filled = fill_conflicts(&mut d, &[1.0; 24]).unwrap();
        let hidden = |n: usize| (0..8).map(move |x| x < n);
        assert_eq!(filled, hidden(3).chain(hidden(3)).chain(hidden(4)).collect::<Vec<_>>());
        assert_eq!(d.data[..8], [3.0; 8]);
        assert_eq!(d.data[8..16], [2.0, 2.0, 2.0, 3.0, 2.5, 2.0, 1.5, 1.0]);
        // A foreground cut by the frame's edge, seen by no right pixel, gets what is seen beside it.
        assert_eq!(d.data[16..], [1.0; 8]);
    }

    #[test]
    fn a_surface_the_right_view_sees_shrunk_keeps_one_pixel_of_each_right_pixel() {
        // m grows by 0.5 a pixel: two left pixels to each right pixel. The worse match of each
        // pair takes its smaller neighbour, within half a pixel of its own.
        let row = [0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5];
        let mut d = map(&[&row]);
        let cost = [1.0, 3.0, 1.0, 3.0, 1.0, 3.0, 1.0, 3.0];
        let filled = fill_conflicts(&mut d, &cost).unwrap();
        // m = 0, 1, 1, 2, 2, 3, 3, 4 (halves round up).
        assert_eq!(filled, [false, true, false, true, false, true, false, false]);
        assert!(d.data.iter().zip(&row).all(|(a, b)| (a - b).abs() <= 0.5));
    }

    #[test]
    fn at_an_occlusion_the_hidden_pixels_lose_to_the_foreground() {
        // Background at 0, foreground at 3 from x = 7: the right view sees the foreground's x = 7..9
        // where the left view's x = 4..6 would match (m = 3, 4, 5). The hidden pixels match worse
        // (cost 20), and on equal costs the nearer surface keeps the match as well.
        let d = map(&[&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 3.0, 3.0, 3.0]]);
        let hidden = [false, false, false, false, true, true, true, false, false, false];
        let cost = [2.0, 2.0, 2.0, 2.0, 20.0, 20.0, 20.0, 2.0, 2.0, 2.0];
        assert_eq!(conflicts(&d, &cost).unwrap(), hidden);
        assert_eq!(conflicts(&d, &[2.0; 10]).unwrap(), hidden);
        let mut filled = d.clone();
        assert_eq!(fill_conflicts(&mut filled, &cost).unwrap(), hidden);
        assert_eq!(filled.data, d.data, "the hidden pixels had the background's disparity already");
    }

    #[test]
    fn a_foreground_bled_over_the_occlusion_loses_to_the_background_that_matches() {
        // The same scene, the foreground's 3 bled over the occlusion x = 4..6, as window matching
        // does: x = 4..6 (m = 0, 1, 2) claim the right pixels of the background's x = 1..3,
        // which match there (cost 2) where the bled pixels do not (cost 20). They get the
        // background's disparity; x = 1..3 keep theirs.
        let mut d = map(&[&[0.0, 0.0, 0.0, 0.0, 3.0, 3.0, 3.0, 3.0, 3.0, 3.0]]);
        let cost = [2.0, 2.0, 2.0, 2.0, 20.0, 20.0, 20.0, 2.0, 2.0, 2.0];
        let filled = fill_conflicts(&mut d, &cost).unwrap();
        assert_eq!(filled, [false, false, false, false, true, true, true, false, false, false]);
        assert_eq!(d.data, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 3.0, 3.0, 3.0]);
        // The z-buffer alone (equal costs) would keep the bled foreground and lose the background
        // beside it: shown 3 px further from the frame's edge, where `edge_band` would take a
        // background narrower than the run after it for the edge.
        let mut z = map(&[&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 3.0, 3.0, 3.0, 3.0, 3.0, 3.0]]);
        let lost = fill_conflicts(&mut z, &[2.0; 13]).unwrap();
        assert_eq!(lost, [false, false, false, false, true, true, true, false, false, false, false, false, false]);
        // At the row's start, a losing run gets the median of what follows it.
        // (All three claim m = 0; the last matches best.)
        let mut d = map(&[&[0.0, 1.0, 2.0, 2.0]]);
        assert_eq!(fill_conflicts(&mut d, &[9.0, 9.0, 1.0, 1.0]).unwrap(), [true, true, false, false]);
        assert_eq!(d.data, [2.0, 2.0, 2.0, 2.0]);
    }

    #[test]
    fn first_columns_near_0_before_a_hidden_run_are_the_frames_edge() {
        // Row 80 of Books 1-2 at third size, the shipped weights (rounded): the surface after the
        // edge lies at 6, so x = 0..5 are hidden from the right camera; the network gives its
        // first columns about 0 (no right-view feature beyond u at column u), x = 2..6 lose to
        // x = 8..12, x = 7 looks outside, and x = 0, 1 claim right pixels no one else does.
        let row = [0.1, 0.15, 0.3, 0.3, 0.3, 0.3, 0.3, 10.0, 6.0, 6.0, 6.0, 6.0, 6.0, 6.0, 6.0, 6.0];
        let cost = [25.0, 25.0, 25.0, 25.0, 25.0, 25.0, 25.0, 30.0, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0];
        let mut d = map(&[&row]);
        let filled = fill_conflicts(&mut d, &cost).unwrap();
        assert_eq!(&filled[..9], [true, true, true, true, true, true, true, true, false]);
        assert!(d.data.iter().all(|&v| v == 6.0), "{:?}", d.data);
        // A background at the edge at least as wide as the occlusion after it is kept.
        let mut d = map(&[&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0]]);
        let filled = fill_conflicts(&mut d, &[2.0; 12]).unwrap();
        assert_eq!(filled, [false, false, false, false, true, true, false, false, false, false, false, false]);
        assert_eq!(d.data[..6], [0.0; 6]);
    }

    #[test]
    fn non_finite_pixels_and_costs_are_kept_and_not_used() {
        let mut d = map(&[&[2.0, f32::NAN, 2.0, 5.0, 5.0], &[f32::INFINITY; 5]]);
        let mut cost = vec![1.0; 10];
        cost[3] = f32::NAN;
        fill_conflicts(&mut d, &cost).unwrap();
        assert!(d.data[1].is_nan());
        assert!(d.data[5..].iter().all(|v| *v == f32::INFINITY));
    }

    #[test]
    fn degenerate_sizes_and_a_wrong_cost_length_do_not_panic() {
        for (w, h) in [(1, 1), (1, 5), (5, 1), (0, 0)] {
            let mut d = DisparityMap { width: w, height: h, data: vec![0.0; w * h] };
            assert_eq!(fill_conflicts(&mut d, &vec![0.0; w * h]).unwrap(), vec![false; w * h]);
        }
        // A map whose width disagrees with its data (never made by `from_tensor`): each pixel its
        // own row, looking outside it at 1 and with nothing beside it to take.
        let mut d = DisparityMap { width: 0, height: 3, data: vec![1.0; 3] };
        assert_eq!(conflicts(&d, &[0.0; 3]).unwrap(), vec![true; 3]);
        assert_eq!(fill_conflicts(&mut d, &[0.0; 3]).unwrap(), vec![false; 3]);
        assert!(conflicts(&d, &[0.0; 2]).is_err());
    }
}
