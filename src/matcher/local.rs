//! Local matching around an estimate: each pixel p with estimate d(p) searches the integer
//! disparities c in [round(d(p)) - r, round(d(p)) + r] for the one that minimises the census cost
//! aggregated over a (2w + 1) x (2w + 1) window,
//!
//!   C_W(p, c) = sum_{q in W(p)} Hamming(census_L(q), census_R(q - c))
//!
//! and keeps it, with a parabola through its neighbours for the sub-pixel part, where the winner
//! is unambiguous: not at the band's edge (the true minimum may lie outside), cheaper than every
//! non-adjacent candidate by the uniqueness margin, and curved enough. Elsewhere the estimate
//! stays. The network's 1/8-resolution volume places most pixels within a few pixels of the truth
//! but not to the pixel (BENCHMARKS.md, "Local matching"); searching only around it costs a
//! fraction of a full matcher and cannot jump to a far-off repetition of the texture.

use super::census;
use super::local_avx2;
use super::row_chunks::map_chunks;
use super::selection::unique_minimum;
use crate::error::{Error, Result};
use crate::image_io::{DisparityMap, RgbImage};

/// Settings of the local matching.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalMatchConfig {
    /// Half-width r of the band of candidates around the estimate (pixels).
    pub radius: usize,
    /// Half-size w of the aggregation window.
    pub window: usize,
    /// The winner must be cheaper than every non-adjacent candidate by this fraction.
    pub uniqueness: f32,
    /// Smallest curvature C(c - 1) - 2 C(c) + C(c + 1) of a kept winner (census cost units).
    pub min_curvature: f32,
    /// Worker threads over rows.
    pub threads: usize,
}

impl Default for LocalMatchConfig {
    /// Chosen on Art, Plastic and Midd1 (BENCHMARKS.md, "Local matching").
    fn default() -> Self {
        Self { radius: 12, window: 4, uniqueness: 0.05, min_curvature: 1.0, threads: 1 }
    }
}

/// Largest half-size of the window: its sums, (2w + 1)^2 census costs of at most 62, fit a `u16`,
/// twice the lanes per vector instruction of a `u32`.
const MAX_WINDOW: usize = 15;
const _: () = assert!((2 * MAX_WINDOW + 1).pow(2) * (census::MAX_COST as usize) < u16::MAX as usize);

impl LocalMatchConfig {
    pub fn validate(&self) -> Result<()> {
        if self.radius < 1 || self.radius > 64 || self.window > MAX_WINDOW {
            return Err(Error::Config(format!(
                "local matching: radius must be in [1, 64] and window in [0, {MAX_WINDOW}], got {} and {}",
                self.radius, self.window
            )));
        }
        let curvature_ok = self.min_curvature.is_finite() && self.min_curvature >= 0.0;
        if !(0.0..1.0).contains(&self.uniqueness) || !curvature_ok {
            return Err(Error::Config(format!(
                "local matching: uniqueness must be in [0, 1) and min_curvature finite and >= 0, got {} and {}",
                self.uniqueness, self.min_curvature
            )));
        }
        Ok(())
    }
}

/// What the local matching did to a map.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LocalMatchStats {
    /// Share of the pixels whose estimate was replaced.
    pub replaced: f64,
}

/// Refines `disparity` (left view, pixels, u - d lookup) in place by local matching of the pair.
/// Non-finite estimates and estimates whose whole band falls outside the right image stay as
/// they are.
pub fn refine(
    left: &RgbImage,
    right: &RgbImage,
    disparity: &mut DisparityMap,
    cfg: &LocalMatchConfig,
) -> Result<LocalMatchStats> {
    refine_with(&census::Pair::of(left, right, cfg.threads.max(1))?, disparity, cfg)
}

