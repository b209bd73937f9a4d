//! Standing fuzz-style guarantees, run by `cargo test` for a bounded number of cases with fixed
//! seeds (a few seconds in release):
//!
//! - The MCAP reader, seeded with the sample bags in `bags/` and small bags written here, under
//!   random bit flips, truncations, overwritten length fields and random 32-bit words, with the
//!   default (strict) and the tolerant options: it never panics, every error is a typed one, and
//!   it never allocates more than `3 * max_chunk_size + 2 * file size + 8 MiB` at once (the bound
//!   `ReadOptions` documents: one decompressed chunk, the messages taken from it, the compressed
//!   record, the heap of one file).
//! - CDR decoding of every message type in `sssmnet_msgs`, under the same kinds of damage: it
//!   never panics and never allocates more than `32 * input length + 64 KiB` (sequence counts are
//!   checked against the bytes left before anything is reserved).
//!
//! Allocations are counted by this binary's global allocator; the two tests take turns. A longer,
//! coverage-guided run: `msgs/fuzz/` (cargo-fuzz, not part of the workspace).

mod alloc_counter;
mod bag_common;
mod common;

use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use alloc_counter::peak_of;
use common::{for_each_type, Noise, PerType, Sample};
use sssmnet_msgs::bag::{BagError, BagReader, BagWriter, Compression, QosProfile, ReadOptions, WriterOptions};

static TURN: Mutex<()> = Mutex::new(());

/// Runs `f`, returning its result and the most it had allocated at once; a panic fails with `what`.
fn guarded<T>(what: &dyn Fn() -> String, f: impl FnOnce() -> T) -> (T, usize) {
    peak_of(|| std::panic::catch_unwind(AssertUnwindSafe(f)).unwrap_or_else(|_| panic!("{}: panicked", what())))
}

const MIB: usize = 1 << 20;

/// Record starts of an intact MCAP file (top level), and of the records inside its uncompressed
/// chunks.
fn record_starts(bytes: &[u8]) -> Vec<usize> {
    let mut out = Vec::new();
    let mut pos = 8;
    while pos + 9 <= bytes.len() {
        let opcode = bytes[pos];
        let len = u64::from_le_bytes(bytes[pos + 1..pos + 9].try_into().unwrap()) as usize;
        out.push(pos);
        if opcode == 0x06 {
            // Chunk: 8 + 8 + 8 + 4, compression string, records length, records.
            let c = pos + 9 + 28;
            let name_len = u32::from_le_bytes(bytes[c..c + 4].try_into().unwrap()) as usize;
            if name_len == 0 {
                let start = c + 4 + 8;
                let mut inner = start;
                while inner + 9 <= pos + 9 + len {
                    out.push(inner);
                    inner += 9 + u64::from_le_bytes(bytes[inner + 1..inner + 9].try_into().unwrap()) as usize;
                }
            }
        }
        if opcode == 0x02 || pos + 9 + len > bytes.len() {
            break;
        }
        pos += 9 + len;
    }
    out
}

/// The largest declared uncompressed chunk size of an intact file.
fn largest_chunk(bytes: &[u8]) -> usize {
    let mut largest = 0;
    let mut pos = 8;
    while pos + 9 <= bytes.len() {
        let opcode = bytes[pos];
        let len = u64::from_le_bytes(bytes[pos + 1..pos + 9].try_into().unwrap()) as usize;
        if opcode == 0x06 {
            let size = u64::from_le_bytes(bytes[pos + 9 + 16..pos + 9 + 24].try_into().unwrap()) as usize;
            largest = largest.max(size);
        }
        if opcode == 0x02 {
            break;
        }
        pos += 9 + len;
    }
    largest
}

