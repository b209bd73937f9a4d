//! MCAP record framing, `opcode u8 | length u64 | body`, in one place: [`split_prefix`] decodes a
//! record prefix, [`Records`] splits a buffer of records (a decompressed chunk, the summary
//! section) and [`RecordReader`] reads the top-level records of a file in order, with their
//! offsets. All three check every length against the bytes present before using it.
//!
//! This framing (and the record parsing in `records`) is our own rather than the mcap crate's
//! because the crate's record parser reserves memory from a string length it has not checked
//! against the record: one flipped byte asks for 4 GiB, and under a memory limit the process
//! aborts instead of reporting a corrupt record.
//!
//! In a file, every length is checked against the bytes left in the file before anything is
//! allocated, so a cut-off file is recognised without reading to its end and a corrupted length
//! cannot make the reader allocate more than the file holds.

use std::fs::File;
use std::io::{self, BufReader, Read, Seek, SeekFrom};

use super::records::op;

/// Records bigger than this are treated as corrupt: ROS 2 messages cannot exceed 4 GiB (CDR
/// sequence lengths are 32-bit) and writers close chunks long before.
pub(crate) const MAX_RECORD_LEN: u64 = 1 << 32;

/// Opcode and length prefix of every record.
pub(crate) const RECORD_PREFIX_LEN: u64 = 9;

/// Why reading stopped, before it is attributed to a file (see `mcap_file`).
#[derive(Debug)]
pub(crate) enum Damage {
    /// The data runs past the end of the file, or the file continues with unwritten (zero)
    /// space where a record should start: what a crash mid-recording leaves behind.
    Cut {
        offset: u64,
        reason: String,
    },
    /// The bytes are there but wrong.
    Bad {
        offset: u64,
        reason: String,
    },
    /// Valid but not implemented here (e.g. an unknown chunk compression).
    Unsupported {
        reason: String,
    },
    Io(io::Error),
}

impl From<io::Error> for Damage {
    fn from(e: io::Error) -> Self {
        Damage::Io(e)
    }
}

/// Decodes the `opcode u8 | length u64` prefix at the start of `bytes` (at least
/// [`RECORD_PREFIX_LEN`] long).
pub(crate) fn split_prefix(bytes: &[u8]) -> (u8, u64) {
    let mut len_bytes = [0u8; 8];
    len_bytes.copy_from_slice(&bytes[1..RECORD_PREFIX_LEN as usize]);
    (bytes[0], u64::from_le_bytes(len_bytes))
}

/// One record of a buffer, `at` bytes from its start.
pub(crate) struct SliceRecord<'a> {
    pub at: usize,
    pub opcode: u8,
    pub body: &'a [u8],
}

/// Why a buffer of records could not be split further; `at` is where the bad record starts.
#[derive(Debug)]
pub(crate) enum SplitError {
    /// Fewer bytes than a record prefix are left.
    Stray { at: usize, left: usize },
    /// The record's length runs past the end of the buffer.
    Overrun { at: usize, opcode: u8, len: u64 },
    /// Opcode 0 is reserved.
    ZeroOpcode { at: usize },
}

impl SplitError {
    pub fn at(&self) -> usize {
        match self {
            SplitError::Stray { at, .. } | SplitError::Overrun { at, .. } | SplitError::ZeroOpcode { at } => *at,
        }
    }

    /// The reason, naming the buffer (`what`: "chunk", "summary").
    pub fn describe(&self, what: &str) -> String {
        match self {
            SplitError::Stray { left, .. } => format!("{left} stray bytes at the end of the {what}"),
            SplitError::Overrun { opcode, len, .. } => {
                format!("record (opcode {opcode:#04x}) of {len} bytes overruns the {what}")
            }
            SplitError::ZeroOpcode { .. } => format!("invalid opcode 0x00 in the {what}"),
        }
    }
}

/// The records of a buffer in order; after the first error it yields nothing more.
pub(crate) struct Records<'a> {
    data: &'a [u8],
    pos: usize,
}

impl<'a> Records<'a> {
    pub fn new(data: &'a [u8]) -> Self {
        Records { data, pos: 0 }
    }
}

impl<'a> Iterator for Records<'a> {
    type Item = Result<SliceRecord<'a>, SplitError>;

    fn next(&mut self) -> Option<Self::Item> {
        let at = self.pos;
        let left = self.data.len() - at;
        if left == 0 {
            return None;
        }
        // On error, end the iteration.
        self.pos = self.data.len();
        if (left as u64) < RECORD_PREFIX_LEN {
            return Some(Err(SplitError::Stray { at, left }));
        }
        let (opcode, len) = split_prefix(&self.data[at..]);
        if opcode == 0 {
            return Some(Err(SplitError::ZeroOpcode { at }));
        }
        let body_start = at + RECORD_PREFIX_LEN as usize;
        if len > (self.data.len() - body_start) as u64 {
            return Some(Err(SplitError::Overrun { at, opcode, len }));
        }
        let end = body_start + len as usize;
        self.pos = end;
        Some(Ok(SliceRecord { at, opcode, body: &self.data[body_start..end] }))
    }
}

