//! The reader against bags written by independent tools (rosbags, mcap_ros2, the Python mcap
//! writer): same topics, types, counts, QoS, times and byte-identical CDR, in log-time order.

mod bag_common;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use bag_common::{from_hex, qos_json, read_all, run_python};
use serde_json::Value;
use sssmnet_msgs::bag::BagReader;

/// Generates the fixtures once per test binary; returns their directory and manifest.
fn fixtures() -> &'static (PathBuf, Value) {
    static FIXTURES: OnceLock<(PathBuf, Value)> = OnceLock::new();
    FIXTURES.get_or_init(|| {
        let dir = bag_common::fresh_dir("fixtures");
        run_python("bag_fixtures.py", &[&dir]);
        let manifest = std::fs::read_to_string(dir.join("manifest.json")).unwrap();
        (dir, serde_json::from_str(&manifest).unwrap())
    })
}

fn fixture(name: &str) -> &'static Value {
    fixtures().1["bags"]
        .as_array()
        .unwrap()
        .iter()
        .find(|b| b["name"] == name)
        .unwrap_or_else(|| panic!("no fixture {name}"))
}

/// Opens the bag a manifest entry describes and checks everything it says.
fn check_bag(bag: &Value) -> BagReader {
    let path = Path::new(bag["path"].as_str().unwrap());
    let reader = BagReader::open(path).unwrap_or_else(|e| panic!("{e}"));
    assert!(reader.profiles().all(|p| p == "ros2"), "{}", path.display());

    let topics = bag["topics"].as_object().unwrap();
    assert_eq!(reader.topics().len(), topics.len(), "{}", path.display());
    for (name, want) in topics {
        let got = reader.topic(name).unwrap_or_else(|| panic!("{}: no topic {name}", path.display()));
        assert_eq!(got.schema_name, want["type"].as_str().unwrap());
        assert_eq!(got.message_encoding, "cdr");
        assert_eq!(got.message_count, Some(want["count"].as_u64().unwrap()), "{name}");
        let want_qos = want["qos"].as_array().unwrap();
        if !want_qos.is_empty() {
            let got_qos: Vec<Value> = got.qos.iter().map(qos_json).collect();
            assert_eq!(&got_qos, want_qos, "{}: qos of {name}", path.display());
        }
        if let Some(text) = want["schema_text"].as_str() {
            assert_eq!(got.schema_encoding, "ros2msg");
            assert_eq!(got.schema_text, text, "{name}");
        }
    }

    let (messages, errors) = read_all(&reader);
    assert!(errors.is_empty(), "{}: {errors:?}", path.display());
    let want = bag["messages"].as_array().unwrap();
    assert_eq!(messages.len(), want.len(), "{}", path.display());
    for (i, (got, want)) in messages.iter().zip(want).enumerate() {
        let at = format!("{} message {i}", path.display());
        assert_eq!(got.topic, want["topic"].as_str().unwrap(), "{at}");
        assert_eq!(got.schema_name, want["type"].as_str().unwrap(), "{at}");
        assert_eq!(got.encoding, "cdr", "{at}");
        assert_eq!(got.log_time, want["log_time"].as_u64().unwrap(), "{at}");
        assert_eq!(got.publish_time, want["publish_time"].as_u64().unwrap(), "{at}");
        assert!(got.data == from_hex(want["data"].as_str().unwrap()), "{at}: data differs");
    }
    reader
}

#[test]
fn rosbags_v9_directory() {
    let reader = check_bag(fixture("rosbags_v9"));
    let metadata = reader.metadata().expect("metadata.yaml");
    assert_eq!(metadata.version, 9);
    assert_eq!(metadata.message_count, 80);
    let hash = reader.topic("/left/image_raw").unwrap().type_hash.as_deref();
    assert!(hash.is_some_and(|h| h.starts_with("RIHS01_")), "{hash:?}");
}

#[test]
fn rosbags_v8_directory() {
    let reader = check_bag(fixture("rosbags_v8"));
    assert_eq!(reader.metadata().expect("metadata.yaml").version, 8);
}

#[test]
fn mcap_ros2_single_file() {
    let reader = check_bag(fixture("mcap_ros2.mcap"));
    assert!(reader.metadata().is_none());
}

#[test]
fn python_mcap_chunked_unchunked_with_and_without_summary() {
    for name in [
        "py_zstd_summary.mcap",
        "py_lz4_summary.mcap",
        "py_zstd_nosummary.mcap",
        "py_none_nosummary.mcap",
        "py_unchunked_summary.mcap",
        "py_unchunked_nosummary.mcap",
    ] {
        check_bag(fixture(name));
    }
}

#[test]
fn topic_filter_keeps_order_and_skips_the_rest() {
    let bag = fixture("py_zstd_summary.mcap");
    let reader = BagReader::open(bag["path"].as_str().unwrap()).unwrap();
    let got: Vec<u64> = reader
        .messages_on(["/left/camera_info"])
        .map(|m| m.unwrap())
        .inspect(|m| assert_eq!(m.topic, "/left/camera_info"))
        .map(|m| m.log_time)
        .collect();
    let want: Vec<u64> = bag["messages"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|m| m["topic"] == "/left/camera_info")
        .map(|m| m["log_time"].as_u64().unwrap())
        .collect();
    assert_eq!(got, want);
}

#[test]
fn directory_without_metadata_yaml_is_read_from_its_files() {
    // What a crashed `ros2 bag record` leaves: the .mcap files, no metadata.yaml.
    let bag = fixture("rosbags_v9");
    let dir = bag_common::fresh_dir("no_metadata");
    let src = Path::new(bag["path"].as_str().unwrap()).join("rosbags_v9.mcap");
    std::fs::copy(&src, dir.join("rosbags_v9.mcap")).unwrap();
    let reader = BagReader::open(&dir).unwrap();
    assert!(reader.metadata().is_none());
    let (messages, errors) = read_all(&reader);
    assert!(errors.is_empty(), "{errors:?}");
    assert_eq!(messages.len(), bag["messages"].as_array().unwrap().len());
    // QoS then comes from the channel metadata.
    let qos = &reader.topic("/left/camera_info").unwrap().qos;
    assert_eq!(qos.len(), 1);
    assert_eq!(qos[0].depth, 10);
}
