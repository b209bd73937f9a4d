//! Segment fill of proxy labels: a flat, uniformly coloured region of the image (a textureless
//! wall, a table top) is taken to be one surface, and where the matcher's few labels on it agree
//! on one (a constant disparity or a plane), its unlabelled pixels get that surface. The matcher
//! labels almost none of such a region (its cost is flat along the row), the row fill
//! ([`crate::proxy::fill_rows`]) only spans gaps between two labels of one row, and the
//! photometric error leaves the rest free: adaptation then moves the wall at will (BENCHMARKS.md,
//! "2026-12-24, night").

use crate::components;
use crate::image_io::{DisparityMap, RgbImage};

/// Mean |horizontal grey gradient| over a pixel's 9x9 window below which the pixel is flat (grey
/// in [0, 1]; 2 grey levels of 255).
const FLAT_GRADIENT: f32 = 2.0 / 255.0;
/// Half side of that window.
const FLAT_RADIUS: usize = 4;
/// 4-neighbours of one segment differ by at most this in every colour channel.
const SEGMENT_COLOUR: f32 = 2.0 / 255.0;
/// Segments smaller than this are left alone: a small flat patch is as often a shadow or a patch
/// of sky as a surface.
const MIN_SEGMENT: usize = 200;
/// Labels a segment needs before a surface is fitted to them.
const MIN_LABELS: usize = 50;
/// A label is an inlier of a surface within this many pixels of it.
const INLIER: f32 = 1.0;
/// A segment's unlabelled pixels get its surface only within this many pixels (along rows and
/// columns) of a label that agrees with it: a plane fitted to labels in one corner of a wall
/// extrapolates badly across the rest (Midd2 1-2's corner on the stream, BENCHMARKS.md,
/// "2026-12-24, night"), and 20 px kept fewer gains than 40 there.
const REACH: usize = 40;
/// Iteratively reweighted least squares of the plane: iterations, and the residual below which a
/// label's weight stops growing (an L1 fit, robust to the matcher's stray labels).
const IRLS_ITERATIONS: usize = 8;
const IRLS_FLOOR: f64 = 0.5;

/// A surface of disparity over the image plane, d = a u + b v + c.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Surface {
    a: f64,
    b: f64,
    c: f64,
}

impl Surface {
    fn at(&self, u: usize, v: usize) -> f32 {
        (self.a * u as f64 + self.b * v as f64 + self.c) as f32
    }

    /// Whether a label (u, v, d) is an inlier of the surface.
    fn agrees(&self, &(u, v, d): &(usize, usize, f32)) -> bool {
        (self.at(u, v) - d).abs() <= INLIER
    }
}

/// Fills the unlabelled (NaN) pixels of each flat segment of `image` whose labels in `map` lie, for
/// at least `agreement` of them, within 1 px of one constant disparity (their median) or of one
/// plane (a robust fit), whichever holds more of them, at the pixels within [`REACH`] of a label
/// that agrees with it. The constant is tried because a plane fitted to labels in one corner of a
/// wall extrapolates badly across the rest of it. Segments with too few pixels or labels, filled
/// values below 0, and `agreement` <= 0 or NaN leave pixels as they are; a map whose size differs
/// from the image's is left alone.
pub fn fill_segments(map: &mut DisparityMap, image: &RgbImage, agreement: f32) {
    let (w, h) = (map.width, map.height);
    if agreement.is_nan() || agreement <= 0.0 || w == 0 || h == 0 || image.width != w || image.height != h {
        return;
    }
    let flat = flat_pixels(image);
    components::for_each(
        w,
        h,
        |i| flat[i],
        |i, n| same_colour(image, i, n),
        |members| {
            if members.len() >= MIN_SEGMENT {
                fill_one(map, members, agreement);
            }
        },
    );
}

fn same_colour(image: &RgbImage, i: usize, j: usize) -> bool {
    let (a, b) = (&image.data[3 * i..3 * i + 3], &image.data[3 * j..3 * j + 3]);
    a.iter().zip(b).all(|(x, y)| (x - y).abs() <= SEGMENT_COLOUR)
}

