//! `sensor_msgs`: camera images and calibration.

use serde::{Deserialize, Serialize};

use super::std_msgs::Header;
use super::RosMessage;
use crate::cdr::{CdrCodec, CdrError, CdrReader, CdrWriter};
use crate::definitions;

/// `sensor_msgs/msg/RegionOfInterest`: a sub-window of an image, in full-resolution pixels.
/// All zeros means the full image.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct RegionOfInterest {
    pub x_offset: u32,
    pub y_offset: u32,
    pub height: u32,
    pub width: u32,
    /// Whether the window is meant to be rectified (set when it was chosen in rectified space).
    pub do_rectify: bool,
}

impl CdrCodec for RegionOfInterest {
    fn write_cdr(&self, w: &mut CdrWriter) {
        w.write_u32(self.x_offset);
        w.write_u32(self.y_offset);
        w.write_u32(self.height);
        w.write_u32(self.width);
        w.write_bool(self.do_rectify);
    }

    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Self {
            x_offset: r.read_u32()?,
            y_offset: r.read_u32()?,
            height: r.read_u32()?,
            width: r.read_u32()?,
            do_rectify: r.read_bool("RegionOfInterest.do_rectify")?,
        })
    }
}

impl RosMessage for RegionOfInterest {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/RegionOfInterest";
    const DDS_TYPE_NAME: &'static str = "sensor_msgs::msg::dds_::RegionOfInterest_";
    const TYPE_HASH: Option<&'static str> =
        Some("RIHS01_ad16bcba5f9131dcdba6fbded19f726f5440e3c513b4fb586dd3027eeed8abb1");

    fn definition() -> String {
        definitions::REGION_OF_INTEREST.full_text()
    }
}

/// `sensor_msgs/msg/Image`: an uncompressed image, `(0, 0)` at the top-left. Row `y` starts at
/// byte `y * step`; `step` may exceed `width * bytes_per_pixel` (row padding). Pixel layout is
/// named by `encoding` (see [`crate::image`] for the ones this crate converts).
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Image {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub encoding: String,
    /// Non-zero when multi-byte channels are stored big-endian.
    pub is_bigendian: u8,
    /// Row length in bytes.
    pub step: u32,
    #[serde(with = "super::octets")]
    pub data: Vec<u8>,
}

impl CdrCodec for Image {
    fn write_cdr(&self, w: &mut CdrWriter) {
        self.header.write_cdr(w);
        w.write_u32(self.height);
        w.write_u32(self.width);
        w.write_string(&self.encoding);
        w.write_u8(self.is_bigendian);
        w.write_u32(self.step);
        w.write_octets(&self.data);
    }

    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Self {
            header: Header::read_cdr(r)?,
            height: r.read_u32()?,
            width: r.read_u32()?,
            encoding: r.read_string("Image.encoding")?,
            is_bigendian: r.read_u8()?,
            step: r.read_u32()?,
            data: r.read_octets("Image.data")?,
        })
    }
}

impl RosMessage for Image {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/Image";
    const DDS_TYPE_NAME: &'static str = "sensor_msgs::msg::dds_::Image_";
    const TYPE_HASH: Option<&'static str> =
        Some("RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47");

    fn definition() -> String {
        definitions::IMAGE.full_text()
    }

    fn encode(&self) -> Vec<u8> {
        // Header, scalars and encoding string are well under 256 bytes; reserve once.
        let mut w = CdrWriter::with_capacity(self.data.len() + self.header.frame_id.len() + 256);
        self.write_cdr(&mut w);
        w.into_bytes()
    }
}

/// `sensor_msgs/msg/CameraInfo`: calibration of one camera. Matrices are row-major:
/// `k` (3x3 intrinsics of the raw image), `r` (3x3 rectifying rotation), `p` (3x4 projection of
/// the rectified image: `[fx' 0 cx' Tx; 0 fy' cy' Ty; 0 0 1 0]`, with `Tx = -fx' * baseline` on
/// the right camera of a stereo pair). `k[0] == 0` means uncalibrated.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct CameraInfo {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    /// e.g. `plumb_bob`, `rational_polynomial`, `equidistant`.
    pub distortion_model: String,
    pub d: Vec<f64>,
    pub k: [f64; 9],
    pub r: [f64; 9],
    pub p: [f64; 12],
    pub binning_x: u32,
    pub binning_y: u32,
    pub roi: RegionOfInterest,
}

impl CdrCodec for CameraInfo {
    fn write_cdr(&self, w: &mut CdrWriter) {
        self.header.write_cdr(w);
        w.write_u32(self.height);
        w.write_u32(self.width);
        w.write_string(&self.distortion_model);
        w.write_f64_seq(&self.d);
        w.write_f64_array(&self.k);
        w.write_f64_array(&self.r);
        w.write_f64_array(&self.p);
        w.write_u32(self.binning_x);
        w.write_u32(self.binning_y);
        self.roi.write_cdr(w);
    }

    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Self {
            header: Header::read_cdr(r)?,
            height: r.read_u32()?,
            width: r.read_u32()?,
            distortion_model: r.read_string("CameraInfo.distortion_model")?,
            d: r.read_f64_seq("CameraInfo.d")?,
            k: r.read_f64_array()?,
            r: r.read_f64_array()?,
            p: r.read_f64_array()?,
            binning_x: r.read_u32()?,
            binning_y: r.read_u32()?,
            roi: RegionOfInterest::read_cdr(r)?,
        })
    }
}

impl RosMessage for CameraInfo {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/CameraInfo";
    const DDS_TYPE_NAME: &'static str = "sensor_msgs::msg::dds_::CameraInfo_";
    const TYPE_HASH: Option<&'static str> =
        Some("RIHS01_b3dfd68ff46c9d56c80fd3bd4ed22c7a4ddce8c8348f2f59c299e73118e7e275");

    fn definition() -> String {
        definitions::CAMERA_INFO.full_text()
    }
}
