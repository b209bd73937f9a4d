//! Images and disparity maps as plain buffers (no torch), their files (PNG, PFM) and their
//! conversion to tensors.

use std::path::Path;

use tch::{Kind, Tensor};

use crate::error::{Error, Result};

/// Interleaved RGB in [0, 1], row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbImage {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

/// The right-view column that left-view column `u` with disparity `d` looks up, u - d rounded to
/// the nearest (halves up); None for a non-finite d or outside a row of `width`.
#[inline]
pub fn matched_column(u: usize, d: f32, width: usize) -> Option<usize> {
    // Truncation is the floor of a non-negative number (`round` is a libm call without SSE4.1).
    let m = u as f32 - d + 0.5;
    (d.is_finite() && m >= 0.0 && m < width as f32).then_some(m as usize)
}

/// A disparity map in pixels, row-major; NaN where unknown.
#[derive(Debug, Clone, PartialEq)]
pub struct DisparityMap {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

impl DisparityMap {
    pub fn get(&self, u: usize, v: usize) -> f32 {
        self.data[v * self.width + u]
    }
}

impl RgbImage {
    /// [1, 3, H, W] float tensor.
    pub fn to_tensor(&self) -> Tensor {
        Tensor::from_slice(&self.data)
            .view([self.height as i64, self.width as i64, 3])
            .permute([2, 0, 1])
            .unsqueeze(0)
            .contiguous()
    }

    /// From a [1, 3, H, W] tensor.
    pub fn from_tensor(t: &Tensor) -> Result<Self> {
        let (_, c, h, w) = t.size4().map_err(|e| Error::Input(e.to_string()))?;
        if c != 3 {
            return Err(Error::Input(format!("expected 3 channels, got {c}")));
        }
        let data = Vec::<f32>::try_from(t.get(0).permute([1, 2, 0]).contiguous().flatten(0, -1).to_kind(Kind::Float))?;
        Ok(Self { width: w as usize, height: h as usize, data })
    }

    /// Area-averaged resize (the evaluation convention's downscale).
    pub fn resize_area(&self, width: usize, height: usize) -> Result<Self> {
        let t = self.to_tensor().adaptive_avg_pool2d([height as i64, width as i64]);
        Self::from_tensor(&t)
    }

    /// The image moved `dx` columns to the right (to the left when negative): column x shows
    /// column x - dx, and the columns with nothing to show repeat the nearest edge column. On a
    /// right view this takes `dx` off every disparity (d = u_l - u_r).
    pub fn shifted(&self, dx: i64) -> Self {
        let (w, h) = (self.width, self.height);
        let mut data = Vec::with_capacity(self.data.len());
        for y in 0..h {
            for x in 0..w as i64 {
                let src = (x - dx).clamp(0, w as i64 - 1) as usize;
                data.extend_from_slice(&self.data[3 * (y * w + src)..3 * (y * w + src) + 3]);
            }
        }
        Self { width: w, height: h, data }
    }

    /// Interleaved RGB8 ([`to_byte`] of every channel): what an 8-bit file or image message of the
    /// image holds.
    pub fn to_bytes(&self) -> Vec<u8> {
        self.data.iter().map(|&v| to_byte(v)).collect()
    }

    /// The image as an 8-bit camera or bag delivers it: every channel at its nearest 8-bit level
    /// ([`to_byte`]), the values [`load_rgb`] and the node's image messages give. A resize leaves
    /// shading finer than one level, which the matcher labels a textureless wall by and no camera
    /// frame has (BENCHMARKS.md, "2026-12-25, Stop 40"). Non-finite values stay.
    pub fn quantised(&self) -> Self {
        let level = |v: f32| if v.is_finite() { f32::from(to_byte(v)) / 255.0 } else { v };
        Self { width: self.width, height: self.height, data: self.data.iter().map(|&v| level(v)).collect() }
    }
}

/// A channel value in [0, 1] as its nearest 8-bit level, clamped (NaN gives 0).
#[inline]
pub fn to_byte(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0).round() as u8
}

pub fn load_rgb(path: &Path) -> Result<RgbImage> {
    let img = image::open(path).map_err(|e| Error::Image { path: path.to_path_buf(), reason: e.to_string() })?;
    let rgb = img.to_rgb8();
    let (w, h) = rgb.dimensions();
    let data = rgb.into_raw().into_iter().map(|b| b as f32 / 255.0).collect();
    Ok(RgbImage { width: w as usize, height: h as usize, data })
}

/// An 8- or 16-bit PNG disparity map: disparity = value * `scale`, 0 = unknown (Middlebury).
pub fn load_disparity_png(path: &Path, scale: f32) -> Result<DisparityMap> {
    let img = image::open(path).map_err(|e| Error::Image { path: path.to_path_buf(), reason: e.to_string() })?;
    let g = img.to_luma16();
    let (w, h) = g.dimensions();
    let is16 = matches!(img.color(), image::ColorType::L16 | image::ColorType::Rgb16 | image::ColorType::Rgba16);
    let data = g
        .into_raw()
        .into_iter()
        .map(|v| {
            let raw = if is16 { v as f32 } else { (v >> 8) as f32 };
            if raw == 0.0 {
                f32::NAN
            } else {
                raw * scale
            }
        })
        .collect();
    Ok(DisparityMap { width: w as usize, height: h as usize, data })
}

