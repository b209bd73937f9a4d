//! Checks an incoming image before it enters the synchronizer, so that undecodable or unusable
//! images are counted with a reason instead of failing later in the backend.

use sssmnet_msgs::image::encodings;
use sssmnet_msgs::sensor_msgs::Image;

use crate::sync::DropReason;

/// Bytes per pixel of the input encodings the backend converts (`sssmnet_msgs::image`).
fn bytes_per_pixel(encoding: &str) -> Option<usize> {
    match encoding {
        encodings::MONO8 => Some(1),
        encodings::MONO16 => Some(2),
        encodings::RGB8 | encodings::BGR8 => Some(3),
        encodings::RGBA8 | encodings::BGRA8 | encodings::TYPE_32FC1 => Some(4),
        _ => None,
    }
}

/// `Ok` if the image can be converted; otherwise the drop reason and a message for the log.
pub fn check_image(image: &Image) -> Result<(), (DropReason, String)> {
    let bpp = bytes_per_pixel(&image.encoding).ok_or_else(|| {
        (
            DropReason::UnsupportedEncoding,
            format!(
                "image encoding `{}` is not supported (use mono8, mono16, rgb8, bgr8, rgba8, bgra8)",
                image.encoding
            ),
        )
    })?;
    let bad = |m: String| Err((DropReason::Decode, m));
    if image.width == 0 || image.height == 0 {
        return bad(format!("image is empty ({}x{})", image.width, image.height));
    }
    let row = image.width as u64 * bpp as u64;
    if u64::from(image.step) < row {
        return bad(format!("image step {} is shorter than a row ({} bytes)", image.step, row));
    }
    let need = u64::from(image.step) * u64::from(image.height);
    if (image.data.len() as u64) < need {
        return bad(format!(
            "image data is {} bytes, step {} x height {} needs {}",
            image.data.len(),
            image.step,
            image.height,
            need
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn img(encoding: &str, w: u32, h: u32, step: u32, len: usize) -> Image {
        Image { width: w, height: h, step, encoding: encoding.into(), data: vec![0; len], ..Default::default() }
    }

    #[test]
    fn accepts_and_refuses() {
        assert!(check_image(&img("rgb8", 4, 2, 12, 24)).is_ok());
        assert!(check_image(&img("mono8", 4, 2, 8, 16)).is_ok(), "row padding is fine");
        assert_eq!(check_image(&img("yuv422", 4, 2, 8, 16)).unwrap_err().0, DropReason::UnsupportedEncoding);
        assert_eq!(check_image(&img("rgb8", 4, 2, 11, 24)).unwrap_err().0, DropReason::Decode);
        assert_eq!(check_image(&img("rgb8", 4, 2, 12, 23)).unwrap_err().0, DropReason::Decode);
        assert_eq!(check_image(&img("rgb8", 0, 2, 12, 23)).unwrap_err().0, DropReason::Decode);
    }
}
