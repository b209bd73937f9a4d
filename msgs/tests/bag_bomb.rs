//! Decompression bombs: a bag of a few hundred KB whose chunk expands to 1 GiB (zstd) or 128 MiB
//! (lz4) is a `Corrupt` error for that chunk, and reading it allocates a bounded amount: the
//! declared size is refused above `ReadOptions::max_chunk_size` (default 256 MiB) before anything
//! is decompressed, and a chunk that produces more than it declares is stopped one byte past its
//! declaration. With `ReadOptions::tolerant()` the chunks around the bomb are still read.
//!
//! Allocations are counted by this test binary's global allocator (the Rust side: buffers and
//! messages; zstd's own window is allocated by the C library and is bounded separately, by the
//! decoder's window limit: `max_chunk_size` or zstd's default 128 MiB, whichever is larger). On
//! Linux the peak resident size of the whole process is checked too.

use std::io::Write;
use std::path::{Path, PathBuf};

mod alloc_counter;

use alloc_counter::peak_of;
use sssmnet_msgs::bag::{BagError, BagReader, ReadOptions, DEFAULT_MAX_CHUNK_SIZE};

const MIB: usize = 1 << 20;

fn record(out: &mut Vec<u8>, opcode: u8, body: &[u8]) {
    out.push(opcode);
    out.extend_from_slice(&(body.len() as u64).to_le_bytes());
    out.extend_from_slice(body);
}

fn string(out: &mut Vec<u8>, s: &str) {
    out.extend_from_slice(&(s.len() as u32).to_le_bytes());
    out.extend_from_slice(s.as_bytes());
}

fn chunk(out: &mut Vec<u8>, time: u64, declared: u64, compression: &str, records: &[u8]) {
    let mut body = Vec::new();
    body.extend_from_slice(&time.to_le_bytes());
    body.extend_from_slice(&time.to_le_bytes());
    body.extend_from_slice(&declared.to_le_bytes());
    body.extend_from_slice(&0u32.to_le_bytes()); // no CRC: the size checks alone must stop it
    string(&mut body, compression);
    body.extend_from_slice(&(records.len() as u64).to_le_bytes());
    body.extend_from_slice(records);
    record(out, 0x06, &body);
}

/// An uncompressed chunk with the schema, the channel and one message at `time`.
fn good_chunk(out: &mut Vec<u8>, time: u64) {
    let mut records = Vec::new();
    let mut schema = 1u16.to_le_bytes().to_vec();
    string(&mut schema, "std_msgs/msg/String");
    string(&mut schema, "ros2msg");
    string(&mut schema, "string data\n");
    record(&mut records, 0x03, &schema);
    let mut channel = 1u16.to_le_bytes().to_vec();
    channel.extend_from_slice(&1u16.to_le_bytes());
    string(&mut channel, "/a");
    string(&mut channel, "cdr");
    channel.extend_from_slice(&0u32.to_le_bytes());
    record(&mut records, 0x04, &channel);
    let mut message = 1u16.to_le_bytes().to_vec();
    message.extend_from_slice(&0u32.to_le_bytes());
    message.extend_from_slice(&time.to_le_bytes());
    message.extend_from_slice(&time.to_le_bytes());
    message.extend_from_slice(&[0, 1, 0, 0, 3, 0, 0, 0, b'h', b'i', 0]);
    record(&mut records, 0x05, &message);
    chunk(out, time, records.len() as u64, "", &records);
}

/// A complete MCAP file (no summary): a good chunk, the bomb, a good chunk.
fn bag(path: &Path, declared: u64, compression: &str, compressed: &[u8]) {
    let mut out = mcap::MAGIC.to_vec();
    let mut header = Vec::new();
    string(&mut header, "ros2");
    string(&mut header, "bomb");
    record(&mut out, 0x01, &header);
    good_chunk(&mut out, 1);
    chunk(&mut out, 2, declared, compression, compressed);
    good_chunk(&mut out, 3);
    record(&mut out, 0x0F, &0u32.to_le_bytes());
    record(&mut out, 0x02, &[0u8; 20]);
    out.extend_from_slice(mcap::MAGIC);
    std::fs::write(path, out).unwrap();
}

/// `n` zero bytes, compressed without ever holding them.
fn zeros_zstd(n: usize) -> Vec<u8> {
    let mut e = zstd::stream::write::Encoder::new(Vec::new(), 1).unwrap();
    let block = vec![0u8; MIB];
    for _ in 0..n / MIB {
        e.write_all(&block).unwrap();
    }
    e.finish().unwrap()
}

