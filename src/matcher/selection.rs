//! Disparity selection from the aggregated cost S: winner-take-all with a parabola through the
//! winner and its neighbours for the sub-pixel part, the uniqueness test (the winner must beat
//! every non-adjacent level by a margin, as OpenCV's `uniquenessRatio`), and the left-right check
//! that keeps a pixel only when the right view, matched from the same S, points back at it.

use super::aggregation::Aggregated;
use super::row_chunks::map_chunks;

/// The first least cost and its index, or None where the uniqueness test fails (some level outside
/// best ± 1 costs less than best / (1 - uniqueness)) or there is no cost.
#[inline(always)]
pub(super) fn unique_minimum<T: Copy + Ord + Into<u32>>(costs: &[T], uniqueness: f32) -> Option<(usize, T)> {
    // Plain min and position passes vectorise; `min_by_key` over an enumeration does not.
    let best = *costs.iter().min()?;
    let best_d = costs.iter().position(|&c| c == best).unwrap_or(0);
    let slice_min = |s: &[T]| s.iter().copied().min();
    let below = slice_min(&costs[..best_d.saturating_sub(1)]);
    let above = slice_min(costs.get(best_d + 2..).unwrap_or(&[]));
    let rival = match (below, above) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    };
    let unique = !rival.is_some_and(|r| (r.into() as f32) * (1.0 - uniqueness) < best.into() as f32);
    unique.then_some((best_d, best))
}

/// The winner of one pixel's costs: sub-pixel disparity, or NaN where `unique_minimum` fails.
fn winner(costs: &[u16], uniqueness: f32) -> f32 {
    let Some((best_d, best)) = unique_minimum(costs, uniqueness) else {
        return f32::NAN;
    };
    let mut d = best_d as f32;
    if best_d > 0 && best_d + 1 < costs.len() {
        let (a, b, c) = (costs[best_d - 1] as f32, best as f32, costs[best_d + 1] as f32);
        let curvature = a - 2.0 * b + c;
        if curvature > 0.0 {
            d += (a - c) / (2.0 * curvature);
        }
    }
    d
}

/// Runs `per_row(v, out_row)` over the rows of a `width` x `height` map on `threads` threads.
fn by_rows(width: usize, height: usize, threads: usize, per_row: impl Fn(usize, &mut [f32]) + Sync) -> Vec<f32> {
    let mut out = vec![f32::NAN; width * height];
    let rows_per = height.div_ceil(threads.max(1)).max(1);
    map_chunks(&mut out, rows_per * width, |chunk_index, chunk| {
        for (i, row) in chunk.chunks_mut(width).enumerate() {
            per_row(chunk_index * rows_per + i, row);
        }
    });
    out
}

/// Left-view disparities d_L(u, v): the winner over S(u, v, .).
pub fn left_winners(s: &Aggregated, width: usize, height: usize, uniqueness: f32, threads: usize) -> Vec<f32> {
    by_rows(width, height, threads, |v, row| {
        for (u, out) in row.iter_mut().enumerate() {
            *out = winner(s.pixel(v * width + u), uniqueness);
        }
    })
}

/// Right-view disparities d_R(u, v) from the same S: the right pixel u matches the left pixel u + d,
/// whose cost at d is S(u + d, v, d). Levels whose left pixel falls off the image are not candidates.
pub fn right_winners(s: &Aggregated, width: usize, height: usize, uniqueness: f32, threads: usize) -> Vec<f32> {
    by_rows(width, height, threads, |v, row| {
        let levels = s.levels;
        let sums = &s.sum[v * width * levels..(v + 1) * width * levels];
        let mut costs = vec![0u16; levels];
        for (u, out) in row.iter_mut().enumerate() {
            // S(u + d, v, d) lies levels + 1 values after S(u + d - 1, v, d - 1).
            let costs = &mut costs[..levels.min(width - u)];
            for (d, c) in costs.iter_mut().enumerate() {
                *c = sums[(u + d) * levels + d];
            }
            *out = winner(costs, uniqueness);
        }
    })
}

/// Keeps d_L(u) only where |d_L(u) - d_R(u - d_L(u))| <= `max_diff` (OpenCV's `disp12MaxDiff`), and
/// the same for the right view. Both maps are changed in place (NaN where rejected).
pub fn left_right_check(left: &mut [f32], right: &mut [f32], width: usize, max_diff: f32) {
    let check = |own: &[f32], other: &[f32], sign: f32| -> Vec<bool> {
        own.iter()
            .enumerate()
            .map(|(i, &d)| {
                if !d.is_finite() {
                    return false;
                }
                let (row, u) = (i - i % width, (i % width) as f32);
                let target = (u - sign * d).round();
                if target < 0.0 || target >= width as f32 {
                    return false;
                }
                let back = other[row + target as usize];
                back.is_finite() && (back - d).abs() <= max_diff
            })
            .collect()
    };
    let keep_left = check(left, right, 1.0);
    let keep_right = check(right, left, -1.0);
    for (d, keep) in left.iter_mut().zip(keep_left) {
        if !keep {
            *d = f32::NAN;
        }
    }
    for (d, keep) in right.iter_mut().zip(keep_right) {
        if !keep {
            *d = f32::NAN;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one_pixel(costs: &[u16]) -> Aggregated {
        Aggregated { sum: costs.to_vec(), levels: costs.len() }
    }

    #[test]
    fn parabola_finds_the_sub_pixel_minimum() {
        // Samples of (d - 3.25)^2: the parabola through d = 2, 3, 4 has its vertex at 3.25.
        let costs: Vec<u16> = (0..8).map(|d| (100.0 * (d as f32 - 3.25).powi(2)) as u16 + 10).collect();
        let d = left_winners(&one_pixel(&costs), 1, 1, 0.0, 1)[0];
        assert!((d - 3.25).abs() < 0.02, "{d}");
    }

    #[test]
    fn a_second_minimum_fails_the_uniqueness_test() {
        let costs = [50, 10, 50, 50, 11, 50];
        assert!(left_winners(&one_pixel(&costs), 1, 1, 0.1, 1)[0].is_nan());
        assert_eq!(left_winners(&one_pixel(&costs), 1, 1, 0.0, 1)[0].round(), 1.0);
    }

    #[test]
    fn left_right_check_rejects_inconsistent_pairs() {
        // Row of 6: left pixel 4 says d 2 (-> right pixel 2, which says 2: kept); left 5 says d 1
        // (-> right 4, which says 3: rejected).
        let mut left = vec![f32::NAN, f32::NAN, f32::NAN, f32::NAN, 2.0, 1.0];
        let mut right = vec![f32::NAN, f32::NAN, 2.0, f32::NAN, 3.0, f32::NAN];
        left_right_check(&mut left, &mut right, 6, 1.0);
        assert_eq!(left[4], 2.0);
        assert!(left[5].is_nan());
        assert_eq!(right[2], 2.0);
        assert!(right[4].is_nan(), "right 4 -> left 7 is off the image");
    }
}