/// Pixels whose 9x9 window (clipped at the border) has a mean |horizontal grey gradient| below
/// [`FLAT_GRADIENT`]: horizontal, because a matcher along rows needs texture along them.
fn flat_pixels(image: &RgbImage) -> Vec<bool> {
    let (w, h) = (image.width, image.height);
    let grey: Vec<f32> = image.data.chunks_exact(3).map(|p| (p[0] + p[1] + p[2]) / 3.0).collect();
    let gradient: Vec<f64> =
        (0..w * h).map(|i| if i % w + 1 < w { (grey[i + 1] - grey[i]).abs() as f64 } else { 0.0 }).collect();
    // Non-finite images compare false: such pixels are never flat.
    window_means(&gradient, w, h, FLAT_RADIUS).into_iter().map(|m| m < FLAT_GRADIENT as f64).collect()
}

/// The mean of `values` (rows of `w`, `h` of them) over each pixel's (2r + 1) x (2r + 1) window,
/// clipped at the border, by a summed-area table.
fn window_means(values: &[f64], w: usize, h: usize, r: usize) -> Vec<f64> {
    // One row and column of zeros in front.
    let mut sat = vec![0f64; (w + 1) * (h + 1)];
    for v in 0..h {
        let mut row = 0f64;
        for u in 0..w {
            row += values[v * w + u];
            sat[(v + 1) * (w + 1) + u + 1] = sat[v * (w + 1) + u + 1] + row;
        }
    }
    let mut means = vec![0f64; w * h];
    for v in 0..h {
        let (y0, y1) = (v.saturating_sub(r), (v + r + 1).min(h));
        for u in 0..w {
            let (x0, x1) = (u.saturating_sub(r), (u + r + 1).min(w));
            let sum = sat[y1 * (w + 1) + x1] - sat[y0 * (w + 1) + x1] - sat[y1 * (w + 1) + x0] + sat[y0 * (w + 1) + x0];
            means[v * w + u] = sum / ((y1 - y0) * (x1 - x0)) as f64;
        }
    }
    means
}

fn fill_one(map: &mut DisparityMap, members: &[usize], agreement: f32) {
    let w = map.width;
    let labels: Vec<(usize, usize, f32)> =
        members.iter().filter(|&&i| map.data[i].is_finite()).map(|&i| (i % w, i / w, map.data[i])).collect();
    if labels.len() < MIN_LABELS || labels.len() == members.len() {
        return;
    }
    // A surface's inliers, where its fill reaches from.
    let inliers = |s: &Surface| -> Vec<(usize, usize)> {
        labels.iter().filter(|l| s.agrees(l)).map(|&(u, v, _)| (u, v)).collect()
    };
    let constant = Surface { a: 0.0, b: 0.0, c: median(labels.iter().map(|l| l.2).collect()) as f64 };
    let mut best = (inliers(&constant), constant);
    if let Some(plane) = robust_plane(&labels) {
        let agree = inliers(&plane);
        if agree.len() > best.0.len() {
            best = (agree, plane);
        }
    }
    let (agreeing, surface) = best;
    if (agreeing.len() as f32) < agreement * labels.len() as f32 {
        return;
    }
    let reached = Reach::of(members, w, &agreeing);
    for &i in members {
        if !map.data[i].is_finite() && reached.covers(i % w, i / w) {
            let d = surface.at(i % w, i / w);
            if d.is_finite() && d >= 0.0 {
                map.data[i] = d;
            }
        }
    }
}

/// The pixels of a segment's bounding box within [`REACH`] (Chebyshev distance) of a point.
struct Reach {
    x0: usize,
    y0: usize,
    width: usize,
    near: Vec<bool>,
}

impl Reach {
    /// Over the bounding box of `members` (indices into rows of `w`): the pixels whose window of
    /// half-side REACH holds one of `points`.
    fn of(members: &[usize], w: usize, points: &[(usize, usize)]) -> Self {
        let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
        for &i in members {
            let (u, v) = (i % w, i / w);
            (x0, y0, x1, y1) = (x0.min(u), y0.min(v), x1.max(u), y1.max(v));
        }
        let (bw, bh) = ((x1 + 1).saturating_sub(x0), (y1 + 1).saturating_sub(y0));
        let mut marks = vec![0f64; bw * bh];
        for &(u, v) in points.iter().filter(|&&(u, v)| (x0..=x1).contains(&u) && (y0..=y1).contains(&v)) {
            marks[(v - y0) * bw + (u - x0)] = 1.0;
        }
        let near = window_means(&marks, bw, bh, REACH).into_iter().map(|m| m > 0.0).collect();
        Self { x0, y0, width: bw, near }
    }

    fn covers(&self, u: usize, v: usize) -> bool {
        let inside = u >= self.x0 && v >= self.y0 && u - self.x0 < self.width;
        inside && self.near.get((v - self.y0) * self.width + (u - self.x0)).copied().unwrap_or(false)
    }
}

