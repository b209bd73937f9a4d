//! The `ros2msg` texts have the exact shape rosbag2's `LocalMessageDefinitionSource` writes:
//! top-level text, then per dependency (depth-first, each once, in sorted name order)
//! `"\n"`, 80 `=`, `"\nMSG: pkg/Type\n"`, its text. Independent parsing is checked in
//! `rosbags_oracle.rs`.

use std::collections::BTreeSet;

use sssmnet_msgs::definitions::{self, MsgDef, SEPARATOR};
use sssmnet_msgs::sensor_msgs::CameraInfo;
use sssmnet_msgs::stereo_msgs::DisparityImage;
use sssmnet_msgs::RosMessage;

const PRIMITIVES: [&str; 14] = [
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64",
    "uint64", "string",
];

/// rosbag2's `parse_msg_dependencies`: the first word of each line (array suffix dropped) that is
/// not a primitive, qualified with the package when it has no `/`.
fn parsed_dependencies(def: &MsgDef) -> BTreeSet<String> {
    let package = def.name.split('/').next().unwrap();
    def.text
        .lines()
        .filter_map(|line| line.split_whitespace().next())
        .filter(|word| !word.starts_with('#'))
        .map(|word| word.split('[').next().unwrap())
        .filter(|ty| !PRIMITIVES.contains(ty))
        .map(|ty| if ty.contains('/') { ty.to_owned() } else { format!("{package}/{ty}") })
        .collect()
}

#[test]
fn declared_dependencies_are_the_parsed_ones_in_rosbag2_order() {
    for def in definitions::ALL {
        let declared: Vec<&str> = def.dependencies.iter().map(|d| d.name).collect();
        let parsed: Vec<String> = parsed_dependencies(def).into_iter().collect();
        assert_eq!(declared, parsed, "{}", def.name);
        assert!(def.text.ends_with('\n') && !def.text.contains("\n\n"), "{}: text shape", def.name);
    }
}

#[test]
fn separator_is_80_equals() {
    assert_eq!(SEPARATOR.len(), 80);
    assert!(SEPARATOR.bytes().all(|b| b == b'='));
}

#[test]
fn camera_info_full_text() {
    let sep = "=".repeat(80);
    let expected = format!(
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\n\
         float64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\n\
         uint32 binning_y\nRegionOfInterest roi\n\
         \n{sep}\nMSG: sensor_msgs/RegionOfInterest\n\
         uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n\
         \n{sep}\nMSG: std_msgs/Header\n\
         builtin_interfaces/Time stamp\nstring frame_id\n\
         \n{sep}\nMSG: builtin_interfaces/Time\n\
         int32 sec\nuint32 nanosec\n"
    );
    assert_eq!(CameraInfo::definition(), expected);
}

#[test]
fn shared_dependencies_appear_once_depth_first() {
    let text = DisparityImage::definition();
    let sections: Vec<&str> = text.lines().filter_map(|l| l.strip_prefix("MSG: ")).collect();
    // sensor_msgs/Image < sensor_msgs/RegionOfInterest < std_msgs/Header; Header (and Time) are
    // first reached through Image.
    assert_eq!(
        sections,
        ["sensor_msgs/Image", "std_msgs/Header", "builtin_interfaces/Time", "sensor_msgs/RegionOfInterest"]
    );
    assert_eq!(text.matches(SEPARATOR).count(), 4);
    assert!(text.starts_with("std_msgs/Header header\nsensor_msgs/Image image\n"));
}