/// One top-level record.
pub(crate) struct RawRecord {
    pub offset: u64,
    pub opcode: u8,
    pub body: Vec<u8>,
    /// A chunk cut off by the end of the file: `body` holds only the bytes that are there (see
    /// [`RecordReader::read_record`] with `allow_cut_chunk`).
    pub cut: bool,
}

/// Longest chunk record prefix [`RecordReader::find_chunk`] inspects: the record prefix, the
/// chunk's fixed fields, a compression name of up to [`MAX_COMPRESSION_NAME`] bytes and the
/// records length.
const CHUNK_HEAD_MAX: usize = RECORD_PREFIX_LEN as usize + 8 + 8 + 8 + 4 + 4 + MAX_COMPRESSION_NAME + 8;
const MAX_COMPRESSION_NAME: usize = 16;

/// Reads records sequentially and keeps the running CRC of the data section.
pub(crate) struct RecordReader {
    file: BufReader<File>,
    pos: u64,
    len: u64,
    /// CRC of every byte read so far; taken when the DataEnd record is reached.
    data_crc: Option<crc32fast::Hasher>,
    /// The CRC of the data section, once DataEnd was read.
    data_section_crc: Option<u32>,
}

impl RecordReader {
    /// Reads and checks the leading magic.
    pub fn open(file: File, len: u64) -> Result<RecordReader, Damage> {
        let mut reader = RecordReader {
            file: BufReader::with_capacity(1 << 16, file),
            pos: 0,
            len,
            data_crc: Some(crc32fast::Hasher::new()),
            data_section_crc: None,
        };
        reader.file.seek(SeekFrom::Start(0))?;
        let magic_len = mcap::MAGIC.len() as u64;
        if len < magic_len {
            return Err(Damage::Cut {
                offset: 0,
                reason: if len == 0 {
                    "the file is empty".into()
                } else {
                    format!("the file is {len} bytes, shorter than the MCAP magic")
                },
            });
        }
        let magic = reader.read_bytes(magic_len)?;
        if magic != mcap::MAGIC {
            return Err(Damage::Bad { offset: 0, reason: "not an MCAP file (bad magic)".into() });
        }
        Ok(reader)
    }

    /// Offset of the next record.
    pub fn position(&self) -> u64 {
        self.pos
    }

    /// The data section CRC computed by this reader, available after DataEnd was returned.
    pub fn data_section_crc(&self) -> Option<u32> {
        self.data_section_crc
    }

    /// The next record, or `None` exactly at the end of the file.
    pub fn next_record(&mut self) -> Result<Option<RawRecord>, Damage> {
        self.read_record(false)
    }

    /// [`RecordReader::next_record`], except that with `allow_cut_chunk` a Chunk record that runs
    /// past the end of the file is returned with `cut` set and the bytes that are there, instead
    /// of as damage.
    pub fn read_record(&mut self, allow_cut_chunk: bool) -> Result<Option<RawRecord>, Damage> {
        let offset = self.pos;
        let left = self.len - self.pos;
        if left == 0 {
            return Ok(None);
        }
        if left < RECORD_PREFIX_LEN {
            return Err(Damage::Cut { offset, reason: format!("the file ends {left} bytes into a record header") });
        }
        let mut prefix = [0u8; RECORD_PREFIX_LEN as usize];
        self.file.read_exact(&mut prefix)?;
        let (opcode, body_len) = split_prefix(&prefix);
        if opcode == op::DATA_END {
            // The data section CRC covers everything before the DataEnd record.
            self.data_section_crc = self.data_crc.take().map(|h| h.finalize());
        }
        if let Some(hasher) = self.data_crc.as_mut() {
            hasher.update(&prefix);
        }
        self.pos += RECORD_PREFIX_LEN;
        if prefix.iter().all(|&b| b == 0) {
            return Err(Damage::Cut {
                offset,
                reason: "zero bytes where a record should start (space the writer never filled)".into(),
            });
        }
        if opcode == 0 {
            return Err(Damage::Bad { offset, reason: "invalid opcode 0x00".into() });
        }
        let left = self.len - self.pos;
        if body_len > left {
            if allow_cut_chunk && opcode == op::CHUNK && body_len <= MAX_RECORD_LEN {
                let body = self.read_bytes(left)?;
                return Ok(Some(RawRecord { offset, opcode, body, cut: true }));
            }
            return Err(Damage::Cut {
                offset,
                reason: format!(
                    "record (opcode {opcode:#04x}) of {body_len} bytes, but the file ends after \
                     {left}"
                ),
            });
        }
        if body_len > MAX_RECORD_LEN {
            return Err(Damage::Bad {
                offset,
                reason: format!("record (opcode {opcode:#04x}) claims {body_len} bytes"),
            });
        }
        let body = self.read_bytes(body_len)?;
        Ok(Some(RawRecord { offset, opcode, body, cut: false }))
    }