fn median(mut values: Vec<f32>) -> f32 {
    let mid = values.len() / 2;
    let (_, m, _) = values.select_nth_unstable_by(mid, f32::total_cmp);
    *m
}

/// The plane that minimises the labels' summed absolute residual, by iteratively reweighted least
/// squares from the least-squares plane; None where the labels do not span a plane (one row or
/// one column of them).
fn robust_plane(labels: &[(usize, usize, f32)]) -> Option<Surface> {
    // Centred coordinates keep the normal equations well conditioned at 640 px.
    let n = labels.len() as f64;
    let (cu, cv) = labels.iter().fold((0.0, 0.0), |(a, b), l| (a + l.0 as f64 / n, b + l.1 as f64 / n));
    let mut weights = vec![1f64; labels.len()];
    let mut plane = None;
    for _ in 0..IRLS_ITERATIONS {
        let mut m = [[0f64; 3]; 3];
        let mut r = [0f64; 3];
        for (&(u, v, d), &wt) in labels.iter().zip(&weights) {
            let x = [u as f64 - cu, v as f64 - cv, 1.0];
            for i in 0..3 {
                for j in 0..3 {
                    m[i][j] += wt * x[i] * x[j];
                }
                r[i] += wt * x[i] * d as f64;
            }
        }
        let [a, b, c] = solve3(m, r)?;
        let s = Surface { a, b, c: c - a * cu - b * cv };
        for (wt, &(u, v, d)) in weights.iter_mut().zip(labels) {
            *wt = 1.0 / ((s.at(u, v) - d).abs() as f64).max(IRLS_FLOOR);
        }
        plane = Some(s);
    }
    plane
}

