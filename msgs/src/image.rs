//! `sensor_msgs/Image` <-> plain pixel buffers, for the encodings a stereo pipeline meets:
//! 8-bit colour in (`rgb8`, `bgr8`, `rgba8`, `bgra8`), `mono8`/`mono16` cameras, and `32FC1`
//! disparity or depth out.
//!
//! Row `y` of an image starts at byte `y * step`; bytes past `width * bytes_per_pixel` in a row are
//! padding and ignored. `is_bigendian` selects the byte order of `mono16` and `32FC1` samples.
//! The image is validated in full before any pixel is read: every error names the values that
//! disagree, and no input can make a conversion panic.

use thiserror::Error;

use crate::sensor_msgs::Image;
use crate::std_msgs::Header;

/// The `encoding` strings this module understands (spelled as in sensor_msgs' image_encodings).
pub mod encodings {
    pub const RGB8: &str = "rgb8";
    pub const BGR8: &str = "bgr8";
    pub const RGBA8: &str = "rgba8";
    pub const BGRA8: &str = "bgra8";
    pub const MONO8: &str = "mono8";
    pub const MONO16: &str = "mono16";
    pub const TYPE_32FC1: &str = "32FC1";
}

const RGB_SUPPORTED: &str = "rgb8, bgr8, rgba8, bgra8, mono8, mono16, 32FC1";
const MONO_SUPPORTED: &str = "mono8, mono16, 32FC1";

/// Why an image could not be converted or built.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ImageError {
    #[error("image encoding `{encoding}` is not supported here (supported: {supported})")]
    UnsupportedEncoding { encoding: String, supported: &'static str },
    #[error("image is empty: width {width}, height {height}")]
    ZeroSize { width: u32, height: u32 },
    #[error("image step {step} is shorter than a row: width {width} * {bytes_per_pixel} bytes")]
    StepTooShort { step: u32, width: u32, bytes_per_pixel: usize },
    #[error("image data is {actual} bytes, expected step {step} * height {height} = {expected}")]
    DataLength { expected: usize, actual: usize, height: u32, step: u32 },
    #[error(
        "{actual} samples given for a {width}x{height} image with {channels} channels \
         (expected {expected})"
    )]
    PixelCount { expected: usize, actual: usize, width: u32, height: u32, channels: usize },
    #[error("a {width}-pixel row of {bytes_per_pixel}-byte pixels does not fit a u32 step")]
    TooWide { width: u32, bytes_per_pixel: usize },
}

/// Interleaved RGB, row-major, `width * height * 3` samples, nominally in `[0, 1]`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RgbF32 {
    pub width: u32,
    pub height: u32,
    pub data: Vec<f32>,
}

/// One channel, row-major, `width * height` samples.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MonoF32 {
    pub width: u32,
    pub height: u32,
    pub data: Vec<f32>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Encoding {
    Rgb8,
    Bgr8,
    Rgba8,
    Bgra8,
    Mono8,
    Mono16,
    F32C1,
}

impl Encoding {
    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            encodings::RGB8 => Self::Rgb8,
            encodings::BGR8 => Self::Bgr8,
            encodings::RGBA8 => Self::Rgba8,
            encodings::BGRA8 => Self::Bgra8,
            encodings::MONO8 => Self::Mono8,
            encodings::MONO16 => Self::Mono16,
            encodings::TYPE_32FC1 => Self::F32C1,
            _ => return None,
        })
    }

    fn bytes_per_pixel(self) -> usize {
        match self {
            Self::Mono8 => 1,
            Self::Mono16 => 2,
            Self::Rgb8 | Self::Bgr8 => 3,
            Self::Rgba8 | Self::Bgra8 | Self::F32C1 => 4,
        }
    }
}

/// The one layout rule: a non-empty size, a step that holds a row of `bytes_per_pixel`-byte pixels,
/// and exactly `step * height` bytes of data.
fn check_layout(image: &Image, bytes_per_pixel: usize) -> Result<(), ImageError> {
    let (width, height, step) = (image.width, image.height, image.step);
    if width == 0 || height == 0 {
        return Err(ImageError::ZeroSize { width, height });
    }
    let row_bytes = (width as usize).saturating_mul(bytes_per_pixel);
    if (step as usize) < row_bytes {
        return Err(ImageError::StepTooShort { step, width, bytes_per_pixel });
    }
    let expected = (step as usize).saturating_mul(height as usize);
    if image.data.len() != expected {
        return Err(ImageError::DataLength { expected, actual: image.data.len(), height, step });
    }
    Ok(())
}

/// Checks that [`to_rgb_f32`] can convert `image` (a supported encoding and the layout rule),
/// without converting it: what a receiver runs before queueing an image.
pub fn validate_rgb_input(image: &Image) -> Result<(), ImageError> {
    check_layout(image, parse_encoding(image, RGB_SUPPORTED)?.bytes_per_pixel())
}

/// Checks the layout, then maps every pixel (its `bytes_per_pixel` bytes) to `C` output samples,
/// row by row.
fn convert<const C: usize>(
    image: &Image,
    bytes_per_pixel: usize,
    pixel: impl Fn(&[u8]) -> [f32; C],
) -> Result<Vec<f32>, ImageError> {
    check_layout(image, bytes_per_pixel)?;
    let (width, height, step) = (image.width, image.height, image.step);
    let mut out = Vec::with_capacity(width as usize * height as usize * C);
    // step >= row_bytes >= 1 here, so every row holds `width` whole pixels.
    for row in image.data.chunks_exact(step as usize) {
        for px in row.chunks_exact(bytes_per_pixel).take(width as usize) {
            out.extend_from_slice(&pixel(px));
        }
    }
    Ok(out)
}

