//! Census transform (Zabih and Woodfill, ECCV 1994) and its matching cost: each pixel becomes the
//! bit string of "neighbour darker than centre" over a 9x7 window, and the cost of matching two
//! pixels is the Hamming distance of their strings. It depends only on the order of intensities, so
//! an exposure or gain difference between the cameras changes nothing.

use super::row_chunks::map_chunks;
use crate::error::{Error, Result};
use crate::image_io::{matched_column, RgbImage};

/// Window of the transform: 9 wide, 7 high; 62 neighbours fit one `u64`.
pub const WINDOW: (usize, usize) = (9, 7);

/// Largest Hamming distance the window can give.
pub const MAX_COST: u8 = (WINDOW.0 * WINDOW.1 - 1) as u8;

/// Luminance (ITU-R BT.601) of one interleaved RGB pixel.
#[inline(always)]
fn luminance(p: &[f32]) -> f32 {
    0.299 * p[0] + 0.587 * p[1] + 0.114 * p[2]
}

/// The census strings of an RGB image's luminance. Non-finite pixels compare false both ways in
/// the census: they are set to 0 so that they cannot poison a window.
pub fn of_image(image: &RgbImage, threads: usize) -> Vec<u64> {
    let padded = Padded::new(image.width, image.height, |y, row| {
        for (g, p) in row.iter_mut().zip(image.data[y * image.width * 3..].chunks_exact(3)) {
            let v = luminance(p);
            *g = if v.is_finite() { v } else { 0.0 };
        }
    });
    padded.transform(threads)
}

/// The census string of every pixel of a `width` x `height` grey image; the window is clamped at the
/// borders (replicated edge pixels). Bits run over the window row by row, left to right, the
/// first neighbour in the highest bit.
pub fn transform(grey: &[f32], width: usize, height: usize, threads: usize) -> Vec<u64> {
    Padded::new(width, height, |y, row| row.copy_from_slice(&grey[y * width..(y + 1) * width])).transform(threads)
}

/// A grey image with its border replicated by the window's half-sizes, so that every neighbour of
/// a row is one slice.
struct Padded {
    data: Vec<f32>,
    width: usize,
    height: usize,
}

impl Padded {
    /// `row(y, out)` writes the grey values of image row y into `out` (`width` values).
    fn new(width: usize, height: usize, mut row: impl FnMut(usize, &mut [f32])) -> Self {
        let (hw, hh) = (WINDOW.0 / 2, WINDOW.1 / 2);
        let pw = width + 2 * hw;
        let mut data = vec![0f32; (height + 2 * hh) * pw];
        if width * height == 0 {
            return Self { data, width, height };
        }
        for (y, padded_row) in data.chunks_exact_mut(pw).skip(hh).take(height).enumerate() {
            row(y, &mut padded_row[hw..hw + width]);
            let (first, last) = (padded_row[hw], padded_row[hw + width - 1]);
            padded_row[..hw].fill(first);
            padded_row[hw + width..].fill(last);
        }
        let (top, rest) = data.split_at_mut(hh * pw);
        top.chunks_exact_mut(pw).for_each(|r| r.copy_from_slice(&rest[..pw]));
        let (rest, bottom) = data.split_at_mut((hh + height) * pw);
        bottom.chunks_exact_mut(pw).for_each(|r| r.copy_from_slice(&rest[rest.len() - pw..]));
        Self { data, width, height }
    }

    fn transform(&self, threads: usize) -> Vec<u64> {
        let (width, height) = (self.width, self.height);
        let mut out = vec![0u64; width * height];
        if width * height == 0 {
            return out;
        }
        let pw = width + 2 * (WINDOW.0 / 2);
        let rows_per = height.div_ceil(threads.max(1)).max(1);
        let padded = &self.data;
        map_chunks(&mut out, rows_per * width, |chunk_index, chunk| {
            for (i, row_out) in chunk.chunks_mut(width).enumerate() {
                let y = chunk_index * rows_per + i;
                transform_row_best(&padded[y * pw..(y + WINDOW.1) * pw], pw, row_out);
            }
        });
        out
    }
}

