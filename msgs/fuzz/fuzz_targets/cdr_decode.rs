//! CDR decoding of every message type on arbitrary bytes: no panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sssmnet_msgs::builtin_interfaces::Time;
use sssmnet_msgs::diagnostic_msgs::{DiagnosticArray, DiagnosticStatus, KeyValue};
use sssmnet_msgs::rosgraph_msgs::Clock;
use sssmnet_msgs::sensor_msgs::{CameraInfo, CompressedImage, Image, PointCloud2, PointField, RegionOfInterest};
use sssmnet_msgs::std_msgs::Header;
use sssmnet_msgs::stereo_msgs::DisparityImage;
use sssmnet_msgs::RosMessage;

fuzz_target!(|data: &[u8]| {
    let _ = Time::decode(data);
    let _ = Header::decode(data);
    let _ = RegionOfInterest::decode(data);
    let _ = Image::decode(data);
    let _ = CameraInfo::decode(data);
    let _ = DisparityImage::decode(data);
    let _ = KeyValue::decode(data);
    let _ = DiagnosticStatus::decode(data);
    let _ = DiagnosticArray::decode(data);
    let _ = Clock::decode(data);
    let _ = CompressedImage::decode(data);
    let _ = PointField::decode(data);
    let _ = PointCloud2::decode(data);
});
