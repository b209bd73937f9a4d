//! Reading past damage with `ReadOptions::tolerant()`: a damaged chunk (bad CRC, bad compressed
//! data, a broken record length) costs only its own messages, with one counted `Corrupt` error,
//! and a single-chunk bag cut off in the middle yields the messages before the cut. The default
//! options stay strict: the first damage ends the file.

mod bag_common;

use std::path::{Path, PathBuf};

use bag_common::string_cdr;
use sssmnet_msgs::bag::{
    BagError, BagMessage, BagReader, BagWriter, Compression, QosProfile, ReadOptions, WriterOptions,
};

const BASE: u64 = 1_700_000_000_000_000_000;
const CHUNKS: usize = 20;
const PER_CHUNK: usize = 2;

/// A payload of about 2000 bytes that compresses a little.
fn payload(i: u64, len: usize) -> Vec<u8> {
    let mut state = i.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let text: String = (0..len)
        .map(|k| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            if k % 4 == 0 {
                'x'
            } else {
                char::from(b'a' + (state % 26) as u8)
            }
        })
        .collect();
    string_cdr(&text)
}

/// 20 chunks of two messages each (a "frame": left and right), written with our writer (with a
/// summary) or with the mcap crate without one.
fn write_frames(path: &Path, compression: Compression, summary: bool) {
    if summary {
        let options = WriterOptions { compression, chunk_size: 3000, ..WriterOptions::default() };
        let mut w = BagWriter::create(path, options).unwrap();
        let l = w.add_topic("/left", "std_msgs/msg/String", "string data\n", &QosProfile::default(), None).unwrap();
        let r = w.add_topic("/right", "std_msgs/msg/String", "string data\n", &QosProfile::default(), None).unwrap();
        for i in 0..(CHUNKS * PER_CHUNK) as u64 {
            let t = BASE + (i / 2) * 1_000_000 + i % 2;
            w.write(if i % 2 == 0 { l } else { r }, t, t, &payload(i, 2000)).unwrap();
        }
        w.finish().unwrap();
    } else {
        let file = std::fs::File::create(path).unwrap();
        let mut w = mcap::WriteOptions::new()
            .profile("ros2")
            .chunk_size(Some(3000))
            .compression(Some(mcap::Compression::Zstd))
            .emit_summary_records(false)
            .emit_summary_offsets(false)
            .create(std::io::BufWriter::new(file))
            .unwrap();
        let schema = w.add_schema("std_msgs/msg/String", "ros2msg", b"string data\n").unwrap();
        let channel = w.add_channel(schema, "/left", "cdr", &Default::default()).unwrap();
        for i in 0..(CHUNKS * PER_CHUNK) as u64 {
            let t = BASE + (i / 2) * 1_000_000 + i % 2;
            let header =
                mcap::records::MessageHeader { channel_id: channel, sequence: i as u32, log_time: t, publish_time: t };
            w.write_to_known_channel(&header, &payload(i, 2000)).unwrap();
        }
        w.finish().unwrap();
    }
}

/// Offsets of the top-level Chunk records, by walking the framing here.
fn chunk_offsets(bytes: &[u8]) -> Vec<usize> {
    let mut out = Vec::new();
    let mut pos = 8;
    while pos + 9 <= bytes.len() - 8 {
        let opcode = bytes[pos];
        let len = u64::from_le_bytes(bytes[pos + 1..pos + 9].try_into().unwrap()) as usize;
        if opcode == 0x06 {
            out.push(pos);
        }
        pos += 9 + len;
        if opcode == 0x02 {
            break;
        }
    }
    out
}

fn read(path: &Path, options: &ReadOptions) -> (Vec<BagMessage>, Vec<BagError>) {
    let bag = BagReader::open_with(path, options).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    bag_common::read_all(&bag)
}

fn scratch(name: &str) -> PathBuf {
    bag_common::fresh_dir(&format!("recovery_{name}"))
}