/// One row of census strings from the `WINDOW.1` padded rows around it (`pw` values each): one
/// pass along the row per neighbour, so that each pass compares and shifts whole vectors. The
/// bits gather in two 32-bit halves, whose lanes are as wide as the f32 comparisons' (twice the
/// pixels per instruction of 64-bit lanes).
#[inline(always)]
fn transform_row(rows: &[f32], pw: usize, out: &mut [u64]) {
    let (hw, hh) = (WINDOW.0 / 2, WINDOW.1 / 2);
    let width = out.len();
    let centre = &rows[hh * pw + hw..][..width];
    let (mut high, mut low) = (vec![0u32; width], vec![0u32; width]);
    let neighbours = (0..WINDOW.1).flat_map(|j| (0..WINDOW.0).map(move |k| (j, k))).filter(|&jk| jk != (hh, hw));
    for (i, (j, k)) in neighbours.enumerate() {
        // The last 32 neighbours fill the low half.
        let half = if i < WINDOW.0 * WINDOW.1 - 1 - 32 { &mut high } else { &mut low };
        let neighbour = &rows[j * pw + k..][..width];
        for ((bits, &n), &c) in half.iter_mut().zip(neighbour).zip(centre) {
            *bits = (*bits << 1) | u32::from(n < c);
        }
    }
    for ((bits, &h), &l) in out.iter_mut().zip(&high).zip(&low) {
        *bits = (u64::from(h) << 32) | u64::from(l);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn transform_row_avx2(rows: &[f32], pw: usize, out: &mut [u64]) {
    transform_row(rows, pw, out)
}

fn transform_row_best(rows: &[f32], pw: usize, out: &mut [u64]) {
    #[cfg(target_arch = "x86_64")]
    if is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked just above); the body is safe Rust.
        return unsafe { transform_row_avx2(rows, pw, out) };
    }
    transform_row(rows, pw, out)
}

/// The census strings of a rectified pair, computed once for the matchers that share them
/// (`local::refine_with`, then the cost that settles the visibility constraint's conflicts).
pub struct Pair {
    pub(crate) left: Vec<u64>,
    pub(crate) right: Vec<u64>,
    pub(crate) width: usize,
    pub(crate) height: usize,
}

impl Pair {
    /// The two views' strings.
    pub fn of(left: &RgbImage, right: &RgbImage, threads: usize) -> Result<Self> {
        if (left.width, left.height) != (right.width, right.height) {
            return Err(Error::Input(format!(
                "census: left {}x{} and right {}x{} differ",
                left.width, left.height, right.width, right.height
            )));
        }
        Ok(Self {
            left: of_image(left, threads),
            right: of_image(right, threads),
            width: left.width,
            height: left.height,
        })
    }

    /// Per pixel (row-major), the cost Hamming(census_L(u, v), census_R(m, v)) at the column m
    /// that its disparity looks up (`image_io::matched_column`) of the
    /// disparity map `disparity` (the pair's size), averaged over the (2 `half` + 1)^2 window
    /// around the pixel (clamped at the borders). `MAX_COST` where d is not finite or looks
    /// outside the right image: no match to stand on.
    pub fn cost_at(&self, disparity: &[f32], half: usize) -> Result<Vec<f32>> {
        let (w, h) = (self.width, self.height);
        if disparity.len() != w * h {
            return Err(Error::Input(format!("census cost: {} disparities for a {w}x{h} pair", disparity.len())));
        }
        if w * h == 0 {
            return Ok(Vec::new());
        }
        // A window wider than the image is the whole image.
        let half = half.min(w.max(h));
        #[cfg(target_arch = "x86_64")]
        if is_x86_feature_detected!("popcnt") {
            // SAFETY: the CPU has POPCNT (checked just above); the body is safe Rust.
            return Ok(unsafe { self.window_cost_popcnt(disparity, half) });
        }
        Ok(self.window_cost(disparity, half))
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "popcnt")]
    unsafe fn window_cost_popcnt(&self, disparity: &[f32], half: usize) -> Vec<f32> {
        self.window_cost(disparity, half)
    }

    /// `cost_at` for a non-empty pair: each row's costs once, into column sums over the window's
    /// rows that slide down the image (add the row entering, subtract the one leaving), then a
    /// sum sliding along each row; in integers, exact.
    #[inline(always)]
    fn window_cost(&self, disparity: &[f32], half: usize) -> Vec<f32> {
        let (w, h) = (self.width, self.height);
        let row_cost = |v: usize, out: &mut [u8]| self.row_cost(v, &disparity[v * w..(v + 1) * w], out);
        // The costs of the rows in the window, a ring indexed by row modulo its size.
        let ring = 2 * half + 1;
        let slot = |r: usize| (r % ring) * w..(r % ring + 1) * w;
        let mut rows = vec![0u8; ring * w];
        let mut columns = vec![0u32; w];
        let add = |columns: &mut [u32], row: &[u8]| columns.iter_mut().zip(row).for_each(|(c, &p)| *c += u32::from(p));
        for r in 0..=half.min(h - 1) {
            let row = &mut rows[slot(r)];
            row_cost(r, row);
            add(&mut columns, row);
        }
        // 1 / (pixels of the window) along a row, clamped at its ends.
        let span = |i: usize, n: usize| ((i + half).min(n - 1) - i.saturating_sub(half) + 1) as f32;
        let inverse_columns: Vec<f32> = (0..w).map(|u| 1.0 / span(u, w)).collect();
        let mut out = vec![0.0f32; w * h];
        for v in 0..h {
            if v > half {
                columns.iter_mut().zip(&rows[slot(v - half - 1)]).for_each(|(c, &p)| *c -= u32::from(p));
            }
            if v > 0 && v + half < h {
                let row = &mut rows[slot(v + half)];
                row_cost(v + half, row);
                add(&mut columns, row);
            }
            let inverse_rows = 1.0 / span(v, h);
            let mut sum: u32 = columns[..=half.min(w - 1)].iter().sum();
            for (u, (o, inv)) in out[v * w..(v + 1) * w].iter_mut().zip(&inverse_columns).enumerate() {
                if u > half {
                    sum -= columns[u - half - 1];
                }
                if u > 0 && u + half < w {
                    sum += columns[u + half];
                }
                *o = sum as f32 * inverse_rows * inv;
            }
        }
        out
    }

    /// The cost of row `v`'s disparities `d` into `out` (inlined where the caller has POPCNT).
    #[inline(always)]
    fn row_cost(&self, v: usize, d: &[f32], out: &mut [u8]) {
        let w = self.width;
        let (left, right) = (&self.left[v * w..(v + 1) * w], &self.right[v * w..(v + 1) * w]);
        for (u, (&d, c)) in d.iter().zip(out.iter_mut()).enumerate() {
            *c = matched_column(u, d, w).map_or(MAX_COST, |m| (left[u] ^ right[m]).count_ones() as u8);
        }
    }
}

