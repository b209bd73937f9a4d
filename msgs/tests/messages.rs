//! Names, constants and the `Time` arithmetic of the message types.

use sssmnet_msgs::builtin_interfaces::Time;
use sssmnet_msgs::diagnostic_msgs::{DiagnosticArray, DiagnosticStatus, KeyValue};
use sssmnet_msgs::rosgraph_msgs::Clock;
use sssmnet_msgs::sensor_msgs::{CameraInfo, Image, RegionOfInterest};
use sssmnet_msgs::std_msgs::Header;
use sssmnet_msgs::stereo_msgs::DisparityImage;
use sssmnet_msgs::RosMessage;

fn names<T: RosMessage>() -> (&'static str, &'static str) {
    (T::TYPE_NAME, T::DDS_TYPE_NAME)
}

#[test]
fn ros_and_dds_type_names() {
    assert_eq!(names::<Time>(), ("builtin_interfaces/msg/Time", "builtin_interfaces::msg::dds_::Time_"));
    assert_eq!(names::<Header>(), ("std_msgs/msg/Header", "std_msgs::msg::dds_::Header_"));
    assert_eq!(
        names::<RegionOfInterest>(),
        ("sensor_msgs/msg/RegionOfInterest", "sensor_msgs::msg::dds_::RegionOfInterest_")
    );
    assert_eq!(names::<Image>(), ("sensor_msgs/msg/Image", "sensor_msgs::msg::dds_::Image_"));
    assert_eq!(names::<CameraInfo>(), ("sensor_msgs/msg/CameraInfo", "sensor_msgs::msg::dds_::CameraInfo_"));
    assert_eq!(
        names::<DisparityImage>(),
        ("stereo_msgs/msg/DisparityImage", "stereo_msgs::msg::dds_::DisparityImage_")
    );
    assert_eq!(names::<KeyValue>(), ("diagnostic_msgs/msg/KeyValue", "diagnostic_msgs::msg::dds_::KeyValue_"));
    assert_eq!(
        names::<DiagnosticStatus>(),
        ("diagnostic_msgs/msg/DiagnosticStatus", "diagnostic_msgs::msg::dds_::DiagnosticStatus_")
    );
    assert_eq!(
        names::<DiagnosticArray>(),
        ("diagnostic_msgs/msg/DiagnosticArray", "diagnostic_msgs::msg::dds_::DiagnosticArray_")
    );
    assert_eq!(names::<Clock>(), ("rosgraph_msgs/msg/Clock", "rosgraph_msgs::msg::dds_::Clock_"));
}

#[test]
fn diagnostic_levels() {
    assert_eq!(
        [DiagnosticStatus::OK, DiagnosticStatus::WARN, DiagnosticStatus::ERROR, DiagnosticStatus::STALE],
        [0, 1, 2, 3]
    );
}

#[test]
fn time_from_and_to_nanos() {
    assert_eq!(Time::from_nanos(0), Time { sec: 0, nanosec: 0 });
    assert_eq!(Time::from_nanos(1_500_000_001), Time { sec: 1, nanosec: 500_000_001 });
    assert_eq!(Time::from_nanos(-1), Time { sec: -1, nanosec: 999_999_999 });
    assert_eq!(Time::from_nanos(-1_000_000_000), Time { sec: -1, nanosec: 0 });
    for n in [0, 1, -1, 1_714_000_000_123_456_789, -20_000_000_005, i64::from(i32::MAX) * 1_000_000_000] {
        assert_eq!(Time::from_nanos(n).as_nanos(), n, "{n}");
    }
}

#[test]
fn time_out_of_i32_seconds_saturates() {
    assert_eq!(Time::from_nanos(i64::MAX), Time { sec: i32::MAX, nanosec: 999_999_999 });
    assert_eq!(Time::from_nanos(i64::MIN), Time { sec: i32::MIN, nanosec: 0 });
    // Malformed nanosec beyond 1e9 still sums without overflow.
    assert_eq!(Time { sec: i32::MAX, nanosec: u32::MAX }.as_nanos(), 2_147_483_647_000_000_000 + 4_294_967_295);
}

#[test]
fn time_orders_chronologically() {
    assert!(Time { sec: -1, nanosec: 999_999_999 } < Time { sec: 0, nanosec: 0 });
    assert!(Time { sec: 1, nanosec: 0 } > Time { sec: 0, nanosec: 999_999_999 });
}
