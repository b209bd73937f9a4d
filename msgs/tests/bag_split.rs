//! Bags split over several files: messages are merged in log-time order (ties in split order),
//! split order comes from metadata.yaml or, without it, from the file numbers, and a damaged
//! split does not hide the others.

mod bag_common;

use std::path::Path;

use bag_common::{read_all, string_cdr};
use sssmnet_msgs::bag::{BagError, BagMetadata, BagReader, BagWriter, FileInformation, QosProfile, WriterOptions};

/// Writes a single-file bag with one message per time on `/t`; the payload names file and time.
fn write_split(path: &Path, times: &[u64]) {
    let mut writer = BagWriter::create(path, WriterOptions::default()).unwrap();
    let topic = writer.add_topic("/t", "std_msgs/msg/String", "string data\n", &QosProfile::default(), None).unwrap();
    let name = path.file_stem().unwrap().to_string_lossy().into_owned();
    for &t in times {
        writer.write(topic, t, t, &string_cdr(&format!("{name}@{t}"))).unwrap();
    }
    writer.finish().unwrap();
}

fn texts(bag: &BagReader) -> Vec<String> {
    let (messages, errors) = read_all(bag);
    assert!(errors.is_empty(), "{errors:?}");
    messages.iter().map(|m| String::from_utf8_lossy(&m.data[8..m.data.len() - 1]).into_owned()).collect()
}

fn make_splits(dir: &Path) {
    // split_2 starts before split_0 ends, and all three share time 10.
    write_split(&dir.join("split_0.mcap"), &[0, 10, 20, 30]);
    write_split(&dir.join("split_2.mcap"), &[5, 10, 15]);
    write_split(&dir.join("split_10.mcap"), &[10, 1000]);
}

#[test]
fn without_metadata_the_numbers_give_the_split_order() {
    let dir = bag_common::fresh_dir("split_numbers");
    make_splits(&dir);
    let bag = BagReader::open(&dir).unwrap();
    let names: Vec<_> = bag.file_paths().map(|p| p.file_name().unwrap().to_string_lossy().into_owned()).collect();
    assert_eq!(names, ["split_0.mcap", "split_2.mcap", "split_10.mcap"]);
    assert_eq!(bag.topic("/t").unwrap().message_count, Some(9));
    assert_eq!(bag.time_range(), Some((0, 1000)));
    assert_eq!(
        texts(&bag),
        [
            "split_0@0",
            "split_2@5",
            "split_0@10",
            "split_2@10",
            "split_10@10",
            "split_2@15",
            "split_0@20",
            "split_0@30",
            "split_10@1000",
        ]
    );
}

#[test]
fn metadata_yaml_gives_the_split_order() {
    let dir = bag_common::fresh_dir("split_metadata");
    make_splits(&dir);
    let order = ["split_10.mcap", "split_0.mcap", "split_2.mcap"];
    let metadata = BagMetadata {
        version: 9,
        storage_identifier: "mcap".into(),
        duration_ns: 1000,
        starting_time_ns: 0,
        message_count: 9,
        topics: Vec::new(),
        compression_format: String::new(),
        compression_mode: String::new(),
        relative_file_paths: order.iter().map(|s| s.to_string()).collect(),
        files: order
            .iter()
            .map(|s| FileInformation { path: s.to_string(), starting_time_ns: 0, duration_ns: 0, message_count: 0 })
            .collect(),
        custom_data: Default::default(),
        ros_distro: "jazzy".into(),
    };
    std::fs::write(dir.join("metadata.yaml"), metadata.to_yaml()).unwrap();
    let bag = BagReader::open(&dir).unwrap();
    let got = texts(&bag);
    let at_10: Vec<_> = got.iter().filter(|t| t.ends_with("@10")).collect();
    assert_eq!(at_10, ["split_10@10", "split_0@10", "split_2@10"]);
    assert_eq!(got.len(), 9);
}

#[test]
fn a_truncated_split_keeps_the_others_and_reports_last() {
    let dir = bag_common::fresh_dir("split_damaged");
    make_splits(&dir);
    let damaged = dir.join("split_2.mcap");
    let bytes = std::fs::read(&damaged).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let cut = summary.chunk_indexes[0].chunk_start_offset as usize + 20;
    std::fs::write(&damaged, &bytes[..cut]).unwrap();
    let bag = BagReader::open(&dir).unwrap();
    let (messages, errors) = read_all(&bag);
    // split_2's only chunk is cut: its messages are gone, everything else is there.
    assert_eq!(messages.len(), 6);
    assert!(messages.windows(2).all(|w| w[0].log_time <= w[1].log_time));
    match &errors[..] {
        [BagError::Truncated { path, .. }] => assert_eq!(path, &damaged),
        other => panic!("expected one Truncated error for split_2, got {other:?}"),
    }
    assert!(errors[0].is_damage());
}
