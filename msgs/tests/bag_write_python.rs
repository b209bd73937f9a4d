//! The writer against independent readers: bags written here (single file and directory; zstd,
//! lz4 and uncompressed chunks) are read back by rosbags, mcap and mcap_ros2 (see
//! `py/bag_check_written.py`) and by our reader, with equal topics, counts, QoS, times and bytes.

mod bag_common;

use std::path::{Path, PathBuf};

use bag_common::{qos_json, read_all, run_python, string_cdr, to_hex};
use serde_json::{json, Value};
use sssmnet_msgs::bag::{BagReader, BagWriter, Compression, QosProfile, WriterOptions};

const STRING_DEF: &str = "string data\n";
const STRING_HASH: &str = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18";

struct Sent {
    topic: &'static str,
    log_time: u64,
    publish_time: u64,
    text: String,
}

/// Writes one bag with two String topics, messages out of time order across small chunks.
fn write_bag(path: &Path, compression: Compression) -> Vec<Sent> {
    let options =
        WriterOptions { compression, chunk_size: 4096, ros_distro: "jazzy".into(), ..WriterOptions::default() };
    let mut writer = BagWriter::create(path, options).unwrap();
    let chatter = writer
        .add_topic("/chatter", "std_msgs/msg/String", STRING_DEF, &QosProfile::reliable(10), Some(STRING_HASH))
        .unwrap();
    let status =
        writer.add_topic("/status", "std_msgs/msg/String", STRING_DEF, &QosProfile::sensor_data(), None).unwrap();
    let mut sent = Vec::new();
    let base = 1_700_000_000_000_000_000u64;
    for i in 0..300u64 {
        // Every 10th block of ten goes backwards in time, so chunks overlap.
        let slot = if (i / 10) % 3 == 1 { 10 * (i / 10) + 9 - i % 10 } else { i };
        let (id, topic) = if i % 3 == 0 { (status, "/status") } else { (chatter, "/chatter") };
        let log_time = base + slot * 1_000_000 + if i % 3 == 0 { 500 } else { 0 };
        let text = format!("message {i} on {topic} {}", "x".repeat((i % 50) as usize));
        writer.write(id, log_time, log_time - 77, &string_cdr(&text)).unwrap();
        sent.push(Sent { topic, log_time, publish_time: log_time - 77, text });
    }
    writer.finish().unwrap();
    sent.sort_by_key(|s| s.log_time);
    sent
}

fn manifest_entry(path: &Path, form: &str, compression: &str, sent: &[Sent]) -> Value {
    let count = |t: &str| sent.iter().filter(|s| s.topic == t).count();
    json!({
        "path": path,
        "form": form,
        "compression": compression,
        "ros_distro": "jazzy",
        "topics": {
            "/chatter": {"type": "std_msgs/msg/String", "count": count("/chatter"),
                         "qos": qos_json(&QosProfile::reliable(10)), "type_hash": STRING_HASH,
                         "schema_text": STRING_DEF},
            "/status": {"type": "std_msgs/msg/String", "count": count("/status"),
                        "qos": qos_json(&QosProfile::sensor_data()), "type_hash": null,
                        "schema_text": STRING_DEF},
        },
        "messages": sent.iter().map(|s| json!({
            "topic": s.topic, "log_time": s.log_time, "publish_time": s.publish_time,
            "data": to_hex(&string_cdr(&s.text)), "text": s.text,
        })).collect::<Vec<_>>(),
    })
}

/// Our own reader agrees too.
fn check_with_our_reader(path: &Path, sent: &[Sent]) {
    let reader = BagReader::open(path).unwrap();
    let chatter = reader.topic("/chatter").unwrap();
    assert_eq!(chatter.qos, vec![QosProfile::reliable(10)]);
    assert_eq!(chatter.type_hash.as_deref(), Some(STRING_HASH));
    assert_eq!(chatter.schema_text, STRING_DEF);
    assert_eq!(reader.topic("/status").unwrap().qos, vec![QosProfile::sensor_data()]);
    assert_eq!(reader.message_count(), Some(sent.len() as u64));
    let (messages, errors) = read_all(&reader);
    assert!(errors.is_empty(), "{errors:?}");
    let got: Vec<_> = messages.iter().map(|m| (m.topic.as_str(), m.log_time, m.publish_time, m.data.clone())).collect();
    let want: Vec<_> = sent.iter().map(|s| (s.topic, s.log_time, s.publish_time, string_cdr(&s.text))).collect();
    assert!(got == want, "{}: messages differ", path.display());
}