/// Matching cost C(u, v, d) = Hamming(census_L(u, v), census_R(u - d, v)) for d in 0..`levels`, laid
/// out [v][u][d]. Where u - d falls outside the right image the cost is `MAX_COST`, so no
/// disparity there is preferred over a real match.
pub fn cost_volume(left: &[u64], right: &[u64], width: usize, height: usize, levels: usize, threads: usize) -> Vec<u8> {
    let mut cost = vec![MAX_COST; width * height * levels];
    let rows_per = height.div_ceil(threads.max(1)).max(1);
    map_chunks(&mut cost, rows_per * width * levels, |chunk_index, chunk| {
        for (i, row_cost) in chunk.chunks_mut(width * levels).enumerate() {
            let row = (chunk_index * rows_per + i) * width;
            cost_row_best(&left[row..row + width], &right[row..row + width], row_cost, levels);
        }
    });
    cost
}

/// One row of the cost volume. d runs backwards through the right row: a slice walked in reverse,
/// so the loop has no bounds checks and vectorises.
#[inline(always)]
fn cost_row(left: &[u64], right: &[u64], out: &mut [u8], levels: usize) {
    for (u, (&c, pixel)) in left.iter().zip(out.chunks_exact_mut(levels)).enumerate() {
        let n = levels.min(u + 1);
        for (o, &r) in pixel[..n].iter_mut().zip(right[u + 1 - n..=u].iter().rev()) {
            *o = (c ^ r).count_ones() as u8;
        }
    }
}

/// Without a target feature `count_ones` is a dozen shifts and masks; the x86 POPCNT instruction
/// (or AVX2's table look-up on vectors) made the whole volume several times faster.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,popcnt")]
unsafe fn cost_row_avx2(left: &[u64], right: &[u64], out: &mut [u8], levels: usize) {
    cost_row(left, right, out, levels)
}

