//! Damaged input: files cut at every kind of offset and files with flipped bytes. The reader must
//! never panic, must hand out only intact messages, and must end with a typed error naming where
//! the data stopped.

mod bag_common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use bag_common::{read_all, string_cdr};
use sssmnet_msgs::bag::{BagError, BagMessage, BagReader, BagWriter, Compression, QosProfile, WriterOptions};

const BASE: u64 = 1_700_000_000_000_000_000;

/// Payloads of mixed sizes and compressibility.
fn payload(i: u64) -> Vec<u8> {
    let mut state = i.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let text: String = (0..(80 + (i * 37) % 700))
        .map(|k| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            if k % 3 == 0 {
                'a'
            } else {
                char::from(b'a' + (state % 26) as u8)
            }
        })
        .collect();
    string_cdr(&text)
}

/// A sample file and how it was made.
struct Sample {
    name: &'static str,
    bytes: Vec<u8>,
    /// Chunked files check CRCs before handing anything out; unchunked messages are covered
    /// only by the data section CRC at the end.
    chunked: bool,
    has_summary: bool,
}

fn write_with_our_writer(path: &Path, compression: Compression) {
    let options = WriterOptions { compression, chunk_size: 3000, ..WriterOptions::default() };
    let mut writer = BagWriter::create(path, options).unwrap();
    let a = writer.add_topic("/a", "std_msgs/msg/String", "string data\n", &QosProfile::default(), None).unwrap();
    let b = writer.add_topic("/b", "std_msgs/msg/String", "string data\n", &QosProfile::sensor_data(), None).unwrap();
    for i in 0..60 {
        let topic = if i % 4 == 0 { b } else { a };
        writer.write(topic, BASE + i * 1000, BASE + i * 1000, &payload(i)).unwrap();
    }
    writer.finish().unwrap();
}

/// The mcap crate's writer with other layouts: no summary, or no chunks.
fn write_with_mcap_crate(path: &Path, use_chunks: bool, summary: bool) {
    let file = std::fs::File::create(path).unwrap();
    let mut options = mcap::WriteOptions::new()
        .profile("ros2")
        .use_chunks(use_chunks)
        .chunk_size(Some(3000))
        .compression(if use_chunks { Some(mcap::Compression::Zstd) } else { None });
    if !summary {
        options = options.emit_summary_records(false).emit_summary_offsets(false);
    }
    let mut writer = options.create(std::io::BufWriter::new(file)).unwrap();
    let schema = writer.add_schema("std_msgs/msg/String", "ros2msg", b"string data\n").unwrap();
    let qos =
        BTreeMap::from([("offered_qos_profiles".to_string(), QosProfile::list_to_yaml(&[QosProfile::default()]))]);
    let channel = writer.add_channel(schema, "/a", "cdr", &qos).unwrap();
    for i in 0..60 {
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: i as u32,
            log_time: BASE + i * 1000,
            publish_time: BASE + i * 1000,
        };
        writer.write_to_known_channel(&header, &payload(i)).unwrap();
    }
    writer.finish().unwrap();
}

/// The samples, made once per test binary (the tests run in parallel).
fn samples() -> &'static [Sample] {
    static SAMPLES: OnceLock<Vec<Sample>> = OnceLock::new();
    SAMPLES.get_or_init(make_samples)
}

fn make_samples() -> Vec<Sample> {
    let dir = bag_common::fresh_dir("damage_samples");
    let mut out = Vec::new();
    for (name, compression) in [
        ("ours_zstd.mcap", Compression::Zstd),
        ("ours_lz4.mcap", Compression::Lz4),
        ("ours_none.mcap", Compression::None),
    ] {
        let path = dir.join(name);
        write_with_our_writer(&path, compression);
        out.push(Sample { name, bytes: std::fs::read(&path).unwrap(), chunked: true, has_summary: true });
    }
    for (name, chunked, summary) in [
        ("crate_chunked_nosummary.mcap", true, false),
        ("crate_unchunked_summary.mcap", false, true),
        ("crate_unchunked_nosummary.mcap", false, false),
    ] {
        let path = dir.join(name);
        write_with_mcap_crate(&path, chunked, summary);
        out.push(Sample { name, bytes: std::fs::read(&path).unwrap(), chunked, has_summary: summary });
    }
    out
}

/// A top-level record of an intact file, found by walking the framing here (independently of
/// the reader), with the number of messages it holds.
struct Span {
    start: u64,
    end: u64,
    messages: usize,
}