fn u16_sample(px: &[u8], big_endian: bool) -> f32 {
    let b = [px[0], px[1]];
    f32::from(if big_endian { u16::from_be_bytes(b) } else { u16::from_le_bytes(b) })
}

fn f32_sample(px: &[u8], big_endian: bool) -> f32 {
    let b = [px[0], px[1], px[2], px[3]];
    if big_endian {
        f32::from_be_bytes(b)
    } else {
        f32::from_le_bytes(b)
    }
}

fn parse_encoding(image: &Image, supported: &'static str) -> Result<Encoding, ImageError> {
    Encoding::parse(&image.encoding)
        .ok_or_else(|| ImageError::UnsupportedEncoding { encoding: image.encoding.clone(), supported })
}

/// Colour (or grey replicated to three channels) in `[0, 1]`: 8-bit channels divided by 255,
/// `mono16` by 65535; alpha is dropped; `32FC1` samples are replicated unscaled and unclamped.
pub fn to_rgb_f32(image: &Image) -> Result<RgbF32, ImageError> {
    let enc = parse_encoding(image, RGB_SUPPORTED)?;
    let be = image.is_bigendian != 0;
    let bpp = enc.bytes_per_pixel();
    let u8n = |v: u8| f32::from(v) / 255.0;
    let data = match enc {
        Encoding::Rgb8 | Encoding::Rgba8 => convert(image, bpp, |p| [u8n(p[0]), u8n(p[1]), u8n(p[2])])?,
        Encoding::Bgr8 | Encoding::Bgra8 => convert(image, bpp, |p| [u8n(p[2]), u8n(p[1]), u8n(p[0])])?,
        Encoding::Mono8 => convert(image, bpp, |p| [u8n(p[0]); 3])?,
        Encoding::Mono16 => convert(image, bpp, |p| [u16_sample(p, be) / 65535.0; 3])?,
        Encoding::F32C1 => convert(image, bpp, |p| [f32_sample(p, be); 3])?,
    };
    Ok(RgbF32 { width: image.width, height: image.height, data })
}

/// Single-channel values as stored, for disparity- or depth-like data: `32FC1` as is, `mono8` and
/// `mono16` as their integer value (no scaling). Colour encodings are rejected.
pub fn to_mono_f32(image: &Image) -> Result<MonoF32, ImageError> {
    let enc = parse_encoding(image, MONO_SUPPORTED)?;
    let be = image.is_bigendian != 0;
    let bpp = enc.bytes_per_pixel();
    let data = match enc {
        Encoding::Mono8 => convert(image, bpp, |p| [f32::from(p[0])])?,
        Encoding::Mono16 => convert(image, bpp, |p| [u16_sample(p, be)])?,
        Encoding::F32C1 => convert(image, bpp, |p| [f32_sample(p, be)])?,
        Encoding::Rgb8 | Encoding::Bgr8 | Encoding::Rgba8 | Encoding::Bgra8 => {
            return Err(ImageError::UnsupportedEncoding { encoding: image.encoding.clone(), supported: MONO_SUPPORTED })
        }
    };
    Ok(MonoF32 { width: image.width, height: image.height, data })
}

/// Checks dimensions and sample count of a tightly packed buffer; returns its step in bytes.
fn packed_step(
    width: u32,
    height: u32,
    actual: usize,
    channels: usize,
    bytes_per_pixel: usize,
) -> Result<u32, ImageError> {
    if width == 0 || height == 0 {
        return Err(ImageError::ZeroSize { width, height });
    }
    let expected = (width as usize).saturating_mul(height as usize).saturating_mul(channels);
    if actual != expected {
        return Err(ImageError::PixelCount { expected, actual, width, height, channels });
    }
    u32::try_from(bytes_per_pixel)
        .ok()
        .and_then(|bpp| width.checked_mul(bpp))
        .ok_or(ImageError::TooWide { width, bytes_per_pixel })
}

impl Image {
    /// A `32FC1` image (little-endian, no row padding) from row-major samples, e.g. disparity.
    pub fn from_mono_f32(header: Header, width: u32, height: u32, pixels: &[f32]) -> Result<Image, ImageError> {
        let step = packed_step(width, height, pixels.len(), 1, 4)?;
        let data = pixels.iter().flat_map(|v| v.to_le_bytes()).collect();
        Ok(Image { header, height, width, encoding: encodings::TYPE_32FC1.to_owned(), is_bigendian: 0, step, data })
    }

    /// An `rgb8` image (no row padding) from row-major interleaved RGB bytes.
    pub fn from_rgb8(header: Header, width: u32, height: u32, rgb: &[u8]) -> Result<Image, ImageError> {
        let step = packed_step(width, height, rgb.len(), 3, 3)?;
        Ok(Image {
            header,
            height,
            width,
            encoding: encodings::RGB8.to_owned(),
            is_bigendian: 0,
            step,
            data: rgb.to_vec(),
        })
    }
}
