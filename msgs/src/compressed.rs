//! `sensor_msgs/CompressedImage` as image_transport's `compressed` plugin writes it, decoded to a
//! `sensor_msgs/Image` (the plugin's subscriber side, with the `image` crate instead of OpenCV).
//!
//! The plugin's `format` is `<original encoding>; <jpeg|png> compressed <encoding fed to the codec>`,
//! e.g. `rgb8; jpeg compressed bgr8`, `bgr8; png compressed bgr8`, `mono8; jpeg compressed ` (grey
//! images are compressed as they are, so nothing follows `compressed`). Older publishers wrote
//! just `jpeg` or `png`. The file itself holds true colours whatever the channel order of the
//! original, so the decoded pixels are put back into the original encoding when it is one of
//! `rgb8`, `bgr8`, `rgba8`, `bgra8`, `mono8`, `mono16`; otherwise (or without one) the image comes
//! out `rgb8`, or `mono8` for a grey file. `compressedDepth` (the depth plugin) is refused.

use std::io::Cursor;

use thiserror::Error;

use crate::image::encodings;
use crate::sensor_msgs::{CompressedImage, Image};

/// Why a compressed image could not be decoded.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum CompressedError {
    #[error("compressed image format `{0}` is not supported (expected image_transport's jpeg or png, e.g. `rgb8; jpeg compressed bgr8`)")]
    UnsupportedFormat(String),
    #[error("cannot decode the {codec} data of a compressed image: {detail}")]
    Decode { codec: &'static str, detail: String },
    #[error("decoded image is too large: {width}x{height}")]
    TooLarge { width: u32, height: u32 },
}

/// The codec named in a `format` string.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Codec {
    Jpeg,
    Png,
}

impl Codec {
    pub fn name(self) -> &'static str {
        match self {
            Codec::Jpeg => "jpeg",
            Codec::Png => "png",
        }
    }
}

/// The original encoding (empty when the format names none) and the codec of a `format` string.
pub fn parse_format(format: &str) -> Result<(String, Codec), CompressedError> {
    let unsupported = || CompressedError::UnsupportedFormat(format.to_owned());
    let (original, rest) = match format.split_once(';') {
        Some((o, r)) => (o.trim(), r.trim()),
        None => ("", format.trim()),
    };
    if rest.contains("compressedDepth") {
        return Err(unsupported());
    }
    let codec = match rest.split_whitespace().next().map(str::to_ascii_lowercase).as_deref() {
        Some("jpeg" | "jpg") => Codec::Jpeg,
        Some("png") => Codec::Png,
        _ => return Err(unsupported()),
    };
    Ok((original.to_owned(), codec))
}

/// Decodes `msg` into an `Image` with its header (see the module documentation for the encoding).
pub fn decompress(msg: &CompressedImage) -> Result<Image, CompressedError> {
    let (original, codec) = parse_format(&msg.format)?;
    let format = match codec {
        Codec::Jpeg => image::ImageFormat::Jpeg,
        Codec::Png => image::ImageFormat::Png,
    };
    let mut reader = image::ImageReader::with_format(Cursor::new(&msg.data), format);
    // The default limits bound the allocation (512 MiB); a lying header cannot exhaust memory.
    reader.limits(image::Limits::default());
    let decoded =
        reader.decode().map_err(|e| CompressedError::Decode { codec: codec.name(), detail: e.to_string() })?;
    let (width, height) = (decoded.width(), decoded.height());
    let grey = !decoded.color().has_color();
    let (encoding, channels, data): (&str, u32, Vec<u8>) = match original.as_str() {
        encodings::MONO8 => (encodings::MONO8, 1, decoded.to_luma8().into_raw()),
        encodings::MONO16 => {
            (encodings::MONO16, 2, decoded.to_luma16().into_raw().iter().flat_map(|v| v.to_le_bytes()).collect())
        }
        encodings::BGR8 => (encodings::BGR8, 3, swap_rb(decoded.to_rgb8().into_raw(), 3)),
        encodings::RGBA8 => (encodings::RGBA8, 4, decoded.to_rgba8().into_raw()),
        encodings::BGRA8 => (encodings::BGRA8, 4, swap_rb(decoded.to_rgba8().into_raw(), 4)),
        encodings::RGB8 => (encodings::RGB8, 3, decoded.to_rgb8().into_raw()),
        _ if grey => (encodings::MONO8, 1, decoded.to_luma8().into_raw()),
        _ => (encodings::RGB8, 3, decoded.to_rgb8().into_raw()),
    };
    let step = width.checked_mul(channels).ok_or(CompressedError::TooLarge { width, height })?;
    Ok(Image { header: msg.header.clone(), height, width, encoding: encoding.to_owned(), is_bigendian: 0, step, data })
}