fn spans(bytes: &[u8]) -> Vec<Span> {
    let mut out = vec![Span { start: 0, end: 8, messages: 0 }];
    let mut pos = 8usize;
    loop {
        let opcode = bytes[pos];
        let len = u64::from_le_bytes(bytes[pos + 1..pos + 9].try_into().unwrap()) as usize;
        let body = &bytes[pos + 9..pos + 9 + len];
        let messages = match opcode {
            0x05 => 1,
            0x06 => match mcap::parse_record(opcode, body).unwrap() {
                mcap::records::Record::Chunk { header, data } => mcap::read::ChunkReader::new(header, &data)
                    .unwrap()
                    .filter(|r| matches!(r, Ok(mcap::records::Record::Message { .. })))
                    .count(),
                _ => unreachable!(),
            },
            _ => 0,
        };
        out.push(Span { start: pos as u64, end: (pos + 9 + len) as u64, messages });
        pos += 9 + len;
        if opcode == 0x02 {
            break;
        }
    }
    out.push(Span { start: pos as u64, end: bytes.len() as u64, messages: 0 });
    assert_eq!(pos + 8, bytes.len());
    out
}

fn read_path(path: &Path) -> Result<(Vec<BagMessage>, Vec<BagError>), BagError> {
    let reader = BagReader::open(path)?;
    Ok(read_all(&reader))
}

fn original(sample: &Sample, scratch: &Path) -> Vec<BagMessage> {
    std::fs::write(scratch, &sample.bytes).unwrap();
    let (messages, errors) = read_path(scratch).unwrap();
    assert!(errors.is_empty(), "{}: {errors:?}", sample.name);
    assert_eq!(messages.len(), 60, "{}", sample.name);
    messages
}

fn scratch_path(name: &str) -> PathBuf {
    bag_common::fresh_dir(name).join("damaged.mcap")
}

#[test]
fn truncated_files_yield_exactly_the_complete_records_then_truncated() {
    let scratch = scratch_path("truncated");
    for sample in samples() {
        let full = original(sample, &scratch);
        let spans = spans(&sample.bytes);
        let len = sample.bytes.len() as u64;
        // Every record boundary and its neighbours, plus a stride through everything.
        let mut cuts: Vec<u64> = spans
            .iter()
            .flat_map(|s| [s.start, s.start + 1, s.start + 5, s.start + 9, s.end - 1])
            .chain((0..len).step_by(97))
            .filter(|&c| c < len)
            .collect();
        cuts.sort_unstable();
        cuts.dedup();
        for cut in cuts {
            std::fs::write(&scratch, &sample.bytes[..cut as usize]).unwrap();
            let at = format!("{} cut at {cut}/{len}", sample.name);
            let (messages, errors) = read_path(&scratch).unwrap_or_else(|e| panic!("{at}: {e}"));
            let complete: usize = spans.iter().filter(|s| s.end <= cut).map(|s| s.messages).sum();
            assert_eq!(messages.len(), complete, "{at}");
            assert!(messages[..] == full[..complete], "{at}: a message differs");
            let stop = spans.iter().find(|s| s.start <= cut && cut < s.end).map_or(cut, |s| {
                if s.start == 0 {
                    0
                } else {
                    s.start
                }
            });
            match &errors[..] {
                [BagError::Truncated { path, offset, .. }] => {
                    assert_eq!(path, &scratch, "{at}");
                    assert_eq!(*offset, stop, "{at}: {errors:?}");
                }
                _ => panic!("{at}: expected one Truncated error, got {errors:?}"),
            }
        }
    }
}

#[test]
fn flipped_bytes_never_yield_damaged_data_silently() {
    let scratch = scratch_path("flipped");
    for sample in samples() {
        let full = original(sample, &scratch);
        let len = sample.bytes.len();
        // Header, footer and summary byte by byte; the rest at pseudo-random positions.
        let mut positions: Vec<usize> = (0..200.min(len)).chain(len.saturating_sub(400)..len).collect();
        let mut state = 0x2545_F491_4F6C_DD1Du64;
        for _ in 0..400 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            positions.push((state % len as u64) as usize);
        }
        positions.sort_unstable();
        positions.dedup();
        for pos in positions {
            for mask in [0xFFu8, 0x01] {
                let mut bytes = sample.bytes.clone();
                bytes[pos] ^= mask;
                std::fs::write(&scratch, &bytes).unwrap();
                let at = format!("{} byte {pos} ^ {mask:#04x}", sample.name);
                let (messages, errors) = match read_path(&scratch) {
                    Ok(result) => result,
                    // A garbled QoS string in an unchecked channel record is refused at open.
                    Err(BagError::Metadata { .. }) if !sample.chunked => continue,
                    Err(e) => panic!("{at}: open failed: {e}"),
                };
                for e in &errors {
                    assert!(matches!(e, BagError::Corrupt { .. } | BagError::Unsupported { .. }), "{at}: {e}");
                }
                if messages != full {
                    assert!(!errors.is_empty(), "{at}: damaged output without an error");
                }
                if sample.chunked {
                    // Chunk CRCs are checked before use: whatever comes out is intact. With a
                    // summary, the chunk index also rules out gaps.
                    let mut rest = full.iter();
                    for m in &messages {
                        assert!(rest.any(|f| f == m), "{at}: a message not in the original");
                    }
                    if sample.has_summary {
                        assert!(messages[..] == full[..messages.len()], "{at}: not a prefix");
                    }
                }
            }
        }
    }
}

