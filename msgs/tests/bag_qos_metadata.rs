//! QoS profiles and metadata.yaml in the forms rosbag2 writes them (v8 strings with integer enums,
//! v9 lists with names), and the v9 form this crate writes.

use sssmnet_msgs::bag::{BagMetadata, Durability, History, Liveliness, QosDuration, QosProfile, Reliability};

/// What `ros2 bag record` (Jazzy) writes for a sensor topic: history/depth are not discoverable,
/// so they come out as unknown/0.
const V9_YAML: &str = r#"
rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 2500000000
  starting_time:
    nanoseconds_since_epoch: 1700000000000000000
  message_count: 3
  topics_with_message_count:
    - topic_metadata:
        name: /left/image_raw
        type: sensor_msgs/msg/Image
        serialization_format: cdr
        offered_qos_profiles:
          - history: unknown
            depth: 0
            reliability: best_effort
            durability: volatile
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
        type_description_hash: RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47
      message_count: 3
  compression_format: ""
  compression_mode: ""
  relative_file_paths:
    - rec_0.mcap
  files:
    - path: rec_0.mcap
      starting_time:
        nanoseconds_since_epoch: 1700000000000000000
      duration:
        nanoseconds: 2500000000
      message_count: 3
  custom_data: ~
  ros_distro: jazzy
"#;

/// Humble-era (v8) metadata: QoS as a string with integer enums, Foxy's Fast DDS "infinity".
const V8_YAML: &str = r#"
rosbag2_bagfile_information:
  version: 8
  storage_identifier: mcap
  duration:
    nanoseconds: 0
  starting_time:
    nanoseconds_since_epoch: 0
  message_count: 0
  topics_with_message_count:
    - topic_metadata:
        name: /tf_static
        type: tf2_msgs/msg/TFMessage
        serialization_format: cdr
        offered_qos_profiles: "- history: 3\n  depth: 0\n  reliability: 1\n  durability: 1\n  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: 1\n  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions: false"
        type_description_hash: ""
      message_count: 0
  compression_format: ""
  compression_mode: ""
  relative_file_paths:
    - old_0.mcap
  files: []
  custom_data:
    note: hello
  ros_distro: humble
"#;

#[test]
fn v9_metadata_with_qos_lists() {
    let md = BagMetadata::from_yaml(V9_YAML).unwrap();
    assert_eq!(md.version, 9);
    assert_eq!(md.storage_identifier, "mcap");
    assert_eq!(md.duration_ns, 2_500_000_000);
    assert_eq!(md.starting_time_ns, 1_700_000_000_000_000_000);
    assert_eq!(md.relative_file_paths, ["rec_0.mcap"]);
    assert_eq!(md.files[0].message_count, 3);
    assert!(md.custom_data.is_empty());
    assert_eq!(md.ros_distro, "jazzy");
    let topic = &md.topics[0];
    assert_eq!(topic.type_name, "sensor_msgs/msg/Image");
    assert!(topic.type_description_hash.starts_with("RIHS01_"));
    assert_eq!(
        topic.offered_qos_profiles,
        [QosProfile {
            history: History::Unknown,
            depth: 0,
            reliability: Reliability::BestEffort,
            durability: Durability::Volatile,
            deadline: QosDuration::INFINITE,
            lifespan: QosDuration::INFINITE,
            liveliness: Liveliness::Automatic,
            liveliness_lease_duration: QosDuration::INFINITE,
            avoid_ros_namespace_conventions: false,
        }]
    );
}

#[test]
fn v8_metadata_with_qos_strings_and_integer_enums() {
    let md = BagMetadata::from_yaml(V8_YAML).unwrap();
    assert_eq!(md.version, 8);
    assert_eq!(md.custom_data["note"], "hello");
    let qos = &md.topics[0].offered_qos_profiles;
    assert_eq!(qos.len(), 1);
    assert_eq!(qos[0].history, History::Unknown);
    assert_eq!(qos[0].reliability, Reliability::Reliable);
    assert_eq!(qos[0].durability, Durability::TransientLocal);
    assert_eq!(qos[0].liveliness, Liveliness::Automatic);
    // Foxy's spelling of "infinite" is normalised, as rosbag2 does on read.
    assert_eq!(qos[0].deadline, QosDuration::INFINITE);
}

#[test]
fn metadata_round_trips_through_the_v9_form() {
    let mut md = BagMetadata::from_yaml(V8_YAML).unwrap();
    md.version = 9;
    let text = md.to_yaml();
    assert!(text.starts_with("rosbag2_bagfile_information:\n  version: 9\n"), "{text}");
    // v9: the profiles are a list with enum names, not a string.
    assert!(text.contains("offered_qos_profiles:\n      - history: unknown\n"), "{text}");
    assert_eq!(BagMetadata::from_yaml(&text).unwrap(), md);
    // The embedded form has no root key and parses the same.
    let inner = md.to_serialized_metadata();
    assert!(inner.starts_with("version: 9\n"), "{inner}");
    assert_eq!(BagMetadata::from_yaml(&inner).unwrap(), md);
}

#[test]
fn channel_qos_strings_in_both_spellings() {
    let names = QosProfile::list_to_yaml(&[QosProfile::sensor_data(), QosProfile::reliable(7)]);
    assert!(names.starts_with("- history: keep_last\n  depth: 5\n  reliability: best_effort\n"));
    assert_eq!(QosProfile::parse_list(&names).unwrap(), [QosProfile::sensor_data(), QosProfile::reliable(7)]);
    let ints = "- history: 1\n  depth: 7\n  reliability: 1\n  durability: 2\n  deadline:\n    \
                sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n    \
                nsec: 854775807\n  liveliness: 1\n  liveliness_lease_duration:\n    \
                sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions: false";
    assert_eq!(QosProfile::parse_list(ints).unwrap(), [QosProfile::reliable(7)]);
    assert_eq!(QosProfile::parse_list("").unwrap(), []);
    assert_eq!(QosProfile::parse_list("[]").unwrap(), []);
    assert_eq!(QosProfile::list_to_yaml(&[]), "[]");
}

#[test]
fn malformed_qos_and_metadata_are_errors() {
    for bad in
        ["history: [", "history: keep_last", "- depth: -1", "- deadline: 5", "- avoid_ros_namespace_conventions: maybe"]
    {
        assert!(QosProfile::parse_list(bad).is_err(), "{bad}");
    }
    for bad in [
        "",
        "rosbag2_bagfile_information: 3",
        "rosbag2_bagfile_information:\n  storage_identifier: mcap\n",
        "rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: mcap\n  \
         duration:\n    nanoseconds: -5\n",
    ] {
        assert!(BagMetadata::from_yaml(bad).is_err(), "{bad:?}");
    }
}

#[test]
fn policy_codes_and_names_match_rmw() {
    assert_eq!(Reliability::from_code(2), Reliability::BestEffort);
    assert_eq!(Reliability::from_code(99), Reliability::Unknown);
    assert_eq!(Durability::from_name("TRANSIENT_LOCAL"), Durability::TransientLocal);
    assert_eq!(Liveliness::ManualByTopic.code(), 3);
    assert_eq!(History::KeepAll.name(), "keep_all");
    assert_eq!(QosProfile::default(), QosProfile::reliable(10));
}