fn swap_rb(mut data: Vec<u8>, channels: usize) -> Vec<u8> {
    for px in data.chunks_exact_mut(channels) {
        px.swap(0, 2);
    }
    data
}

/// Encodes an 8-bit `rgb8`/`bgr8`/`mono8` image as the compressed plugin would (JPEG at
/// `quality`, or PNG), with its `format` string. For tests and the benchmark.
pub fn compress(image: &Image, codec: Codec, quality: u8) -> Result<CompressedImage, CompressedError> {
    let unsupported = || CompressedError::UnsupportedFormat(image.encoding.clone());
    let (w, h) = (image.width, image.height);
    let channels = match image.encoding.as_str() {
        encodings::RGB8 | encodings::BGR8 => 3usize,
        encodings::MONO8 => 1,
        _ => return Err(unsupported()),
    };
    let row = w as usize * channels;
    let mut packed = Vec::with_capacity(row * h as usize);
    for y in 0..h as usize {
        let start = y * image.step as usize;
        packed.extend_from_slice(image.data.get(start..start + row).ok_or_else(unsupported)?);
    }
    if image.encoding == encodings::BGR8 {
        packed = swap_rb(packed, 3);
    }
    let color = if channels == 3 { image::ExtendedColorType::Rgb8 } else { image::ExtendedColorType::L8 };
    let mut out = Vec::new();
    let encoded = match codec {
        Codec::Jpeg => {
            image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, quality).encode(&packed, w, h, color)
        }
        Codec::Png => {
            use image::ImageEncoder;
            image::codecs::png::PngEncoder::new(&mut out).write_image(&packed, w, h, color)
        }
    };
    encoded.map_err(|e| CompressedError::Decode { codec: codec.name(), detail: e.to_string() })?;
    let fed = if channels == 3 { "bgr8" } else { "" };
    let format = format!("{}; {} compressed {fed}", image.encoding, codec.name());
    Ok(CompressedImage { header: image.header.clone(), format, data: out })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rgb(w: u32, h: u32) -> Image {
        let data: Vec<u8> = (0..w * h).flat_map(|i| [(i * 7) as u8, (i * 3) as u8, 200]).collect();
        Image { width: w, height: h, step: w * 3, encoding: "rgb8".into(), data, ..Default::default() }
    }

    #[test]
    fn formats_of_the_compressed_plugin_parse() {
        assert_eq!(parse_format("rgb8; jpeg compressed bgr8").unwrap(), ("rgb8".into(), Codec::Jpeg));
        assert_eq!(parse_format("bgr8; png compressed bgr8").unwrap(), ("bgr8".into(), Codec::Png));
        assert_eq!(parse_format("mono8; jpeg compressed ").unwrap(), ("mono8".into(), Codec::Jpeg));
        assert_eq!(parse_format("jpeg").unwrap(), ("".into(), Codec::Jpeg));
        assert!(parse_format("16UC1; compressedDepth png").is_err());
        assert!(parse_format("rgb8; theora").is_err());
    }

    #[test]
    fn png_round_trips_exactly_in_the_original_channel_order() {
        let img = rgb(5, 3);
        let c = compress(&img, Codec::Png, 0).unwrap();
        assert_eq!(c.format, "rgb8; png compressed bgr8");
        assert_eq!(decompress(&c).unwrap(), img);
        let bgr = Image { encoding: "bgr8".into(), data: swap_rb(img.data.clone(), 3), ..img.clone() };
        let c = compress(&bgr, Codec::Png, 0).unwrap();
        assert_eq!(c.format, "bgr8; png compressed bgr8");
        assert_eq!(decompress(&c).unwrap(), bgr);
    }

    #[test]
    fn jpeg_decodes_to_the_size_and_encoding_and_garbage_is_an_error() {
        let img = rgb(16, 8);
        let c = compress(&img, Codec::Jpeg, 95).unwrap();
        let d = decompress(&c).unwrap();
        assert_eq!((d.width, d.height, d.step, d.encoding.as_str()), (16, 8, 48, "rgb8"));
        let bad = CompressedImage { data: vec![0xff, 0xd8, 1, 2, 3], ..c };
        assert!(matches!(decompress(&bad), Err(CompressedError::Decode { .. })));
    }
}
