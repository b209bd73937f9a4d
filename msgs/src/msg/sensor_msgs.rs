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

/// `sensor_msgs/msg/CompressedImage`: what image_transport's `compressed` plugin publishes on
/// `<image topic>/compressed`. `format` is e.g. `rgb8; jpeg compressed bgr8` (the original
/// encoding, then the codec and the encoding the codec was fed); `data` is the JPEG or PNG file.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct CompressedImage {
    pub header: Header,
    pub format: String,
    #[serde(with = "super::octets")]
    pub data: Vec<u8>,
}

impl CdrCodec for CompressedImage {
    fn write_cdr(&self, w: &mut CdrWriter) {
        self.header.write_cdr(w);
        w.write_string(&self.format);
        w.write_octets(&self.data);
    }

    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Self {
            header: Header::read_cdr(r)?,
            format: r.read_string("CompressedImage.format")?,
            data: r.read_octets("CompressedImage.data")?,
        })
    }
}

impl RosMessage for CompressedImage {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/CompressedImage";
    const DDS_TYPE_NAME: &'static str = "sensor_msgs::msg::dds_::CompressedImage_";
    const TYPE_HASH: Option<&'static str> =
        Some("RIHS01_15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a");

    fn definition() -> String {
        definitions::COMPRESSED_IMAGE.full_text()
    }
}

/// `sensor_msgs/msg/PointField`: one field of a [`PointCloud2`] point.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct PointField {
    pub name: String,
    /// Byte offset of the field in a point.
    pub offset: u32,
    /// One of the `PointField::*` datatype constants.
    pub datatype: u8,
    /// Number of elements (1 for a scalar).
    pub count: u32,
}

impl PointField {
    pub const INT8: u8 = 1;
    pub const UINT8: u8 = 2;
    pub const INT16: u8 = 3;
    pub const UINT16: u8 = 4;
    pub const INT32: u8 = 5;
    pub const UINT32: u8 = 6;
    pub const FLOAT32: u8 = 7;
    pub const FLOAT64: u8 = 8;
}

/// Smallest CDR size of a `PointField` (empty name: 4 + 1, then offset, datatype, count).
const POINT_FIELD_MIN_SIZE: usize = 13;

impl CdrCodec for PointField {
    fn write_cdr(&self, w: &mut CdrWriter) {
        w.write_string(&self.name);
        w.write_u32(self.offset);
        w.write_u8(self.datatype);
        w.write_u32(self.count);
    }

    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Self {
            name: r.read_string("PointField.name")?,
            offset: r.read_u32()?,
            datatype: r.read_u8()?,
            count: r.read_u32()?,
        })
    }
}

impl RosMessage for PointField {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/PointField";
    const DDS_TYPE_NAME: &'static str = "sensor_msgs::msg::dds_::PointField_";
    const TYPE_HASH: Option<&'static str> =
        Some("RIHS01_5c6a4750728c2bcfbbf7037225b20b02d4429634732146b742dee1726637ef01");

    fn definition() -> String {
        definitions::POINT_FIELD.full_text()
    }
}

/// `sensor_msgs/msg/PointCloud2`: `height` rows of `width` points (`height > 1`: organised, one
/// point per pixel), each `point_step` bytes laid out as `fields` says; rows are `row_step` bytes.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PointCloud2 {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub fields: Vec<PointField>,
    pub is_bigendian: bool,
    pub point_step: u32,
    pub row_step: u32,
    #[serde(with = "super::octets")]
    pub data: Vec<u8>,
    /// True when no point is invalid (NaN).
    pub is_dense: bool,
}

impl CdrCodec for PointCloud2 {
    fn write_cdr(&self, w: &mut CdrWriter) {
        self.header.write_cdr(w);
        w.write_u32(self.height);
        w.write_u32(self.width);
        w.write_seq(&self.fields);
        w.write_bool(self.is_bigendian);
        w.write_u32(self.point_step);
        w.write_u32(self.row_step);
        w.write_octets(&self.data);
        w.write_bool(self.is_dense);
    }

    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Self {
            header: Header::read_cdr(r)?,
            height: r.read_u32()?,
            width: r.read_u32()?,
            fields: r.read_seq("PointCloud2.fields", POINT_FIELD_MIN_SIZE)?,
            is_bigendian: r.read_bool("PointCloud2.is_bigendian")?,
            point_step: r.read_u32()?,
            row_step: r.read_u32()?,
            data: r.read_octets("PointCloud2.data")?,
            is_dense: r.read_bool("PointCloud2.is_dense")?,
        })
    }
}

impl RosMessage for PointCloud2 {
    const TYPE_NAME: &'static str = "sensor_msgs/msg/PointCloud2";
    const DDS_TYPE_NAME: &'static str = "sensor_msgs::msg::dds_::PointCloud2_";
    const TYPE_HASH: Option<&'static str> =
        Some("RIHS01_9198cabf7da3796ae6fe19c4cb3bdd3525492988c70522628af5daa124bae2b5");

    fn definition() -> String {
        definitions::POINT_CLOUD2.full_text()
    }

    fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::with_capacity(self.data.len() + self.header.frame_id.len() + 256);
        self.write_cdr(&mut w);
        w.into_bytes()
    }
}