/// Solves m x = r by Cramer's rule; None for a (nearly) singular m.
fn solve3(m: [[f64; 3]; 3], r: [f64; 3]) -> Option<[f64; 3]> {
    let det = |m: &[[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(&m);
    let scale = m.iter().flatten().map(|x| x.abs()).fold(0.0, f64::max).powi(3);
    if !d.is_finite() || d.abs() <= 1e-12 * scale {
        return None;
    }
    let mut x = [0f64; 3];
    for (k, xk) in x.iter_mut().enumerate() {
        let mut mk = m;
        for i in 0..3 {
            mk[i][k] = r[i];
        }
        *xk = det(&mk) / d;
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    const N: f32 = f32::NAN;

    /// A w x h image of one grey, with a vertical band of another grey at columns `band`.
    fn two_tone(w: usize, h: usize, band: std::ops::Range<usize>) -> RgbImage {
        let mut data = Vec::with_capacity(w * h * 3);
        for _ in 0..h {
            for u in 0..w {
                let g = if band.contains(&u) { 0.8 } else { 0.3 };
                data.extend([g, g, g]);
            }
        }
        RgbImage { width: w, height: h, data }
    }

    fn sparse(w: usize, h: usize, every: usize, d: impl Fn(usize, usize) -> f32) -> DisparityMap {
        let mut data = vec![N; w * h];
        for v in 0..h {
            for u in 0..w {
                if (v * w + u).is_multiple_of(every) {
                    data[v * w + u] = d(u, v);
                }
            }
        }
        DisparityMap { width: w, height: h, data }
    }

    #[test]
    fn a_flat_wall_with_agreeing_labels_is_filled_with_their_constant() {
        let image = two_tone(40, 30, 0..0);
        let mut map = sparse(40, 30, 7, |_, _| 12.0);
        // Strays the median ignores.
        map.data[1] = 40.0;
        map.data[8] = 3.0;
        fill_segments(&mut map, &image, 0.7);
        let filled: Vec<usize> = (0..map.data.len()).filter(|&i| i != 1 && i != 8).collect();
        assert!(filled.iter().all(|&i| map.data[i] == 12.0));
        assert_eq!((map.data[1], map.data[8]), (40.0, 3.0), "labels are never changed");
    }

    #[test]
    fn the_surface_reaches_only_so_far_from_its_agreeing_labels() {
        // A wall 200 px wide whose labels all lie in its first 10 columns.
        let (w, h) = (200, 30);
        let image = two_tone(w, h, 0..0);
        let mut map = sparse(w, h, 1, |_, _| 12.0);
        for v in 0..h {
            map.data[v * w + 10..(v + 1) * w].fill(N);
        }
        fill_segments(&mut map, &image, 0.7);
        let last = 9 + REACH;
        assert!((0..h).all(|v| map.data[v * w + last] == 12.0), "within reach");
        assert!((0..h).all(|v| map.data[v * w + last + 1].is_nan()), "beyond reach");
    }

    #[test]
    fn a_slanted_plane_is_filled_with_the_plane() {
        let image = two_tone(60, 40, 0..0);
        let truth = |u: usize, v: usize| 5.0 + 0.2 * u as f32 + 0.05 * v as f32;
        let mut map = sparse(60, 40, 9, truth);
        fill_segments(&mut map, &image, 0.7);
        for v in 0..40 {
            for u in 0..60 {
                assert!((map.data[v * 60 + u] - truth(u, v)).abs() < 1e-3, "({u}, {v}): {}", map.data[v * 60 + u]);
            }
        }
    }

    #[test]
    fn disagreeing_labels_few_labels_texture_and_colour_edges_leave_pixels_unlabelled() {
        // Labels that agree on no surface.
        let image = two_tone(40, 30, 0..0);
        let mut map = sparse(40, 30, 5, |u, v| ((u * 7 + v * 13) % 30) as f32);
        fill_segments(&mut map, &image, 0.7);
        assert_eq!(map.data.iter().filter(|d| d.is_finite()).count(), 240);
        // Too few labels.
        let mut map = sparse(40, 30, 40, |_, _| 12.0);
        fill_segments(&mut map, &image, 0.7);
        assert_eq!(map.data.iter().filter(|d| d.is_finite()).count(), 30);
        // Texture: alternating columns are never flat.
        let mut striped = two_tone(40, 30, 0..0);
        for (i, p) in striped.data.chunks_exact_mut(3).enumerate() {
            p.fill(if i % 2 == 0 { 0.2 } else { 0.7 });
        }
        let mut map = sparse(40, 30, 7, |_, _| 12.0);
        fill_segments(&mut map, &striped, 0.7);
        assert_eq!(map.data.iter().filter(|d| d.is_finite()).count(), 172);
        // A band of another colour is another segment: its pixels get nothing from the wall's
        // labels (it has none of its own), and the band's neighbourhood is not flat.
        let banded = two_tone(60, 30, 25..45);
        let mut map = sparse(60, 30, 7, |u, _| if (25..45).contains(&u) { N } else { 12.0 });
        fill_segments(&mut map, &banded, 0.7);
        for v in 0..30 {
            for u in 25..45 {
                assert!(map.data[v * 60 + u].is_nan(), "band pixel ({u}, {v}) filled");
            }
        }
        assert!(map.data[10 * 60 + 3] == 12.0, "the wall is filled");
    }

    #[test]
    fn hostile_input_changes_nothing() {
        let image = two_tone(40, 30, 0..0);
        let base = sparse(40, 30, 7, |_, _| 12.0);
        for agreement in [0.0, -1.0, f32::NAN] {
            let mut map = base.clone();
            fill_segments(&mut map, &image, agreement);
            assert_eq!(map.data.iter().filter(|d| d.is_finite()).count(), 172, "agreement {agreement}");
        }
        // A map of another size than the image, degenerate maps, a NaN image.
        let mut map = sparse(20, 30, 7, |_, _| 12.0);
        fill_segments(&mut map, &image, 0.7);
        assert_eq!(map.data.iter().filter(|d| d.is_finite()).count(), 86);
        fill_segments(
            &mut DisparityMap { width: 0, height: 0, data: vec![] },
            &RgbImage { width: 0, height: 0, data: vec![] },
            0.7,
        );
        let mut one = DisparityMap { width: 1, height: 1, data: vec![N] };
        fill_segments(&mut one, &RgbImage { width: 1, height: 1, data: vec![0.5; 3] }, 0.7);
        assert!(one.data[0].is_nan());
        let nan_image = RgbImage { width: 40, height: 30, data: vec![f32::NAN; 3600] };
        let mut map = base.clone();
        fill_segments(&mut map, &nan_image, 0.7);
        assert_eq!(map.data.iter().filter(|d| d.is_finite()).count(), 172);
        // A plane that would go below zero leaves those pixels unlabelled.
        let mut map = sparse(60, 40, 9, |u, _| if u < 20 { 5.0 - 0.2 * u as f32 } else { N });
        fill_segments(&mut map, &two_tone(60, 40, 0..0), 0.7);
        assert!(map.data.iter().all(|d| !d.is_finite() || *d >= 0.0));
        assert!(map.data[10 * 60 + 20].is_finite() && map.data[10 * 60 + 40].is_nan());
    }
}