/// `refine` on the pair's census strings, computed once by a caller that needs them again.
pub fn refine_with(
    pair: &census::Pair,
    disparity: &mut DisparityMap,
    cfg: &LocalMatchConfig,
) -> Result<LocalMatchStats> {
    cfg.validate()?;
    let (w, h) = (pair.width, pair.height);
    if (disparity.width, disparity.height) != (w, h) {
        return Err(Error::Input(format!(
            "local matching: the pair is {}x{} but the disparity {}x{}",
            w, h, disparity.width, disparity.height
        )));
    }
    if w * h == 0 {
        return Ok(LocalMatchStats::default());
    }
    let threads = cfg.threads.max(1);
    let (cl, cr) = (&pair.left, &pair.right);
    let r = cfg.radius as i64;
    // An equal share of rows per thread, matched in strips (the last of each share may be shorter).
    let rows_per = h.div_ceil(threads);
    let mut starts = vec![NO_BAND; w * h];
    let estimate = &disparity.data;
    map_chunks(&mut starts, rows_per * w, |chunk, out| {
        for (start, &d) in out.iter_mut().zip(&estimate[chunk * rows_per * w..]) {
            *start = band_start(d, r, w).map_or(NO_BAND, |s| s as i32);
        }
    });
    let starts = &starts;
    let replaced: usize = map_chunks(&mut disparity.data, rows_per * w, |chunk, out| {
        let mut scratch = Scratch::default();
        out.chunks_mut(STRIP * w)
            .enumerate()
            .map(|(i, strip)| {
                let y0 = chunk * rows_per + i * STRIP;
                let image = Image { cl, cr, width: w, height: h, starts };
                refine_strip_best(&image, y0, strip, cfg, &mut scratch)
            })
            .sum::<usize>()
    })
    .into_iter()
    .sum();
    Ok(LocalMatchStats { replaced: replaced as f64 / (w * h) as f64 })
}

/// Rows matched together: the window's column sums C_col(x, c) = sum over its rows of the census
/// cost slide from one row to the next (add the row entering, subtract the one leaving), so each
/// cost is computed (STRIP + 2w) / STRIP times instead of 2w + 1 times. Taller strips compute
/// fewer rows twice but take the union of more rows' bands: on Motorcycle (741x500, one thread)
/// 16 rows took 30-42 ms, 32 rows 28-42 and 48 rows 28-30 (six interleaved runs each).
const STRIP: usize = 48;

/// What every strip reads.
struct Image<'a> {
    cl: &'a [u64],
    cr: &'a [u64],
    width: usize,
    height: usize,
    /// The first candidate of each pixel's band ([v][u]; `NO_BAND` where there is none), from
    /// the estimate being refined.
    starts: &'a [i32],
}

/// Buffers of one strip, kept between strips.
#[derive(Default)]
struct Scratch {
    /// Per column: first candidate disparity, where its candidates start in a row of `costs`, and
    /// how many there are: the union of the bands of the strip's pixels whose window covers it.
    first: Vec<i64>,
    offset: Vec<usize>,
    count: Vec<usize>,
    /// The census cost of each column's candidates on each row the strip's windows cover.
    costs: Vec<u8>,
    /// Per column: the lowest and highest band start over the strip's rows.
    column_lo: Vec<i32>,
    column_hi: Vec<i32>,
    /// Column sums over one pixel row's window.
    sums: Vec<u16>,
    /// One pixel's aggregated costs over its band.
    band: Vec<u16>,
}

/// A pixel without a band: its estimate stays.
pub(super) const NO_BAND: i32 = i32::MIN;

/// The band's first candidate of an estimate, or None when there is none to search.
fn band_start(d: f32, radius: i64, width: usize) -> Option<i64> {
    if !d.is_finite() || d > (width as i64 + radius) as f32 || d < -(radius as f32) {
        return None;
    }
    Some(d.round() as i64 - radius)
}

/// `count_ones` needs the POPCNT instruction to be one (see `census::cost_volume`); bands that fit
/// `local_avx2`'s registers take its per-pixel pass.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,popcnt,sse4.1")]
unsafe fn refine_strip_avx2(
    image: &Image,
    y0: usize,
    out: &mut [f32],
    cfg: &LocalMatchConfig,
    s: &mut Scratch,
) -> usize {
    let n = 2 * cfg.radius + 1;
    refine_strip(image, y0, out, cfg, s, n <= local_avx2::LANES)
}

fn refine_strip_best(image: &Image, y0: usize, out: &mut [f32], cfg: &LocalMatchConfig, s: &mut Scratch) -> usize {
    #[cfg(target_arch = "x86_64")]
    if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("popcnt") && is_x86_feature_detected!("sse4.1") {
        // SAFETY: the CPU has the three features (checked just above).
        return unsafe { refine_strip_avx2(image, y0, out, cfg, s) };
    }
    refine_strip(image, y0, out, cfg, s, false)
}

