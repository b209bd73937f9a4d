//! Semi-global cost aggregation (Hirschmüller, PAMI 2008, eq. 13): along each path direction r,
//!
//!   L_r(p, d) = C(p, d) + min(L_r(p-r, d), L_r(p-r, d±1) + P1, min_k L_r(p-r, k) + P2) - min_k L_r(p-r, k)
//!
//! and S(p, d) = sum_r L_r(p, d). P1 penalises a one-level change between neighbours (slanted
//! surfaces), P2 any larger jump (depth edges). Every path that comes from above or from the left
//! is swept in one raster-order pass, the other paths in one reverse pass, so the two passes run on
//! two threads and each writes its own sum.

use std::thread;

/// Path directions aggregated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Paths {
    /// Horizontal and vertical (4 paths).
    Four,
    /// Also the diagonals (8 paths).
    Eight,
}

/// Padding value of the path buffers at d = -1 and d = D: large enough never to win a min, small
/// enough that adding P1 cannot overflow a u16.
const SENTINEL: u16 = 0x7000;

/// One step of the recurrence at one pixel: `prev` is L_r(p - r, .) padded by one sentinel on each
/// side, `out` receives L_r(p, .) with the same padding. Returns min_d L_r(p, d).
#[inline(always)]
fn step(prev: &[u16], prev_min: u16, cost: &[u8], out: &mut [u16], sum: &mut [u16], p1: u16, p2: u16) -> u16 {
    let levels = cost.len();
    // prev[d - 1], prev[d], prev[d + 1] as three aligned slices: the loop below has no bounds
    // checks and vectorises.
    let (below, same, above) = (&prev[..levels], &prev[1..levels + 1], &prev[2..levels + 2]);
    let jump = prev_min + p2;
    let mut min = u16::MAX;
    let lanes = below.iter().zip(same).zip(above).zip(cost);
    for ((o, s), (((&b, &m), &a), &c)) in out[1..levels + 1].iter_mut().zip(&mut sum[..levels]).zip(lanes) {
        // best >= prev_min, so the subtraction keeps L bounded by C + P2.
        let best = m.min(b.min(a) + p1).min(jump);
        let v = best - prev_min + u16::from(c);
        *o = v;
        *s += v;
        min = min.min(v);
    }
    min
}

/// The first pixel of a path: L_r(p, d) = C(p, d).
#[inline(always)]
fn start(cost: &[u8], out: &mut [u16], sum: &mut [u16]) -> u16 {
    let mut min = u16::MAX;
    for (d, &c) in cost.iter().enumerate() {
        out[d + 1] = u16::from(c);
        sum[d] += u16::from(c);
        min = min.min(u16::from(c));
    }
    min
}

/// Path buffers of one sweep: the previous pixel on the row, and the previous row for the vertical
/// and the two diagonal paths.
struct Buffers {
    stride: usize,
    horizontal: [Vec<u16>; 2],
    horizontal_min: u16,
    rows: [[Vec<u16>; 2]; 3],
    row_min: [[Vec<u16>; 2]; 3],
}

impl Buffers {
    fn new(width: usize, levels: usize) -> Self {
        let stride = levels + 2;
        let line = || vec![SENTINEL; width * stride];
        let mins = || vec![0u16; width];
        Self {
            stride,
            horizontal: [vec![SENTINEL; stride], vec![SENTINEL; stride]],
            horizontal_min: 0,
            rows: [[line(), line()], [line(), line()], [line(), line()]],
            row_min: [[mins(), mins()], [mins(), mins()], [mins(), mins()]],
        }
    }
}

/// What the aggregation works on: the cost volume [v][u][d] (`levels` per pixel) and its settings.
#[derive(Clone, Copy)]
pub struct Problem<'a> {
    pub cost: &'a [u8],
    pub width: usize,
    pub height: usize,
    pub levels: usize,
    pub paths: Paths,
    pub p1: u16,
    pub p2: u16,
}