#[test]
fn written_bags_are_read_by_rosbags_mcap_and_mcap_ros2() {
    let root = bag_common::fresh_dir("written");
    let mut entries = Vec::new();
    for (compression, name) in [(Compression::Zstd, "zstd"), (Compression::Lz4, "lz4"), (Compression::None, "")] {
        let label = if name.is_empty() { "none" } else { name };
        let file: PathBuf = root.join(format!("single_{label}.mcap"));
        let sent = write_bag(&file, compression);
        check_with_our_reader(&file, &sent);
        entries.push(manifest_entry(&file, "file", name, &sent));

        let dir = root.join(format!("bag_{label}"));
        let sent = write_bag(&dir, compression);
        assert!(dir.join(format!("bag_{label}_0.mcap")).is_file());
        assert!(dir.join("metadata.yaml").is_file());
        check_with_our_reader(&dir, &sent);
        let reader = BagReader::open(&dir).unwrap();
        let metadata = reader.metadata().unwrap();
        assert_eq!(metadata.version, 9);
        assert_eq!(metadata.ros_distro, "jazzy");
        entries.push(manifest_entry(&dir, "dir", name, &sent));
    }
    let manifest = root.join("manifest.json");
    std::fs::write(&manifest, json!({ "bags": entries }).to_string()).unwrap();
    let report = run_python("bag_check_written.py", &[&manifest]);
    assert_eq!(report.lines().filter(|l| l.starts_with("ok ")).count(), 6, "{report}");
}

#[test]
fn writer_refuses_existing_paths_unknown_topics_and_bad_extensions() {
    let root = bag_common::fresh_dir("writer_usage");
    let file = root.join("once.mcap");
    let mut writer = BagWriter::create(&file, WriterOptions::default()).unwrap();
    let qos = QosProfile::default();
    writer.add_topic("/a", "std_msgs/msg/String", STRING_DEF, &qos, None).unwrap();
    let dup = writer.add_topic("/a", "std_msgs/msg/String", STRING_DEF, &qos, None);
    assert!(dup.is_err());
    writer.finish().unwrap();
    assert!(BagWriter::create(&file, WriterOptions::default()).is_err());
    assert!(BagWriter::create(root.join("x.db3"), WriterOptions::default()).is_err());

    let mut other = BagWriter::create(root.join("other.mcap"), WriterOptions::default()).unwrap();
    let mut third = BagWriter::create(root.join("third.mcap"), WriterOptions::default()).unwrap();
    third.add_topic("/a", "std_msgs/msg/String", STRING_DEF, &qos, None).unwrap();
    let foreign = third.add_topic("/b", "std_msgs/msg/String", STRING_DEF, &qos, None).unwrap();
    // `other` has no topics, so an id from `third` is unknown to it.
    assert!(other.write(foreign, 1, 1, &string_cdr("x")).is_err());
    other.finish().unwrap();
    third.finish().unwrap();
}

#[test]
fn empty_bag_round_trips() {
    let root = bag_common::fresh_dir("empty_bag");
    let dir = root.join("empty");
    let mut writer = BagWriter::create(&dir, WriterOptions::default()).unwrap();
    writer.add_topic("/a", "std_msgs/msg/String", STRING_DEF, &QosProfile::default(), None).unwrap();
    writer.finish().unwrap();
    let reader = BagReader::open(&dir).unwrap();
    assert_eq!(reader.topic("/a").unwrap().message_count, Some(0));
    let (messages, errors) = read_all(&reader);
    assert!(messages.is_empty() && errors.is_empty(), "{errors:?}");
}