/// Refines the rows y0.. of `out` (a whole number of rows, at most `STRIP`); `simd` picks
/// `local_avx2`'s per-pixel pass, for a CPU with AVX2 and a band that fits its registers.
#[inline(always)]
fn refine_strip(
    image: &Image,
    y0: usize,
    out: &mut [f32],
    cfg: &LocalMatchConfig,
    s: &mut Scratch,
    simd: bool,
) -> usize {
    let Image { cl, cr, width: w, height: h, starts } = *image;
    let strip_rows = out.len() / w;
    let (r, win) = (cfg.radius as i64, cfg.window as i64);
    let n = 2 * r as usize + 1;
    let clamp = |v: i64, len: usize| v.clamp(0, len as i64 - 1) as usize;
    // Every row some window of the strip covers, with the border rows repeated as the clamped
    // window repeats them.
    let rows: Vec<usize> = (y0 as i64 - win..(y0 + strip_rows) as i64 + win).map(|y| clamp(y, h)).collect();
    s.first.clear();
    s.offset.clear();
    s.count.clear();
    // Each column's lowest and highest band start over the strip's rows (`NO_BAND` counts in
    // neither), then over the columns of the windows that cover it.
    s.column_lo.clear();
    s.column_lo.resize(w, i32::MAX);
    s.column_hi.clear();
    s.column_hi.resize(w, i32::MIN);
    for row in starts[y0 * w..(y0 + strip_rows) * w].chunks_exact(w) {
        for ((lo, hi), &start) in s.column_lo.iter_mut().zip(s.column_hi.iter_mut()).zip(row) {
            *lo = (*lo).min(if start == NO_BAND { i32::MAX } else { start });
            *hi = (*hi).max(start);
        }
    }
    let mut total = 0;
    for x in 0..w as i64 {
        let columns = (x - win).max(0) as usize..=(x + win).min(w as i64 - 1) as usize;
        let lo = i64::from(s.column_lo[columns.clone()].iter().copied().min().unwrap_or(i32::MAX));
        let hi = i64::from(s.column_hi[columns].iter().copied().max().unwrap_or(NO_BAND)) + n as i64 - 1;
        let count = if lo <= hi && lo != i64::from(i32::MAX) { (hi - lo + 1) as usize } else { 0 };
        s.first.push(lo);
        s.offset.push(total);
        s.count.push(count);
        total += count;
    }
    s.costs.clear();
    s.costs.resize(rows.len() * total, 0);
    for (&yy, costs) in rows.iter().zip(s.costs.chunks_exact_mut(total.max(1))) {
        let (left_row, right_row) = (&cl[yy * w..(yy + 1) * w], &cr[yy * w..(yy + 1) * w]);
        for (x, &code) in left_row.iter().enumerate() {
            let (first, count) = (s.first[x], s.count[x]);
            let costs = &mut costs[s.offset[x]..s.offset[x] + count];
            // Candidate k is c = first + k, matched at x - c: valid for 0 <= c <= x; elsewhere the
            // worst cost, so that such a candidate never wins.
            let k_lo = ((-first).max(0) as usize).min(count);
            let k_hi = ((x as i64 - first + 1).max(0) as usize).min(count).max(k_lo);
            costs.fill(census::MAX_COST);
            if k_hi > k_lo {
                // x - c runs down from x - first - k_lo: the right row walked backwards.
                let top = (x as i64 - first) as usize - k_lo;
                let right = &right_row[top + 1 - (k_hi - k_lo)..=top];
                for (v, &r) in costs[k_lo..k_hi].iter_mut().zip(right.iter().rev()) {
                    *v = (code ^ r).count_ones() as u8;
                }
            }
        }
    }
    let span = 2 * cfg.window + 1;
    s.sums.clear();
    s.sums.resize(total, 0);
    for costs in s.costs.chunks_exact(total.max(1)).take(span) {
        s.sums.iter_mut().zip(costs).for_each(|(v, &c)| *v += u16::from(c));
    }
    // Room for the vector pass's whole-register loads past the last column.
    s.sums.resize(total + local_avx2::LANES, 0);
    s.band.resize(n, 0);
    let mut replaced = 0;
    for (i, out_row) in out.chunks_exact_mut(w).enumerate() {
        if i > 0 {
            // The window moves down a row.
            let (entering, leaving) = (&s.costs[(i + span - 1) * total..], &s.costs[(i - 1) * total..]);
            for ((v, &e), &l) in s.sums[..total].iter_mut().zip(entering).zip(leaving) {
                *v = *v + u16::from(e) - u16::from(l);
            }
        }
        let y = y0 + i;
        let row =
            Row { starts: &starts[y * w..(y + 1) * w], sums: &s.sums, offset: &s.offset, first: &s.first, n, win };
        replaced += match simd {
            // SAFETY: `simd` is set only where the CPU has AVX2 and the band fits its registers.
            #[cfg(target_arch = "x86_64")]
            true => unsafe { local_avx2::match_row(&row, out_row, cfg) },
            _ => match_row(&row, out_row, cfg, &mut s.band),
        };
    }
    replaced
}

