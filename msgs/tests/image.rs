//! Pixel conversion: each encoding, row padding, byte order, and every error.

use sssmnet_msgs::image::{to_mono_f32, to_rgb_f32, ImageError, MonoF32, RgbF32};
use sssmnet_msgs::sensor_msgs::Image;
use sssmnet_msgs::std_msgs::Header;

/// A `width`x`height` image whose rows are `pixels` row slices followed by `pad` zero bytes.
fn image(encoding: &str, width: u32, rows: &[&[u8]], pad: usize, big_endian: bool) -> Image {
    let row_len = rows.first().map_or(0, |r| r.len());
    let mut data = Vec::new();
    for row in rows {
        data.extend_from_slice(row);
        data.extend(std::iter::repeat_n(0xee, pad));
    }
    Image {
        header: Header::default(),
        height: rows.len() as u32,
        width,
        encoding: encoding.into(),
        is_bigendian: u8::from(big_endian),
        step: (row_len + pad) as u32,
        data,
    }
}

fn rgb(img: &Image) -> Vec<f32> {
    let out = to_rgb_f32(img).unwrap();
    assert_eq!((out.width, out.height), (img.width, img.height));
    assert_eq!(out.data.len(), img.width as usize * img.height as usize * 3);
    out.data
}

fn mono(img: &Image) -> Vec<f32> {
    let out = to_mono_f32(img).unwrap();
    assert_eq!((out.width, out.height), (img.width, img.height));
    out.data
}

/// How the conversion scales an 8-bit sample (division, so results compare exactly).
fn n(v: u8) -> f32 {
    f32::from(v) / 255.0
}

#[test]
fn rgb8_and_bgr8_with_row_padding() {
    let rows: [&[u8]; 2] = [&[255, 0, 51, 0, 255, 0], &[1, 2, 3, 4, 5, 6]];
    let expected = [n(255), 0.0, n(51), 0.0, 1.0, 0.0, n(1), n(2), n(3), n(4), n(5), n(6)];
    assert_eq!(rgb(&image("rgb8", 2, &rows, 0, false)), expected);
    assert_eq!(rgb(&image("rgb8", 2, &rows, 5, false)), expected, "padding ignored");

    let bgr_rows: [&[u8]; 2] = [&[51, 0, 255, 0, 255, 0], &[3, 2, 1, 6, 5, 4]];
    assert_eq!(rgb(&image("bgr8", 2, &bgr_rows, 2, false)), expected);
}

#[test]
fn alpha_is_dropped() {
    let rgba: [&[u8]; 1] = [&[10, 20, 30, 40, 50, 60, 70, 80]];
    let expected = [n(10), n(20), n(30), n(50), n(60), n(70)];
    assert_eq!(rgb(&image("rgba8", 2, &rgba, 4, false)), expected);
    let bgra: [&[u8]; 1] = [&[30, 20, 10, 40, 70, 60, 50, 80]];
    assert_eq!(rgb(&image("bgra8", 2, &bgra, 0, false)), expected);
}

#[test]
fn mono8_replicates_and_keeps_raw_values() {
    let rows: [&[u8]; 2] = [&[0, 255, 17], &[1, 2, 3]];
    let img = image("mono8", 3, &rows, 1, false);
    let out = rgb(&img);
    assert_eq!(&out[..9], &[0.0, 0.0, 0.0, 1.0, 1.0, 1.0, n(17), n(17), n(17)]);
    assert_eq!(mono(&img), [0.0, 255.0, 17.0, 1.0, 2.0, 3.0]);
}

#[test]
fn mono16_honours_byte_order() {
    let le: [&[u8]; 1] = [&[0x34, 0x12, 0xff, 0xff]];
    let be: [&[u8]; 1] = [&[0x12, 0x34, 0xff, 0xff]];
    for img in [image("mono16", 2, &le, 2, false), image("mono16", 2, &be, 0, true)] {
        assert_eq!(mono(&img), [4660.0, 65535.0]);
        let out = rgb(&img);
        assert_eq!(out[0], 4660.0 / 65535.0);
        assert_eq!(&out[3..], &[1.0, 1.0, 1.0]);
    }
}

