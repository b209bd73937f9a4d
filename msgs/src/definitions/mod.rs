//! `.msg` definitions and their `ros2msg` concatenation, the schema text rosbag2 writes into MCAP
//! (and Foxglove / `mcap_ros2` / rosbags read back to decode without the ROS packages).
//!
//! The `.msg` files next to this module carry the field and constant lines of the official
//! definitions (common_interfaces / rcl_interfaces) with the comments stripped; type names are
//! spelled as in the official files (`RegionOfInterest roi` in CameraInfo is package-relative).
//!
//! [`MsgDef::full_text`] reproduces rosbag2's `LocalMessageDefinitionSource::get_full_text`: the
//! top-level text, then depth-first for each dependency not yet emitted, in the sorted order of
//! rosbag2's `std::set` of dependency names: `"\n"`, 80 `=`, `"\nMSG: pkg/Type\n"`, its text.

/// The delimiter line rosbag2 puts before each dependency's definition.
pub const SEPARATOR: &str = "================================================================================";

/// One message type's definition and the types its fields name.
#[derive(Debug)]
pub struct MsgDef {
    /// `pkg/Type`, as rosbag2 writes it after `MSG: `.
    pub name: &'static str,
    /// The `.msg` text (field and constant lines, each ending in `\n`).
    pub text: &'static str,
    /// Field types that are messages, sorted by name as rosbag2's `std::set` orders them.
    pub dependencies: &'static [&'static MsgDef],
}

impl MsgDef {
    /// The complete `ros2msg` definition: this type, then every transitive dependency once.
    pub fn full_text(&self) -> String {
        let mut out = String::new();
        let mut seen = Vec::new();
        self.append(&mut out, &mut seen);
        out
    }

    fn append(&self, out: &mut String, seen: &mut Vec<&'static str>) {
        out.push_str(self.text);
        for dep in self.dependencies {
            if !seen.contains(&dep.name) {
                seen.push(dep.name);
                out.push('\n');
                out.push_str(SEPARATOR);
                out.push_str("\nMSG: ");
                out.push_str(dep.name);
                out.push('\n');
                dep.append(out, seen);
            }
        }
    }
}

macro_rules! msg_def {
    ($static:ident, $pkg:literal, $ty:literal, [$($dep:ident),*]) => {
        #[doc = concat!("`", $pkg, "/", $ty, "`")]
        pub static $static: MsgDef = MsgDef {
            name: concat!($pkg, "/", $ty),
            text: include_str!(concat!($pkg, "/", $ty, ".msg")),
            dependencies: &[$(&$dep),*],
        };
    };
}

msg_def!(TIME, "builtin_interfaces", "Time", []);
msg_def!(HEADER, "std_msgs", "Header", [TIME]);
msg_def!(REGION_OF_INTEREST, "sensor_msgs", "RegionOfInterest", []);
msg_def!(IMAGE, "sensor_msgs", "Image", [HEADER]);
msg_def!(CAMERA_INFO, "sensor_msgs", "CameraInfo", [REGION_OF_INTEREST, HEADER]);
msg_def!(COMPRESSED_IMAGE, "sensor_msgs", "CompressedImage", [HEADER]);
msg_def!(POINT_FIELD, "sensor_msgs", "PointField", []);
msg_def!(POINT_CLOUD2, "sensor_msgs", "PointCloud2", [POINT_FIELD, HEADER]);
msg_def!(DISPARITY_IMAGE, "stereo_msgs", "DisparityImage", [IMAGE, REGION_OF_INTEREST, HEADER]);
msg_def!(KEY_VALUE, "diagnostic_msgs", "KeyValue", []);
msg_def!(DIAGNOSTIC_STATUS, "diagnostic_msgs", "DiagnosticStatus", [KEY_VALUE]);
msg_def!(DIAGNOSTIC_ARRAY, "diagnostic_msgs", "DiagnosticArray", [DIAGNOSTIC_STATUS, HEADER]);
msg_def!(CLOCK, "rosgraph_msgs", "Clock", [TIME]);

/// Every definition above, for tests and tools that walk them.
pub static ALL: &[&MsgDef] = &[
    &TIME,
    &HEADER,
    &REGION_OF_INTEREST,
    &IMAGE,
    &CAMERA_INFO,
    &COMPRESSED_IMAGE,
    &POINT_FIELD,
    &POINT_CLOUD2,
    &DISPARITY_IMAGE,
    &KEY_VALUE,
    &DIAGNOSTIC_STATUS,
    &DIAGNOSTIC_ARRAY,
    &CLOCK,
];