fn cost_row_best(left: &[u64], right: &[u64], out: &mut [u8], levels: usize) {
    #[cfg(target_arch = "x86_64")]
    if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("popcnt") {
        // SAFETY: the CPU has both features (checked just above); the body is safe Rust.
        return unsafe { cost_row_avx2(left, right, out, levels) };
    }
    cost_row(left, right, out, levels)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn census_ignores_a_gain_and_an_offset() {
        let (w, h) = (16, 12);
        let grey: Vec<f32> = (0..w * h).map(|i| ((i * 7919) % 101) as f32 / 101.0).collect();
        let brighter: Vec<f32> = grey.iter().map(|g| 0.5 * g + 0.2).collect();
        assert_eq!(transform(&grey, w, h, 2), transform(&brighter, w, h, 1));
    }

    /// The census strings of a textured `w` x `h` pair whose right view is the left one shifted:
    /// right(u) = left(u + shift), so the left pixel u is seen at u - shift.
    fn shifted_pair(w: usize, h: usize, shift: usize) -> (Vec<u64>, Vec<u64>) {
        let left: Vec<f32> = (0..w * h).map(|i| ((i * 104_729) % 251) as f32).collect();
        let right: Vec<f32> = (0..w * h).map(|i| left[(i / w) * w + (i % w + shift).min(w - 1)]).collect();
        (transform(&left, w, h, 1), transform(&right, w, h, 2))
    }

    #[test]
    fn cost_is_zero_at_the_true_shift() {
        let (w, h, shift) = (40, 10, 3);
        let (cl, cr) = shifted_pair(w, h, shift);
        let cost = cost_volume(&cl, &cr, w, h, 8, 2);
        let (v, u) = (5, 20);
        let at = |d: usize| cost[(v * w + u) * 8 + d];
        assert_eq!(at(shift), 0);
        assert!((0..8).filter(|&d| d != shift).all(|d| at(d) > 0));
        assert_eq!(cost[(v * w + 1) * 8 + 5], MAX_COST, "u - d < 0 has no match");
    }

    #[test]
    fn a_maps_cost_is_the_window_mean_of_the_cost_at_its_disparities() {
        let (w, h) = (40, 10);
        let (cl, cr) = shifted_pair(w, h, 3);
        let pair = Pair { left: cl.clone(), right: cr.clone(), width: w, height: h };
        let volume = cost_volume(&cl, &cr, w, h, 8, 1);
        // The true shift (rounded from 3.4) costs 0 away from the image's edges; 1 is not a match.
        let true_shift = pair.cost_at(&vec![3.4; w * h], 0).unwrap();
        assert_eq!(true_shift[5 * w + 20], 0.0);
        let wrong = pair.cost_at(&vec![1.0; w * h], 0).unwrap();
        assert_eq!(wrong[5 * w + 20], f32::from(volume[(5 * w + 20) * 8 + 1]));
        // Outside the right image, or no disparity: the largest cost.
        let mut d = vec![1.0; w * h];
        d[5 * w + 20] = f32::NAN;
        assert_eq!(pair.cost_at(&d, 0).unwrap()[5 * w + 20], f32::from(MAX_COST));
        assert_eq!(pair.cost_at(&vec![6.0; w * h], 0).unwrap()[5 * w + 2], f32::from(MAX_COST));
        assert!(pair.cost_at(&d[1..], 0).is_err(), "a map of another size");
        let whole = pair.cost_at(&vec![1.0; w * h], usize::MAX).unwrap();
        let mean = wrong.iter().sum::<f32>() / (w * h) as f32;
        assert!(whole.iter().all(|c| (c - mean).abs() < 1e-3), "a window past the image is all of it");
        // The window's mean, clamped at the corner (a 2x2 window there for half 1).
        let smoothed = pair.cost_at(&vec![1.0; w * h], 1).unwrap();
        let expected: f32 = (0..9).map(|k| wrong[(4 + k / 3) * w + 19 + k % 3]).sum::<f32>() / 9.0;
        assert!((smoothed[5 * w + 20] - expected).abs() < 1e-4);
        let corner = (wrong[0] + wrong[1] + wrong[w] + wrong[w + 1]) / 4.0;
        assert!((smoothed[0] - corner).abs() < 1e-4);
    }

    #[test]
    fn census_matches_its_definition_at_the_borders_too() {
        let (w, h) = (13, 9);
        let grey: Vec<f32> = (0..w * h).map(|i| ((i * 7919) % 23) as f32).collect();
        let at =
            |x: isize, y: isize| grey[y.clamp(0, h as isize - 1) as usize * w + x.clamp(0, w as isize - 1) as usize];
        let fast = transform(&grey, w, h, 3);
        for y in 0..h as isize {
            for x in 0..w as isize {
                let mut bits = 0u64;
                for j in -3..=3 {
                    for k in -4..=4 {
                        if (j, k) != (0, 0) {
                            bits = (bits << 1) | u64::from(at(x + k, y + j) < at(x, y));
                        }
                    }
                }
                assert_eq!(fast[y as usize * w + x as usize], bits, "({x}, {y})");
            }
        }
        assert_eq!(transform(&[0.5], 1, 1, 2), vec![0]);
    }
}