/// One pixel row of a strip: what its per-pixel pass reads.
pub(super) struct Row<'a> {
    /// Each pixel's band start (`NO_BAND` where there is none).
    pub starts: &'a [i32],
    /// Column sums over the row's window, laid out as `Scratch::sums`, with
    /// `local_avx2::LANES` values of padding at the end.
    pub sums: &'a [u16],
    pub offset: &'a [usize],
    pub first: &'a [i64],
    /// Candidates per band, 2r + 1.
    pub n: usize,
    /// Half-size of the window.
    pub win: i64,
}

impl Row<'_> {
    /// Where column `col`'s sums of the band starting at `start` begin: column x' holds candidate
    /// c at offset[x'] + c - first[x'].
    #[inline(always)]
    pub fn at(&self, col: usize, start: i64) -> usize {
        (self.offset[col] as i64 + start - self.first[col]) as usize
    }

    /// Whether the pixel at x can slide the band of the pixel before it (same band start) one
    /// column instead of summing its window again: the window is away from the borders (both
    /// columns hold this band: each is within the window of a pixel that has it).
    #[inline(always)]
    pub fn slides(&self, x: usize, previous: Option<i64>, start: i64) -> bool {
        let (leaving, entering) = (x as i64 - self.win - 1, x as i64 + self.win);
        previous == Some(start) && leaving >= 0 && entering < self.starts.len() as i64
    }

    /// The columns of the window around x, clamped at the borders as the window is.
    #[inline(always)]
    pub fn window(&self, x: usize) -> impl Iterator<Item = usize> + '_ {
        let w = self.starts.len() as i64;
        (-self.win..=self.win).map(move |dx| (x as i64 + dx).clamp(0, w - 1) as usize)
    }
}

/// One pixel's band of window sums, as a per-pixel pass holds it: a slice (`match_row`) or vector
/// registers (`local_avx2::match_row`).
pub(super) trait BandSums {
    /// The band from scratch: the sum of the column sums in `sums` that start at `bases`.
    fn rebuild(&mut self, sums: &[u16], bases: impl Iterator<Item = usize>);
    /// One column on: add the column sums starting at `entering`, subtract those at `leaving`.
    fn slide(&mut self, sums: &[u16], entering: usize, leaving: usize);
    /// `winner` of the band.
    fn winner(&self, cfg: &LocalMatchConfig) -> Option<f32>;
}

/// The band as a slice of its 2r + 1 sums.
struct Slice<'a>(&'a mut [u16]);

impl BandSums for Slice<'_> {
    #[inline(always)]
    fn rebuild(&mut self, sums: &[u16], bases: impl Iterator<Item = usize>) {
        let n = self.0.len();
        self.0.fill(0);
        for base in bases {
            for (b, &v) in self.0.iter_mut().zip(&sums[base..base + n]) {
                *b += v;
            }
        }
    }

    #[inline(always)]
    fn slide(&mut self, sums: &[u16], entering: usize, leaving: usize) {
        let n = self.0.len();
        for ((b, &add), &sub) in self.0.iter_mut().zip(&sums[entering..entering + n]).zip(&sums[leaving..leaving + n]) {
            *b = *b + add - sub;
        }
    }

    #[inline(always)]
    fn winner(&self, cfg: &LocalMatchConfig) -> Option<f32> {
        winner(self.0, cfg)
    }
}