fn mutate(noise: &mut Noise, good: &[u8], starts: &[usize]) -> (String, Vec<u8>) {
    let mut bytes = good.to_vec();
    let len = bytes.len();
    let what = match noise.below(5) {
        0 => {
            let n = 1 + noise.below(8);
            for _ in 0..n {
                let at = noise.below(len);
                bytes[at] ^= 1 << noise.below(8);
            }
            format!("{n} bit flips")
        }
        1 => {
            let cut = noise.below(len);
            bytes.truncate(cut);
            format!("cut at {cut}")
        }
        2 => {
            // A record's length field: huge, zero, or a little off.
            let start = starts[noise.below(starts.len())];
            let old = u64::from_le_bytes(bytes[start + 1..start + 9].try_into().unwrap());
            let new = match noise.below(4) {
                0 => u64::MAX - noise.below(16) as u64,
                1 => 0,
                2 => old.wrapping_add(1 + noise.below(64) as u64),
                _ => old.saturating_sub(1 + noise.below(64) as u64),
            };
            bytes[start + 1..start + 9].copy_from_slice(&new.to_le_bytes());
            format!("length of the record at {start}: {old} -> {new}")
        }
        3 => {
            // A 32-bit word (string and map lengths are u32): huge or random.
            let at = noise.below(len.saturating_sub(4));
            let word = if noise.below(2) == 0 { u32::MAX - noise.below(16) as u32 } else { noise.next() as u32 };
            bytes[at..at + 4].copy_from_slice(&word.to_le_bytes());
            format!("u32 {word:#x} at {at}")
        }
        _ => {
            let at = noise.below(len);
            let n = noise.below(64).min(len - at);
            for b in &mut bytes[at..at + n] {
                *b = noise.next() as u8;
            }
            format!("{n} random bytes at {at}")
        }
    };
    (what, bytes)
}

fn write_small(path: &Path, compression: Compression) {
    let options = WriterOptions { compression, chunk_size: 2000, ..WriterOptions::default() };
    let mut w = BagWriter::create(path, options).unwrap();
    let a = w.add_topic("/a", "std_msgs/msg/String", "string data\n", &QosProfile::default(), None).unwrap();
    let b = w.add_topic("/b", "std_msgs/msg/String", "string data\n", &QosProfile::sensor_data(), None).unwrap();
    for i in 0..30u64 {
        let text: String = (0..(50 + i * 31 % 400)).map(|k| char::from(b'a' + ((i + k) % 26) as u8)).collect();
        w.write(if i % 3 == 0 { b } else { a }, 1000 + i, 1000 + i, &bag_common::string_cdr(&text)).unwrap();
    }
    w.finish().unwrap();
}

fn seeds(dir: &Path) -> Vec<(String, Vec<u8>, usize)> {
    let mut out = Vec::new();
    let bags = Path::new(env!("CARGO_MANIFEST_DIR")).join("../bags");
    // (file, cases): the big single-chunk Motorcycle bag costs ~0.1 s a read.
    for (name, cases) in [("motorcycle.mcap", 4), ("middlebury_dev_a.mcap", 8), ("middlebury_dev_b.mcap", 8)] {
        let path = bags.join(name);
        assert!(path.is_file(), "{} is missing", path.display());
        out.push((name.to_string(), std::fs::read(&path).unwrap(), cases));
    }
    for compression in [Compression::Zstd, Compression::Lz4, Compression::None] {
        let path = dir.join(format!("small_{compression:?}.mcap"));
        write_small(&path, compression);
        out.push((format!("small {compression:?}"), std::fs::read(&path).unwrap(), 250));
    }
    out
}