/// How chunk 3 (index 2) is damaged.
#[derive(Debug, Clone, Copy)]
enum Damage {
    /// The stored uncompressed CRC is wrong.
    Crc,
    /// Garbage in the middle of the compressed records.
    Compressed,
    /// The chunk record's own length field: the framing is broken from there on.
    Length,
}

fn damage(bytes: &mut [u8], chunk: usize, how: Damage) {
    let next = chunk_offsets(bytes).into_iter().find(|&c| c > chunk).unwrap_or(bytes.len());
    match how {
        Damage::Crc => bytes[chunk + 9 + 24] ^= 0x5a,
        Damage::Compressed => {
            let mid = (chunk + next) / 2;
            for b in &mut bytes[mid..mid + 16] {
                *b ^= 0xa5;
            }
        }
        Damage::Length => bytes[chunk + 1 + 3] ^= 0x40,
    }
}

#[test]
fn a_damaged_chunk_costs_only_its_own_messages() {
    let dir = scratch("chunk3");
    for (compression, summary) in
        [(Compression::Zstd, true), (Compression::Lz4, true), (Compression::None, true), (Compression::Zstd, false)]
    {
        let name = format!("{compression:?}_summary_{summary}");
        let intact = dir.join(format!("{name}.mcap"));
        write_frames(&intact, compression, summary);
        let bytes = std::fs::read(&intact).unwrap();
        let chunks = chunk_offsets(&bytes);
        assert_eq!(chunks.len(), CHUNKS, "{name}: the sample should have {CHUNKS} chunks");
        let (all, errors) = read(&intact, &ReadOptions::tolerant());
        assert!(errors.is_empty(), "{name}: {errors:?}");
        assert_eq!(all.len(), CHUNKS * PER_CHUNK);
        let expected: Vec<BagMessage> =
            all.iter().enumerate().filter(|(i, _)| i / PER_CHUNK != 2).map(|(_, m)| m.clone()).collect();
        for how in [Damage::Crc, Damage::Compressed, Damage::Length] {
            let at = format!("{name}, {how:?} in chunk 3");
            let mut damaged = bytes.clone();
            damage(&mut damaged, chunks[2], how);
            let path = dir.join(format!("{name}_{how:?}.mcap"));
            std::fs::write(&path, &damaged).unwrap();

            // Strict (default): the messages before the damage, then one error.
            let (strict, strict_errors) = read(&path, &ReadOptions::default());
            assert!(strict.len() <= 2 * PER_CHUNK, "{at}: strict read went past the damage");
            assert!(!strict_errors.is_empty(), "{at}");

            // Tolerant: the 19 intact chunks, in order, and a counted error naming chunk 3.
            let (messages, errors) = read(&path, &ReadOptions::tolerant());
            assert_eq!(messages.len(), (CHUNKS - 1) * PER_CHUNK, "{at}: {errors:?}");
            assert!(messages == expected, "{at}: not the messages of the other chunks");
            assert!(!errors.is_empty(), "{at}: the damage was not reported");
            for e in &errors {
                assert!(matches!(e, BagError::Corrupt { .. }), "{at}: {e}");
            }
            match &errors[0] {
                BagError::Corrupt { offset, reason, .. } => {
                    assert_eq!(*offset, chunks[2] as u64, "{at}: {reason}");
                    assert!(reason.contains(&format!("damage 1 of {}", errors.len())), "{at}: {reason}");
                }
                e => panic!("{at}: {e}"),
            }
        }
    }
}