    /// Continues reading at `offset` (a record start found by an index or by
    /// [`RecordReader::find_chunk`]). The data section CRC cannot be checked after a jump.
    pub fn seek(&mut self, offset: u64) -> Result<(), Damage> {
        let offset = offset.min(self.len);
        self.file.seek(SeekFrom::Start(offset))?;
        self.pos = offset;
        self.data_crc = None;
        self.data_section_crc = None;
        Ok(())
    }

    /// The first offset at or after `from` where a plausible Chunk record starts: opcode 0x06, a
    /// length that fits the file, start time <= end time, a known compression, and a records
    /// length that ends exactly at the end of the record. Used to go on after damage that broke
    /// the framing when no index says where the next chunk is; whatever is found is still
    /// decoded and CRC-checked like any chunk. Leaves the position unchanged.
    pub fn find_chunk(&mut self, from: u64) -> Result<Option<u64>, Damage> {
        const WINDOW: usize = 1 << 20;
        let saved = self.pos;
        let mut start = from;
        let mut window = Vec::with_capacity(WINDOW + CHUNK_HEAD_MAX);
        let found = loop {
            if start >= self.len {
                break None;
            }
            let n = (self.len - start).min((WINDOW + CHUNK_HEAD_MAX) as u64) as usize;
            window.resize(n, 0);
            self.file.seek(SeekFrom::Start(start))?;
            self.file.read_exact(&mut window)?;
            let candidates = n.min(WINDOW);
            let hit = (0..candidates)
                .filter(|&i| window[i] == op::CHUNK)
                .find(|&i| plausible_chunk(&window[i..], self.len - (start + i as u64)));
            if let Some(i) = hit {
                break Some(start + i as u64);
            }
            start += candidates as u64;
        };
        self.file.seek(SeekFrom::Start(saved))?;
        Ok(found)
    }

    /// After the footer: the closing magic must follow and end the file.
    pub fn expect_end_magic(&mut self) -> Result<(), Damage> {
        let offset = self.pos;
        let magic_len = mcap::MAGIC.len() as u64;
        let left = self.len - self.pos;
        if left < magic_len {
            return Err(Damage::Cut { offset, reason: "the file ends before the closing magic".into() });
        }
        if self.read_bytes(magic_len)? != mcap::MAGIC {
            return Err(Damage::Bad { offset, reason: "bad closing magic after the footer".into() });
        }
        if self.pos != self.len {
            return Err(Damage::Bad {
                offset: self.pos,
                reason: format!("{} bytes after the closing magic", self.len - self.pos),
            });
        }
        Ok(())
    }

    fn read_bytes(&mut self, n: u64) -> Result<Vec<u8>, Damage> {
        // `n` is at most the bytes left in the file, checked by the callers.
        let mut buf = vec![0u8; n as usize];
        self.file.read_exact(&mut buf)?;
        if let Some(hasher) = self.data_crc.as_mut() {
            hasher.update(&buf);
        }
        self.pos += n;
        Ok(buf)
    }
}

/// Whether `head` (the bytes from a candidate record start, `left` bytes before the end of the
/// file) looks like the start of a Chunk record.
fn plausible_chunk(head: &[u8], left: u64) -> bool {
    let fixed = RECORD_PREFIX_LEN as usize + 8 + 8 + 8 + 4;
    if head.len() < fixed + 4 {
        return false;
    }
    let (opcode, body_len) = split_prefix(head);
    let u64_at = |i: usize| u64::from_le_bytes(head[i..i + 8].try_into().unwrap_or([0; 8]));
    if opcode != op::CHUNK || body_len > left - RECORD_PREFIX_LEN.min(left) || body_len > MAX_RECORD_LEN {
        return false;
    }
    let (start_time, end_time) = (u64_at(9), u64_at(17));
    let name_len = u32::from_le_bytes(head[fixed..fixed + 4].try_into().unwrap_or([0; 4])) as usize;
    if start_time > end_time || name_len > MAX_COMPRESSION_NAME || head.len() < fixed + 4 + name_len + 8 {
        return false;
    }
    let name = &head[fixed + 4..fixed + 4 + name_len];
    if !matches!(name, b"" | b"zstd" | b"lz4") {
        return false;
    }
    let records_len = u64_at(fixed + 4 + name_len);
    let header_len = (8 + 8 + 8 + 4 + 4 + name_len + 8) as u64;
    body_len.checked_sub(header_len) == Some(records_len)
}