fn zeros_lz4(n: usize) -> Vec<u8> {
    let mut e = lz4::EncoderBuilder::new().level(1).build(Vec::new()).unwrap();
    let block = vec![0u8; MIB];
    for _ in 0..n / MIB {
        e.write_all(&block).unwrap();
    }
    let (out, result) = e.finish();
    result.unwrap();
    out
}

fn dir() -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("bag").join("bomb");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Reads everything; returns the messages' times and the errors.
fn read(path: &Path, options: &ReadOptions) -> (Vec<u64>, Vec<BagError>) {
    let bag = BagReader::open_with(path, options).unwrap();
    let (mut times, mut errors) = (Vec::new(), Vec::new());
    for item in bag.messages() {
        match item {
            Ok(m) => times.push(m.log_time),
            Err(e) => errors.push(e),
        }
    }
    (times, errors)
}

#[cfg(target_os = "linux")]
fn peak_rss() -> Option<usize> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: usize = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// (name, declared size, compression, data, options, what the error says, allowed peak)
type Case<'a> = (&'a str, u64, &'a str, &'a [u8], ReadOptions, &'a str, usize);

#[test]
fn decompression_bombs_are_refused_with_bounded_memory() {
    assert_eq!(DEFAULT_MAX_CHUNK_SIZE, 256 << 20);
    let dir = dir();
    let gib = 1usize << 30;
    let zstd_bomb = zeros_zstd(gib);
    let lz4_bomb = zeros_lz4(128 * MIB);
    assert!(zstd_bomb.len() < 300_000, "zstd bomb is {} bytes", zstd_bomb.len());
    assert!(lz4_bomb.len() < 800_000, "lz4 bomb is {} bytes", lz4_bomb.len());

    let small = ReadOptions { max_chunk_size: 16 << 20, ..ReadOptions::default() };
    let cases: Vec<Case> = vec![
        // The case: 1 GiB declared truthfully; refused by the default cap unread.
        (
            "zstd 1 GiB, declared",
            gib as u64,
            "zstd",
            &zstd_bomb,
            ReadOptions::default(),
            "more than the reader's limit",
            4 * MIB,
        ),
        // A lying header: 1 MiB declared, 1 GiB inside. Stopped after 1 MiB + 1 byte.
        (
            "zstd 1 GiB, declared 1 MiB",
            MIB as u64,
            "zstd",
            &zstd_bomb,
            ReadOptions::default(),
            "more than the 1048576 bytes",
            6 * MIB,
        ),
        // A lying header claiming 0 bytes.
        ("zstd 1 GiB, declared 0", 0, "zstd", &zstd_bomb, ReadOptions::default(), "more than the 0 bytes", 4 * MIB),
        ("lz4 128 MiB, declared", 128 << 20, "lz4", &lz4_bomb, small, "more than the reader's limit", 4 * MIB),
        (
            "lz4 128 MiB, declared 2 MiB",
            2 << 20,
            "lz4",
            &lz4_bomb,
            ReadOptions::default(),
            "more than the 2097152 bytes",
            10 * MIB,
        ),
        (
            "lz4 128 MiB, declared 1 GiB",
            gib as u64,
            "lz4",
            &lz4_bomb,
            ReadOptions::default(),
            "more than the reader's limit",
            4 * MIB,
        ),
    ];
    for (name, declared, compression, data, options, says, allowed) in cases {
        let path = dir.join(format!("{}.mcap", name.replace([' ', ','], "_")));
        bag(&path, declared, compression, data);
        for tolerant in [false, true] {
            let options = ReadOptions { skip_damaged_chunks: tolerant, read_cut_chunk: tolerant, ..options };
            let ((times, errors), peak) = peak_of(|| read(&path, &options));
            let at = format!("{name} (tolerant: {tolerant})");
            assert!(peak <= allowed, "{at}: allocated {peak} bytes at the peak, allowed {allowed}");
            match &errors[..] {
                [BagError::Corrupt { reason, .. }] => assert!(reason.contains(says), "{at}: {reason}"),
                _ => panic!("{at}: {errors:?}"),
            }
            // The chunk before the bomb always, the one after it when skipping damage.
            let expected: &[u64] = if tolerant { &[1, 3] } else { &[1] };
            assert_eq!(times, expected, "{at}");
        }
    }
    #[cfg(target_os = "linux")]
    if let Some(rss) = peak_rss() {
        assert!(rss < 256 * MIB, "peak resident size {} MiB", rss / MIB);
    }
}