#[test]
fn several_damaged_chunks_are_each_counted() {
    let dir = scratch("several");
    let intact = dir.join("intact.mcap");
    write_frames(&intact, Compression::Zstd, true);
    let mut bytes = std::fs::read(&intact).unwrap();
    let chunks = chunk_offsets(&bytes);
    for &i in &[0usize, 7, 19] {
        damage(&mut bytes, chunks[i], Damage::Crc);
    }
    let path = dir.join("damaged.mcap");
    std::fs::write(&path, &bytes).unwrap();
    let (messages, errors) = read(&path, &ReadOptions::tolerant());
    assert_eq!(messages.len(), (CHUNKS - 3) * PER_CHUNK);
    let offsets: Vec<u64> = errors
        .iter()
        .filter_map(|e| match e {
            BagError::Corrupt { offset, reason, .. } if reason.contains("chunk CRC") => Some(*offset),
            _ => None,
        })
        .collect();
    assert_eq!(offsets, [chunks[0] as u64, chunks[7] as u64, chunks[19] as u64], "{errors:?}");
}

/// All messages in one chunk, of incompressible payloads so the compressed stream has many blocks.
fn write_single_chunk(path: &Path, compression: Compression, count: u64) {
    let options = WriterOptions { compression, chunk_size: u64::MAX / 2, ..WriterOptions::default() };
    let mut w = BagWriter::create(path, options).unwrap();
    let a = w.add_topic("/a", "std_msgs/msg/String", "string data\n", &QosProfile::default(), None).unwrap();
    for i in 0..count {
        let mut text = payload(i, 20_000);
        // Less compressible: mix in more state.
        for (k, b) in text.iter_mut().enumerate().skip(8) {
            if k % 4 == 0 {
                *b = b'a' + ((i as usize * 7 + k * 13) % 26) as u8;
            }
        }
        let last = text.len() - 1;
        text[last] = 0;
        w.write(a, BASE + i * 1000, BASE + i * 1000, &text).unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn a_single_chunk_bag_cut_in_the_middle_yields_the_messages_before_the_cut() {
    let dir = scratch("cut");
    for compression in [Compression::Zstd, Compression::Lz4, Compression::None] {
        let intact = dir.join(format!("{compression:?}.mcap"));
        write_single_chunk(&intact, compression, 40);
        let bytes = std::fs::read(&intact).unwrap();
        assert_eq!(chunk_offsets(&bytes).len(), 1, "{compression:?}: one chunk");
        let (all, _) = read(&intact, &ReadOptions::default());
        assert_eq!(all.len(), 40);
        let cut_at = bytes.len() / 2;
        let path = dir.join(format!("{compression:?}_half.mcap"));
        std::fs::write(&path, &bytes[..cut_at]).unwrap();

        // Strict: the cut chunk yields nothing (as before).
        let (strict, strict_errors) = read(&path, &ReadOptions::default());
        assert!(strict.is_empty(), "{compression:?}");
        assert!(matches!(&strict_errors[..], [BagError::Truncated { .. }]), "{strict_errors:?}");

        // Tolerant: the complete messages before the cut, then Truncated.
        let options = ReadOptions { read_cut_chunk: true, ..ReadOptions::default() };
        let (messages, errors) = read(&path, &options);
        assert!(messages.len() >= 10, "{compression:?}: only {} messages before the cut", messages.len());
        assert!(messages.len() < 40, "{compression:?}");
        assert!(messages[..] == all[..messages.len()], "{compression:?}: not a prefix");
        match &errors[..] {
            [BagError::Truncated { reason, .. }] => {
                assert!(reason.contains(&format!("the {} complete messages", messages.len())), "{reason}")
            }
            _ => panic!("{compression:?}: {errors:?}"),
        }
        if compression == Compression::None {
            // Uncompressed: exactly the message records that end before the cut (each is 9 + 22
            // bytes of framing and header plus its payload).
            let complete = all
                .iter()
                .scan(None::<usize>, |end, m| {
                    let start = match *end {
                        Some(e) => e,
                        None => find(&bytes, &m.data).unwrap() - 31,
                    };
                    let stop = start + 31 + m.data.len();
                    *end = Some(stop);
                    Some(stop)
                })
                .take_while(|&stop| stop <= cut_at)
                .count();
            assert_eq!(messages.len(), complete);
        }
    }
}

fn find(haystack: &[u8], needle: &[u8]) -> Option<usize> {
    haystack.windows(needle.len()).position(|w| w == needle)
}