/// The per-pixel pass with the band in a slice.
fn match_row(row: &Row, out_row: &mut [f32], cfg: &LocalMatchConfig, band: &mut [u16]) -> usize {
    match_row_with(row, out_row, cfg, &mut Slice(band))
}

/// The per-pixel pass: each pixel's band of window sums, slid along the row where it can be, and
/// its winner. Returns the number of pixels replaced. Inlined into each caller, so that the band's
/// operations are compiled with the caller's target features.
#[inline(always)]
pub(super) fn match_row_with(
    row: &Row,
    out_row: &mut [f32],
    cfg: &LocalMatchConfig,
    band: &mut impl BandSums,
) -> usize {
    let win = row.win as usize;
    let mut replaced = 0;
    // The band of the previous pixel, when it had one: its start.
    let mut previous: Option<i64> = None;
    for (x, d) in out_row.iter_mut().enumerate() {
        let start = row.starts[x];
        if start == NO_BAND {
            previous = None;
            continue;
        }
        let start = i64::from(start);
        if row.slides(x, previous, start) {
            band.slide(row.sums, row.at(x + win, start), row.at(x - win - 1, start));
        } else {
            band.rebuild(row.sums, row.window(x).map(|col| row.at(col, start)));
        }
        previous = Some(start);
        if let Some(sub) = band.winner(cfg) {
            *d = start as f32 + sub;
            replaced += 1;
        }
    }
    replaced
}

/// The sub-pixel position of the band's winner, or None where it is not to be trusted. Inlined so
/// that its passes over the band are compiled with the strip's target features.
#[inline(always)]
fn winner(band: &[u16], cfg: &LocalMatchConfig) -> Option<f32> {
    let (i, best) = unique_minimum(band, cfg.uniqueness)?;
    if i == 0 || i + 1 == band.len() {
        return None;
    }
    sub_pixel(i, [band[i - 1], best, band[i + 1]], cfg)
}

