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
    match unique_minimum(costs, uniqueness) {
        Some((best_d, best)) => sub_pixel(costs, best_d, best),
        None => f32::NAN,
    }
}

/// The winner `best_d` moved by the vertex of the parabola through it and its neighbours.
#[inline(always)]
fn sub_pixel(costs: &[u16], best_d: usize, best: u16) -> f32 {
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

/// `winner` in AVX2 code: the minimum, its first position and the rival of `unique_minimum`, 16
/// levels at a time. The portable form over unsigned 16-bit costs does not vectorise on the
/// baseline x86-64 (SSE2 has no unsigned 16-bit minimum) and took as long as the aggregation.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    /// Levels per vector.
    pub(super) const LANES: usize = 16;

    /// Whether this CPU can run [`winner`].
    pub(super) fn available() -> bool {
        is_x86_feature_detected!("avx2") && is_x86_feature_detected!("sse4.1")
    }

    /// The starts of the vectors covering `n` >= 16 costs; the last one overlaps the one before
    /// where 16 does not divide `n` (each pass below gives the same answer over a level twice).
    #[inline(always)]
    fn starts(n: usize) -> impl Iterator<Item = usize> {
        (0..n / LANES).map(|i| i * LANES).chain((!n.is_multiple_of(LANES)).then_some(n - LANES))
    }

    #[inline(always)]
    unsafe fn load(costs: &[u16], start: usize) -> __m256i {
        debug_assert!(start + LANES <= costs.len());
        _mm256_loadu_si256(costs.as_ptr().add(start) as *const __m256i)
    }

    #[inline(always)]
    unsafe fn horizontal_min(v: __m256i) -> u16 {
        let m = _mm_min_epu16(_mm256_castsi256_si128(v), _mm256_extracti128_si256::<1>(v));
        _mm_cvtsi128_si32(_mm_minpos_epu16(m)) as u16
    }

    /// `super::winner` of at least 16 costs (at most 32767: `SgmConfig::validate` allows 1024).
    ///
    /// # Safety
    /// The CPU must have AVX2 and SSE4.1 ([`available`]).
    #[target_feature(enable = "avx2,sse4.1")]
    pub(super) unsafe fn winner(costs: &[u16], uniqueness: f32) -> f32 {
        let n = costs.len();
        assert!((LANES..=i16::MAX as usize - 2).contains(&n), "avx2::winner takes 16 to 32765 costs, got {n}");
        let mut m = _mm256_set1_epi16(-1);
        for s in starts(n) {
            m = _mm256_min_epu16(m, load(costs, s));
        }
        let best = horizontal_min(m);
        // The first level at the minimum.
        let wanted = _mm256_set1_epi16(best as i16);
        let mut best_d = 0;
        for s in starts(n) {
            let hits = _mm256_movemask_epi8(_mm256_cmpeq_epi16(load(costs, s), wanted)) as u32;
            if hits != 0 {
                best_d = s + hits.trailing_zeros() as usize / 2;
                break;
            }
        }
        // The rival: the least cost two or more levels from the winner (those within one are
        // raised to the largest cost).
        let lane = _mm256_setr_epi16(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
        let (below, above) = (_mm256_set1_epi16(best_d as i16 - 2), _mm256_set1_epi16(best_d as i16 + 2));
        let mut r = _mm256_set1_epi16(-1);
        for s in starts(n) {
            let level = _mm256_add_epi16(lane, _mm256_set1_epi16(s as i16));
            let near = _mm256_and_si256(_mm256_cmpgt_epi16(level, below), _mm256_cmpgt_epi16(above, level));
            r = _mm256_min_epu16(r, _mm256_or_si256(load(costs, s), near));
        }
        let rival = horizontal_min(r);
        // 16 or more levels always leave a rival, as `unique_minimum` then always finds one.
        if (rival as f32) * (1.0 - uniqueness) < best as f32 {
            return f32::NAN;
        }
        super::sub_pixel(costs, best_d, best)
    }
}

/// The winner of each pixel's costs, in AVX2 code where the CPU has it and a pixel has 16 levels
/// or more: the same disparities (integer comparisons, then the same float arithmetic).
#[derive(Clone, Copy)]
struct Winners {
    #[cfg(target_arch = "x86_64")]
    avx2: bool,
}

impl Winners {
    fn new() -> Self {
        Self {
            #[cfg(target_arch = "x86_64")]
            avx2: avx2::available(),
        }
    }

    #[inline(always)]
    fn of(self, costs: &[u16], uniqueness: f32) -> f32 {
        #[cfg(target_arch = "x86_64")]
        if self.avx2 && costs.len() >= avx2::LANES {
            // SAFETY: the CPU has AVX2 and SSE4.1 (`avx2::available`).
            return unsafe { avx2::winner(costs, uniqueness) };
        }
        winner(costs, uniqueness)
    }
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
    let winners = Winners::new();
    by_rows(width, height, threads, |v, row| {
        for (u, out) in row.iter_mut().enumerate() {
            *out = winners.of(s.pixel(v * width + u), uniqueness);
        }
    })
}

/// Right-view disparities d_R(u, v) from the same S: the right pixel u matches the left pixel u + d,
/// whose cost at d is S(u + d, v, d). Levels whose left pixel falls off the image are not candidates.
pub fn right_winners(s: &Aggregated, width: usize, height: usize, uniqueness: f32, threads: usize) -> Vec<f32> {
    let winners = Winners::new();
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
            *out = winners.of(costs, uniqueness);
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
    fn the_avx2_winners_are_the_portable_ones_to_the_bit() {
        #[cfg(target_arch = "x86_64")]
        if avx2::available() {
            let mut rng = crate::trainer::Rng::new(12345);
            for n in [16, 17, 31, 32, 33, 47, 64, 100, 128, 129, 300] {
                for trial in 0..300 {
                    // Few distinct costs (ties, plateaus), many, and the full range.
                    let range = [3, 50, 4000, 65536][trial % 4];
                    let mut costs: Vec<u16> = (0..n).map(|_| (rng.next_u64() % range) as u16).collect();
                    match trial % 5 {
                        // Two levels at 0: the first is the winner, the other a rival or a neighbour.
                        0 => (0..2).for_each(|_| costs[rng.next_u64() as usize % n] = 0),
                        // Every cost the largest.
                        1 if trial % 3 == 0 => costs.fill(u16::MAX),
                        // The minimum at either end, where the neighbours and the overlap are.
                        2 => costs[if trial % 2 == 0 { 0 } else { n - 1 }] = 0,
                        _ => {}
                    }
                    for uniqueness in [0.0, 0.1, 0.5] {
                        let portable = winner(&costs, uniqueness);
                        // SAFETY: the CPU has AVX2 and SSE4.1 (checked above).
                        let fast = unsafe { avx2::winner(&costs, uniqueness) };
                        assert_eq!(fast.to_bits(), portable.to_bits(), "{costs:?} at uniqueness {uniqueness}");
                    }
                }
            }
        }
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