/// A PFM disparity map (bottom-up rows as the format says; inf = unknown).
pub fn load_pfm(path: &Path) -> Result<DisparityMap> {
    let bytes = std::fs::read(path).map_err(|e| Error::Io { path: path.to_path_buf(), source: e })?;
    let bad = |r: &str| Error::Image { path: path.to_path_buf(), reason: format!("PFM: {r}") };
    let mut fields = Vec::new();
    let mut pos = 0;
    while fields.len() < 4 && pos < bytes.len() {
        while pos < bytes.len() && bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        let start = pos;
        while pos < bytes.len() && !bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        fields.push(String::from_utf8_lossy(&bytes[start..pos]).to_string());
    }
    pos += 1; // the single whitespace byte after the scale
    if fields.len() < 4 || fields[0] != "Pf" {
        return Err(bad("only single-channel `Pf` files are supported"));
    }
    let w: usize = fields[1].parse().map_err(|_| bad("bad width"))?;
    let h: usize = fields[2].parse().map_err(|_| bad("bad height"))?;
    let scale: f32 = fields[3].parse().map_err(|_| bad("bad scale"))?;
    let body = bytes.get(pos..pos + w * h * 4).ok_or_else(|| bad("data shorter than width x height"))?;
    let mut data = vec![0f32; w * h];
    for (i, c) in body.chunks_exact(4).enumerate() {
        let arr = [c[0], c[1], c[2], c[3]];
        let v = if scale < 0.0 { f32::from_le_bytes(arr) } else { f32::from_be_bytes(arr) };
        let (row, col) = (h - 1 - i / w, i % w);
        data[row * w + col] = if v.is_finite() { v } else { f32::NAN };
    }
    Ok(DisparityMap { width: w, height: h, data })
}

impl DisparityMap {
    /// Nearest-sample resize with values scaled by the width ratio (the evaluation convention).
    pub fn resize_nearest(&self, width: usize, height: usize) -> Self {
        let scale = width as f32 / self.width as f32;
        let mut data = Vec::with_capacity(width * height);
        for v in 0..height {
            let sv = ((v as f32 + 0.5) * self.height as f32 / height as f32) as usize;
            for u in 0..width {
                let su = ((u as f32 + 0.5) * self.width as f32 / width as f32) as usize;
                data.push(self.get(su.min(self.width - 1), sv.min(self.height - 1)) * scale);
            }
        }
        Self { width, height, data }
    }

    /// From a [1, 1, H, W] (or [H, W]) tensor.
    pub fn from_tensor(t: &Tensor) -> Result<Self> {
        let s = t.size();
        let (h, w) = (s[s.len() - 2], s[s.len() - 1]);
        let data = Vec::<f32>::try_from(t.contiguous().flatten(0, -1).to_kind(Kind::Float))?;
        Ok(Self { width: w as usize, height: h as usize, data })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn to_tensor_puts_each_channel_in_its_plane_and_from_tensor_undoes_it() {
        let (w, h) = (5, 3);
        let image = RgbImage { width: w, height: h, data: (0..w * h * 3).map(|i| i as f32).collect() };
        let t = image.to_tensor();
        assert_eq!(t.size(), [1, 3, h as i64, w as i64]);
        for (y, x, c) in [(0, 0, 0), (2, 4, 2), (1, 3, 1)] {
            let expected = image.data[(y * w + x) * 3 + c];
            assert_eq!(t.double_value(&[0, c as i64, y as i64, x as i64]) as f32, expected);
        }
        assert_eq!(RgbImage::from_tensor(&t).unwrap().data, image.data);
        let empty = RgbImage { width: 0, height: 0, data: vec![] };
        assert_eq!(empty.to_tensor().size(), [1, 3, 0, 0]);
    }

    #[test]
    fn shifted_moves_the_columns_and_repeats_the_edge() {
        let img = RgbImage { width: 3, height: 1, data: (0..9).map(|v| v as f32).collect() };
        let cols = |i: &RgbImage| i.data.chunks(3).map(|p| p[0]).collect::<Vec<_>>();
        assert_eq!(cols(&img.shifted(0)), [0.0, 3.0, 6.0]);
        assert_eq!(cols(&img.shifted(1)), [0.0, 0.0, 3.0]);
        assert_eq!(cols(&img.shifted(-1)), [3.0, 6.0, 6.0]);
        assert_eq!(cols(&img.shifted(100)), [0.0, 0.0, 0.0]);
        assert_eq!(cols(&img.shifted(-100)), [6.0, 6.0, 6.0]);
        assert_eq!(img.shifted(2).data[6..9], [0.0, 1.0, 2.0], "all three channels move");
    }

    #[test]
    fn quantised_is_what_an_8_bit_file_of_the_image_loads_as() {
        // A real view at the stream's third size: the area resize leaves values between levels.
        let view = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/middlebury/Midd1/view1.png");
        let resized = load_rgb(&view).unwrap().resize_area(465, 370).unwrap();
        let q = resized.quantised();
        let between = resized.data.iter().zip(&q.data).filter(|(a, b)| a != b).count();
        assert!(between > resized.data.len() / 2, "{between} of {} values moved", resized.data.len());
        assert!(resized.data.iter().zip(&q.data).all(|(a, b)| (a - b).abs() <= 0.5 / 255.0 + 1e-6));
        let dir = std::env::temp_dir().join(format!("sssmnet_quantised_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("view1.png");
        image::RgbImage::from_raw(465, 370, q.to_bytes()).unwrap().save(&path).unwrap();
        let loaded = load_rgb(&path).unwrap();
        std::fs::remove_dir_all(&dir).ok();
        assert_eq!(loaded.data, q.data, "not the values an 8-bit file gives");
        assert_eq!(q.quantised().data, q.data);
        let odd = RgbImage { width: 1, height: 1, data: vec![-0.2, 1.7, f32::NAN] }.quantised();
        assert_eq!(odd.data[..2], [0.0, 1.0]);
        assert!(odd.data[2].is_nan());
    }
}