#[test]
fn garbage_empty_and_stub_files_are_typed_errors() {
    let scratch = scratch_path("garbage");
    let mut state = 0x1234_5678_9ABC_DEF1u64;
    let garbage: Vec<u8> = (0..5000)
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state as u8
        })
        .collect();
    let mut magic_then_garbage = mcap::MAGIC.to_vec();
    magic_then_garbage.extend_from_slice(&garbage);
    let cases: Vec<(&str, Vec<u8>)> = vec![
        ("empty", Vec::new()),
        ("garbage", garbage.clone()),
        ("magic only", mcap::MAGIC.to_vec()),
        ("magic then garbage", magic_then_garbage),
        ("zeros", vec![0u8; 4096]),
    ];
    for (what, bytes) in cases {
        std::fs::write(&scratch, &bytes).unwrap();
        let (messages, errors) = read_path(&scratch).unwrap_or_else(|e| panic!("{what}: {e}"));
        assert!(messages.is_empty(), "{what}");
        assert_eq!(errors.len(), 1, "{what}: {errors:?}");
        assert!(errors[0].is_damage(), "{what}: {}", errors[0]);
        assert_eq!(errors[0].path(), scratch.as_path());
    }
    // Zero-filled space after a crash reads as truncation, after the intact records.
    let sample = &samples()[0];
    let spans = spans(&sample.bytes);
    let cut = spans[spans.len() / 2].start as usize;
    let mut bytes = sample.bytes[..cut].to_vec();
    bytes.extend_from_slice(&[0u8; 10_000]);
    std::fs::write(&scratch, &bytes).unwrap();
    let (messages, errors) = read_path(&scratch).unwrap();
    assert!(!messages.is_empty());
    assert!(matches!(&errors[..], [BagError::Truncated { offset, .. }] if *offset == cut as u64), "{errors:?}");
}

#[test]
fn bad_directories_are_typed_errors() {
    let root = bag_common::fresh_dir("bad_dirs");
    let missing = BagReader::open(root.join("nope"));
    assert!(matches!(missing, Err(BagError::Io { .. })));

    let empty = root.join("empty");
    std::fs::create_dir(&empty).unwrap();
    assert!(matches!(BagReader::open(&empty), Err(BagError::Usage { .. })));

    let bad_yaml = root.join("bad_yaml");
    std::fs::create_dir(&bad_yaml).unwrap();
    std::fs::write(bad_yaml.join("metadata.yaml"), "rosbag2_bagfile_information: [1, 2").unwrap();
    let err = BagReader::open(&bad_yaml).err().unwrap();
    assert!(matches!(err, BagError::Metadata { .. }), "{err}");
    assert!(err.to_string().contains("metadata.yaml"), "{err}");

    let sqlite = root.join("sqlite");
    std::fs::create_dir(&sqlite).unwrap();
    std::fs::write(
        sqlite.join("metadata.yaml"),
        "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: sqlite3\n  \
         relative_file_paths: [sqlite_0.db3]\n",
    )
    .unwrap();
    assert!(matches!(BagReader::open(&sqlite), Err(BagError::Unsupported { .. })));

    let lost = root.join("lost");
    std::fs::create_dir(&lost).unwrap();
    std::fs::write(
        lost.join("metadata.yaml"),
        "rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: mcap\n  \
         relative_file_paths: [lost_0.mcap]\n",
    )
    .unwrap();
    let err = BagReader::open(&lost).err().unwrap();
    assert!(matches!(&err, BagError::Io { path, .. } if path.ends_with("lost_0.mcap")), "{err}");
}