#[test]
fn mcap_reader_survives_damage_with_bounded_memory() {
    let _turn = TURN.lock().unwrap_or_else(|e| e.into_inner());
    let dir: PathBuf = bag_common::fresh_dir("fuzz");
    let scratch = dir.join("case.mcap");
    let mut noise = Noise(0x005e_ed0f_ba95);
    for (name, good, cases) in seeds(&dir) {
        let starts = record_starts(&good);
        let max_chunk_size = (2 * largest_chunk(&good)).max(MIB) as u64;
        for case in 0..cases {
            let (what, bytes) = mutate(&mut noise, &good, &starts);
            let options = if case % 2 == 0 {
                ReadOptions { max_chunk_size, ..ReadOptions::default() }
            } else {
                ReadOptions { max_chunk_size, ..ReadOptions::tolerant() }
            };
            std::fs::write(&scratch, &bytes).unwrap();
            let label = || format!("{name} case {case} ({what}, {options:?})");
            let (result, peak) = guarded(&label, || {
                let bag = BagReader::open_with(&scratch, &options)?;
                let mut messages = 0usize;
                let mut errors = Vec::new();
                for item in bag.messages() {
                    match item {
                        Ok(_) => messages += 1,
                        Err(e) => errors.push(e),
                    }
                }
                Ok::<_, BagError>((messages, errors))
            });
            let bound = 3 * max_chunk_size as usize + 2 * bytes.len() + 8 * MIB;
            assert!(peak <= bound, "{}: allocated {peak} bytes at once, bound {bound}", label());
            match result {
                Ok((_, errors)) => {
                    for e in errors {
                        assert!(
                            matches!(
                                e,
                                BagError::Truncated { .. } | BagError::Corrupt { .. } | BagError::Unsupported { .. }
                            ),
                            "{}: {e}",
                            label()
                        );
                    }
                }
                // Refused at open: a garbled rosbag2 QoS string or metadata.
                Err(BagError::Metadata { .. }) => {}
                Err(e) => panic!("{}: open failed with {e}", label()),
            }
        }
    }
}

struct CdrFuzz {
    cases: usize,
}

impl PerType for CdrFuzz {
    fn check<T: Sample>(&mut self, samples: Vec<T>) {
        let mut noise = Noise(0xcd0f_0a55 ^ T::TYPE_NAME.len() as u64);
        for msg in samples {
            let good = msg.encode();
            let starts: Vec<usize> = (4..good.len().saturating_sub(3)).step_by(4).collect();
            for case in 0..self.cases {
                let mut bad = good.clone();
                let what = match noise.below(4) {
                    0 => {
                        for _ in 0..1 + noise.below(6) {
                            let at = 4 + noise.below(bad.len() - 4);
                            bad[at] ^= 1 << noise.below(8);
                        }
                        "bit flips".to_string()
                    }
                    1 => {
                        bad.truncate(noise.below(bad.len()));
                        format!("cut at {}", bad.len())
                    }
                    2 if !starts.is_empty() => {
                        // An aligned u32 (counts and string lengths are): huge, or a bit too big.
                        let at = starts[noise.below(starts.len())];
                        let word = match noise.below(3) {
                            0 => u32::MAX - noise.below(8) as u32,
                            1 => (bad.len() - at) as u32 + noise.below(16) as u32,
                            _ => noise.next() as u32,
                        };
                        bad[at..at + 4].copy_from_slice(&word.to_le_bytes());
                        format!("u32 {word:#x} at {at}")
                    }
                    _ => {
                        let extra = noise.below(256);
                        bad.extend((0..extra).map(|_| noise.next() as u8));
                        let at = 4 + noise.below(bad.len() - 4);
                        bad[at] = noise.next() as u8;
                        format!("{extra} noise bytes appended, byte {at} replaced")
                    }
                };
                let label = || format!("{} case {case} ({what})", T::TYPE_NAME);
                let (_, peak) = guarded(&label, || T::decode(&bad).map(|m| std::mem::size_of_val(&m)));
                let bound = 32 * bad.len() + 64 * 1024;
                assert!(peak <= bound, "{}: allocated {peak} bytes for {} input bytes", label(), bad.len());
            }
        }
    }
}

#[test]
fn cdr_decoding_of_every_type_survives_damage_with_bounded_memory() {
    let _turn = TURN.lock().unwrap_or_else(|e| e.into_inner());
    for_each_type(&mut CdrFuzz { cases: 3000 });
}