/// One sweep over the image: `forward` in raster order (paths from the left, above, above-left and
/// above-right), otherwise in reverse (their opposites). Adds every path's L into `sum`.
#[inline(always)]
fn sweep(problem: Problem, sum: &mut [u16], forward: bool) {
    let Problem { cost, width, height, levels, paths, p1, p2 } = problem;
    let mut b = Buffers::new(width, levels);
    let s = b.stride;
    let diagonals = paths == Paths::Eight;
    for step_y in 0..height {
        let y = if forward { step_y } else { height - 1 - step_y };
        let (cur, prev) = (step_y % 2, 1 - step_y % 2);
        for step_x in 0..width {
            let x = if forward { step_x } else { width - 1 - step_x };
            let index = y * width + x;
            let c = &cost[index * levels..(index + 1) * levels];
            let total = &mut sum[index * levels..(index + 1) * levels];
            // Along the row.
            let [h0, h1] = &mut b.horizontal;
            let (h_prev, h_out) = if step_x % 2 == 0 { (&*h1, h0) } else { (&*h0, h1) };
            b.horizontal_min = if step_x == 0 {
                start(c, h_out, total)
            } else {
                step(h_prev, b.horizontal_min, c, h_out, total, p1, p2)
            };
            // Vertical (k = 0) and diagonal (k = 1: from the previous column, k = 2: from the next).
            let before = if forward { x.checked_sub(1) } else { Some(x + 1).filter(|&n| n < width) };
            let after = if forward { Some(x + 1).filter(|&n| n < width) } else { x.checked_sub(1) };
            for k in 0..if diagonals { 3 } else { 1 } {
                let source = match k {
                    0 => Some(x),
                    1 => before,
                    _ => after,
                };
                let [r0, r1] = &mut b.rows[k];
                let (r_prev, r_cur) = if prev == 0 { (&*r0, r1) } else { (&*r1, r0) };
                let out = &mut r_cur[x * s..(x + 1) * s];
                let min = match source.filter(|_| step_y > 0) {
                    None => start(c, out, total),
                    Some(sx) => step(&r_prev[sx * s..(sx + 1) * s], b.row_min[k][prev][sx], c, out, total, p1, p2),
                };
                b.row_min[k][cur][x] = min;
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn sweep_avx2(problem: Problem, sum: &mut [u16], forward: bool) {
    sweep(problem, sum, forward)
}

fn sweep_best(problem: Problem, sum: &mut [u16], forward: bool) {
    #[cfg(target_arch = "x86_64")]
    if is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2 (checked just above); the body is safe Rust.
        return unsafe { sweep_avx2(problem, sum, forward) };
    }
    sweep(problem, sum, forward)
}

/// S(p, d), [v][u][d]. Each sweep adds at most 4 (C_max + P2) per level, so with P2 <= 4000
/// (`SgmConfig::validate`) the sum of both fits a u16.
pub struct Aggregated {
    pub sum: Vec<u16>,
    pub levels: usize,
}

impl Aggregated {
    /// S(p, .) of the pixel with index `index`.
    #[inline(always)]
    pub fn pixel(&self, index: usize) -> &[u16] {
        &self.sum[index * self.levels..(index + 1) * self.levels]
    }
}

/// `n` zeros written by this thread. A `vec![0; n]` of this size is fresh zero pages that the
/// first write maps in, and two sweep threads faulting in their volumes at once took three times
/// as long as both sweeps in one thread (page faults serialise; `sssmnet bench`, BENCHMARKS.md).
// `vec![0; n]` is exactly the zero pages this avoids.
#[allow(clippy::slow_vector_initialization)]
fn mapped_zeros(n: usize) -> Vec<u16> {
    let mut v = Vec::with_capacity(n);
    v.resize(n, 0);
    v
}

/// Aggregates the problem's cost along its paths; `threads` > 1 runs the two
/// sweeps in parallel.
pub fn aggregate(problem: Problem, threads: usize) -> Aggregated {
    let Problem { width, height, levels, .. } = problem;
    let n = width * height * levels;
    let mut forward = mapped_zeros(n);
    if threads > 1 {
        let mut backward = mapped_zeros(n);
        thread::scope(|s| {
            s.spawn(|| sweep_best(problem, &mut forward, true));
            sweep_best(problem, &mut backward, false);
        });
        for (f, b) in forward.iter_mut().zip(&backward) {
            *f += *b;
        }
    } else {
        // One thread: the second sweep adds into the first's sum, which saves a volume.
        sweep_best(problem, &mut forward, true);
        sweep_best(problem, &mut forward, false);
    }
    Aggregated { sum: forward, levels }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Brute-force L_r along one row from the left, straight from eq. 13.
    fn reference_row(cost: &[Vec<u16>], p1: u16, p2: u16) -> Vec<Vec<u16>> {
        let mut out: Vec<Vec<u16>> = vec![cost[0].clone()];
        for c in &cost[1..] {
            let prev = out.last().unwrap();
            let m = *prev.iter().min().unwrap();
            let next = (0..c.len())
                .map(|d| {
                    let mut best = prev[d];
                    if d > 0 {
                        best = best.min(prev[d - 1] + p1);
                    }
                    if d + 1 < c.len() {
                        best = best.min(prev[d + 1] + p1);
                    }
                    c[d] + best.min(m + p2) - m
                })
                .collect();
            out.push(next);
        }
        out
    }

    #[test]
    fn four_paths_on_one_row_match_the_recurrence() {
        // A 1-row image: the vertical paths see a single pixel each (L = C), so S = L_left + L_right + 2C.
        let (w, levels, p1, p2) = (12, 5, 3, 20);
        let cost: Vec<u8> = (0..w * levels).map(|i| ((i * 37) % 17) as u8).collect();
        let problem = Problem { cost: &cost, width: w, height: 1, levels, paths: Paths::Four, p1, p2 };
        let agg = aggregate(problem, 2);
        let per_pixel: Vec<Vec<u16>> = cost.chunks(levels).map(|c| c.iter().map(|&v| v as u16).collect()).collect();
        let from_left = reference_row(&per_pixel, p1, p2);
        let mut reversed = per_pixel.clone();
        reversed.reverse();
        let mut from_right = reference_row(&reversed, p1, p2);
        from_right.reverse();
        for u in 0..w {
            for d in 0..levels {
                let expected = u32::from(from_left[u][d] + from_right[u][d] + 2 * per_pixel[u][d]);
                assert_eq!(u32::from(agg.pixel(u)[d]), expected, "u {u} d {d}");
            }
        }
    }

    #[test]
    fn eight_paths_count_each_direction_once() {
        // With a constant cost every path's L is that constant: S = 8 C.
        let (w, h, levels) = (7, 5, 4);
        let cost = vec![9u8; w * h * levels];
        let problem = Problem { cost: &cost, width: w, height: h, levels, paths: Paths::Eight, p1: 2, p2: 10 };
        let agg = aggregate(problem, 1);
        assert!((0..w * h).all(|i| agg.pixel(i).iter().all(|&s| s == 72)));
    }
}