#[test]
fn float32_honours_byte_order_and_keeps_values() {
    let vals = [1.5f32, -0.25, 190.0625];
    let le: Vec<u8> = vals.iter().flat_map(|v| v.to_le_bytes()).collect();
    let be: Vec<u8> = vals.iter().flat_map(|v| v.to_be_bytes()).collect();
    assert_eq!(mono(&image("32FC1", 3, &[&le], 4, false)), vals);
    assert_eq!(mono(&image("32FC1", 3, &[&be], 0, true)), vals);
    assert_eq!(rgb(&image("32FC1", 3, &[&be], 0, true))[3..6], [-0.25; 3]);
}

#[test]
fn constructors_round_trip() {
    let header = Header::default();
    let disp = [0.0f32, 1.25, -3.5, 100.0, 7.0, 8.5];
    let img = Image::from_mono_f32(header.clone(), 3, 2, &disp).unwrap();
    assert_eq!((img.encoding.as_str(), img.step, img.is_bigendian, img.data.len()), ("32FC1", 12, 0, 24));
    assert_eq!(img.data[4..8], 1.25f32.to_le_bytes());
    assert_eq!(to_mono_f32(&img).unwrap(), MonoF32 { width: 3, height: 2, data: disp.to_vec() });

    let px = [255u8, 0, 0, 0, 255, 0];
    let img = Image::from_rgb8(header, 1, 2, &px).unwrap();
    assert_eq!((img.encoding.as_str(), img.step, img.data.as_slice()), ("rgb8", 3, &px[..]));
    assert_eq!(to_rgb_f32(&img).unwrap(), RgbF32 { width: 1, height: 2, data: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0] });
}

#[test]
fn errors_name_the_values() {
    let row: [&[u8]; 1] = [&[1, 2, 3]];
    let mut img = image("yuv422", 1, &row, 0, false);
    assert_eq!(
        to_rgb_f32(&img),
        Err(ImageError::UnsupportedEncoding {
            encoding: "yuv422".into(),
            supported: "rgb8, bgr8, rgba8, bgra8, mono8, mono16, 32FC1"
        })
    );
    img.encoding = "rgb8".into();
    assert_eq!(
        to_mono_f32(&img),
        Err(ImageError::UnsupportedEncoding { encoding: "rgb8".into(), supported: "mono8, mono16, 32FC1" })
    );

    let empty = Image { encoding: "mono8".into(), width: 4, height: 0, step: 4, ..Image::default() };
    assert_eq!(to_mono_f32(&empty), Err(ImageError::ZeroSize { width: 4, height: 0 }));

    let short = Image { width: 3, step: 11, ..image("rgba8", 3, &[&[0; 12]], 0, false) };
    assert_eq!(to_rgb_f32(&short), Err(ImageError::StepTooShort { step: 11, width: 3, bytes_per_pixel: 4 }));

    let truncated = Image { height: 3, ..image("mono16", 2, &[&[0; 4], &[0; 4]], 1, false) };
    assert_eq!(to_mono_f32(&truncated), Err(ImageError::DataLength { expected: 15, actual: 10, height: 3, step: 5 }));

    assert_eq!(
        Image::from_mono_f32(Header::default(), 2, 2, &[0.0; 3]),
        Err(ImageError::PixelCount { expected: 4, actual: 3, width: 2, height: 2, channels: 1 })
    );
    assert_eq!(Image::from_rgb8(Header::default(), 0, 2, &[]), Err(ImageError::ZeroSize { width: 0, height: 2 }));
    let wide = u32::MAX / 2;
    assert!(matches!(Image::from_rgb8(Header::default(), wide, 1, &[]), Err(ImageError::PixelCount { .. })));
}

#[test]
fn huge_claimed_sizes_fail_cleanly() {
    let img = Image {
        encoding: "32FC1".into(),
        width: u32::MAX,
        height: u32::MAX,
        step: u32::MAX,
        data: vec![0; 16],
        ..Image::default()
    };
    assert!(matches!(to_mono_f32(&img), Err(ImageError::StepTooShort { .. })));
    let img = Image { width: 1, step: u32::MAX, ..img };
    assert!(matches!(to_mono_f32(&img), Err(ImageError::DataLength { actual: 16, .. })));
}