/// The parabola through a unique winner i (not at the band's edge) and its neighbours' costs
/// [C(i - 1), C(i), C(i + 1)]: its vertex, or None where it is too flat to be trusted.
#[inline(always)]
pub(super) fn sub_pixel(i: usize, costs: [u16; 3], cfg: &LocalMatchConfig) -> Option<f32> {
    let [a, b, c] = costs.map(f32::from);
    let curvature = a - 2.0 * b + c;
    if curvature < cfg.min_curvature || curvature <= 0.0 {
        return None;
    }
    Some(i as f32 + (a - c) / (2.0 * curvature))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn textured(w: usize, h: usize, seed: usize) -> Vec<f32> {
        (0..w * h).map(|i| ((i * 7919 + seed * 104_729) % 251) as f32 / 251.0).collect()
    }

    fn rgb(grey: &[f32], w: usize, h: usize) -> RgbImage {
        RgbImage { width: w, height: h, data: grey.iter().flat_map(|&g| [g, g, g]).collect() }
    }

    #[test]
    fn a_constant_shift_is_recovered_from_an_estimate_a_few_pixels_off() {
        let (w, h, shift) = (64, 24, 5);
        let left = textured(w, h, 1);
        // right(u) = left(u + shift).
        let right: Vec<f32> = (0..w * h).map(|i| left[(i / w) * w + (i % w + shift).min(w - 1)]).collect();
        let mut d = DisparityMap { width: w, height: h, data: vec![shift as f32 + 2.6; w * h] };
        let cfg = LocalMatchConfig { radius: 4, window: 1, threads: 2, ..Default::default() };
        let stats = refine(&rgb(&left, w, h), &rgb(&right, w, h), &mut d, &cfg).unwrap();
        // Away from the borders (the window and the shift) every pixel is found exactly.
        for y in 4..h - 4 {
            for x in shift + 8..w - 8 {
                assert!((d.get(x, y) - shift as f32).abs() < 0.05, "({x}, {y}): {}", d.get(x, y));
            }
        }
        assert!(stats.replaced > 0.5, "{stats:?}");
    }

    /// C_W(p, c) summed pixel by pixel, straight from the definition (clamped window).
    fn reference(cl: &[u64], cr: &[u64], w: usize, h: usize, d: &[f32], cfg: &LocalMatchConfig) -> Vec<f32> {
        let (r, win) = (cfg.radius as i64, cfg.window as i64);
        let clamp = |v: i64, n: usize| v.clamp(0, n as i64 - 1) as usize;
        let mut out = d.to_vec();
        for y in 0..h {
            for x in 0..w {
                let Some(start) = band_start(d[y * w + x], r, w) else { continue };
                let band: Vec<u16> = (0..2 * r + 1)
                    .map(|k| {
                        let c = start + k;
                        let mut sum = 0;
                        for dy in -win..=win {
                            for dx in -win..=win {
                                let (yy, xx) = (clamp(y as i64 + dy, h), clamp(x as i64 + dx, w));
                                let xr = xx as i64 - c;
                                sum += if c < 0 || xr < 0 {
                                    u32::from(census::MAX_COST)
                                } else {
                                    (cl[yy * w + xx] ^ cr[yy * w + xr as usize]).count_ones()
                                };
                            }
                        }
                        u16::try_from(sum).expect("window sums fit u16")
                    })
                    .collect();
                if let Some(sub) = winner(&band, cfg) {
                    out[y * w + x] = start as f32 + sub;
                }
            }
        }
        out
    }

    #[test]
    fn strips_and_sliding_sums_give_the_definition_exactly() {
        // Several strips per thread and a last strip shorter than the others.
        let (w, h) = (57, 2 * STRIP + 11);
        let left = textured(w, h, 3);
        let right: Vec<f32> = (0..w * h).map(|i| left[(i / w) * w + (i % w + 4).min(w - 1)]).collect();
        // An estimate that wanders (runs of equal bands and jumps), with holes and out-of-range values.
        let estimate: Vec<f32> = (0..w * h)
            .map(|i| match i % 23 {
                0 => f32::NAN,
                1 => 500.0,
                _ => 4.0 + ((i / 7) % 5) as f32 * 0.9 - 1.5,
            })
            .collect();
        let (l, r) = (rgb(&left, w, h), rgb(&right, w, h));
        let (cl, cr) = (census::of_image(&l, 1), census::of_image(&r, 1));
        // Radius 15 is the widest band of the vector pass (where the CPU has one), 16 takes the
        // scalar pass everywhere.
        for (radius, window, threads) in [(3, 1, 1), (5, 2, 3), (2, 0, 2), (15, 2, 1), (16, 1, 2)] {
            let cfg = LocalMatchConfig { radius, window, threads, ..Default::default() };
            let mut d = DisparityMap { width: w, height: h, data: estimate.clone() };
            refine(&l, &r, &mut d, &cfg).unwrap();
            let expected = reference(&cl, &cr, w, h, &estimate, &cfg);
            for (i, (a, b)) in d.data.iter().zip(&expected).enumerate() {
                assert!(a.to_bits() == b.to_bits(), "{cfg:?} pixel {i}: {a} against {b}");
            }
        }
    }

    #[test]
    fn hostile_estimates_stay_or_are_replaced_by_finite_values() {
        let (w, h) = (20, 9);
        let img = rgb(&textured(w, h, 2), w, h);
        let mut values = vec![f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -50.0, 1e9, 0.0, 3.5];
        values.resize(w * h, 2.0);
        let mut d = DisparityMap { width: w, height: h, data: values.clone() };
        refine(&img, &img, &mut d, &LocalMatchConfig::default()).unwrap();
        for (before, after) in values.iter().zip(&d.data) {
            if before.is_finite() && before.abs() < 100.0 {
                assert!(after.is_finite(), "{before} -> {after}");
            } else {
                assert!(before.to_bits() == after.to_bits(), "{before} -> {after} should stay");
            }
        }
        // 1x1 images and mismatched sizes.
        let one = rgb(&[0.5], 1, 1);
        let mut d1 = DisparityMap { width: 1, height: 1, data: vec![0.0] };
        refine(&one, &one, &mut d1, &LocalMatchConfig::default()).unwrap();
        assert!(refine(&one, &img, &mut d1, &LocalMatchConfig::default()).is_err());
    }
}
