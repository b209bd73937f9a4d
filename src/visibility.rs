//! The visibility constraint on a left-view disparity map, and the fill it allows (not in the
//! paper; classical stereo's occlusion handling). Left pixel x with disparity d(x) matches right
//! pixel m(x) = x - d(x). Where a pixel x' > x matches at or left of that, m(x') <= m(x), the
//! right camera sees x' there and x is hidden from it: x is *covered*. A visible surface keeps
//! m increasing along the row, so a covered run is either an occlusion or an estimate that folds
//! over itself, and in both the estimate there has no match to stand on. Each run gets the
//! smaller of the disparities beside it (the background's: a left-view occlusion lies left of
//! the surface in front that hides it). Measured on the dev scenes in BENCHMARKS.md.

use crate::image_io::DisparityMap;

/// Fills every covered run of `disparity`'s rows with the smaller finite disparity beside it
/// (the one beside it, at the image's edge; the run stays as it is without either). Non-finite
/// pixels are neither covered nor a fill's source. Returns which pixels were filled (row-major).
pub fn fill_covered(disparity: &mut DisparityMap) -> Vec<bool> {
    let covered = covered(disparity);
    let mut filled = vec![false; covered.len()];
    let width = disparity.width.max(1);
    let rows = disparity.data.chunks_exact_mut(width).zip(covered.chunks_exact(width));
    for ((row, c), f) in rows.zip(filled.chunks_exact_mut(width)) {
        fill_runs(row, c, f);
    }
    filled
}

/// Per pixel (row-major), whether the visibility constraint says no right-view pixel sees it.
pub fn covered(disparity: &DisparityMap) -> Vec<bool> {
    // A width of 0 with data (never made by `from_tensor`): each pixel its own row, none covered.
    let width = disparity.width.max(1);
    let mut out = vec![false; disparity.data.len()];
    for (row, c) in disparity.data.chunks_exact(width).zip(out.chunks_exact_mut(width)) {
        mark_covered(row, c);
    }
    out
}

/// covered[x]: some x' > x matches at or left of x's match (m(x') <= m(x)).
fn mark_covered(row: &[f32], covered: &mut [bool]) {
    // The leftmost match of the pixels to the right of x, scanning from the row's right end.
    let mut leftmost = f32::INFINITY;
    for (x, (&d, c)) in row.iter().zip(covered.iter_mut()).enumerate().rev() {
        let m = x as f32 - d;
        *c = d.is_finite() && leftmost <= m;
        if d.is_finite() {
            leftmost = leftmost.min(m);
        }
    }
}

fn fill_runs(row: &mut [f32], covered: &[bool], filled: &mut [bool]) {
    let (width, mut x) = (row.len(), 0);
    while x < width {
        if !covered[x] {
            x += 1;
            continue;
        }
        let start = x;
        while x < width && covered[x] {
            x += 1;
        }
        let beside = |i: Option<usize>| i.map(|i| row[i]).filter(|d| d.is_finite());
        let value = match (beside(start.checked_sub(1)), beside((x < width).then_some(x))) {
            (Some(l), Some(r)) => Some(l.min(r)),
            (l, r) => l.or(r),
        };
        if let Some(v) = value {
            row[start..x].fill(v);
            filled[start..x].fill(true);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn count(filled: Vec<bool>) -> usize {
        filled.iter().filter(|f| **f).count()
    }

    fn map(rows: &[&[f32]]) -> DisparityMap {
        DisparityMap { width: rows[0].len(), height: rows.len(), data: rows.concat() }
    }

    #[test]
    fn a_visible_surface_is_left_alone() {
        // Fronto-parallel, slanted (m still increasing), and a step down (a disocclusion in the
        // right view, not an occlusion in the left).
        let mut d =
            map(&[&[3.0; 8], &[1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5], &[5.0, 5.0, 5.0, 5.0, 1.0, 1.0, 1.0, 1.0]]);
        let before = d.data.clone();
        assert_eq!(count(fill_covered(&mut d)), 0);
        assert_eq!(d.data, before);
    }

    #[test]
    fn an_occlusion_is_covered_and_keeps_the_background() {
        // Background at 1, foreground at 4 from x = 7: the right view sees the foreground's x = 7..9
        // where the left view's x = 4..6 would match (m = 3, 4, 5), so those are the occlusion.
        let mut d = map(&[&[1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 4.0, 4.0, 4.0]]);
        assert_eq!(covered(&d), [false, false, false, false, true, true, true, false, false, false]);
        let before = d.data.clone();
        assert_eq!(count(fill_covered(&mut d)), 3);
        assert_eq!(d.data, before);
    }

    #[test]
    fn a_covered_run_gets_the_smaller_disparity_beside_it() {
        // The same occlusion estimated between the two surfaces, x = 4..6 at 1.5, 3, 3 (m = 2.5,
        // 2, 3): x = 5 lands left of x = 3 and 4 (m = 2, 2.5), x = 7 (m = 3) on x = 6. The run
        // x = 3..4 gets the background beside it; x = 6 gets x = 5's 3, the smaller beside it,
        // which it had.
        let mut d = map(&[&[1.0, 1.0, 1.0, 1.0, 1.5, 3.0, 3.0, 4.0, 4.0, 4.0]]);
        let filled = fill_covered(&mut d);
        assert_eq!(filled, [false, false, false, true, true, false, true, false, false, false]);
        assert_eq!(d.data, [1.0, 1.0, 1.0, 1.0, 1.0, 3.0, 3.0, 4.0, 4.0, 4.0]);
        // At the image's edge, the one beside it.
        let mut d = map(&[&[3.0, 1.0, 5.0, 5.0]]);
        assert_eq!(count(fill_covered(&mut d)), 2);
        assert_eq!(d.data, [5.0, 5.0, 5.0, 5.0]);
    }

    #[test]
    fn non_finite_pixels_are_kept_and_not_used() {
        let mut d = map(&[&[2.0, f32::NAN, 2.0, 5.0, 5.0], &[f32::INFINITY; 5]]);
        fill_covered(&mut d);
        assert!(d.data[1].is_nan());
        assert!(d.data[5..].iter().all(|v| *v == f32::INFINITY));
    }

    #[test]
    fn degenerate_sizes_do_not_panic() {
        for (w, h) in [(1, 1), (1, 5), (5, 1), (0, 0)] {
            let mut d = DisparityMap { width: w, height: h, data: vec![1.0; w * h] };
            assert_eq!(fill_covered(&mut d), vec![false; w * h]);
            assert_eq!(covered(&d).len(), w * h);
        }
        // A map whose width disagrees with its data (never made by `from_tensor`).
        let mut d = DisparityMap { width: 0, height: 3, data: vec![1.0; 3] };
        assert_eq!(fill_covered(&mut d), vec![false; 3]);
    }
}
