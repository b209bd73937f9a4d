//! The top-level record stream of one MCAP file: magic, then `opcode u8 | length u64 | body`
//! records, read in file order with their offsets.
//!
//! Every length is checked against the bytes left in the file before anything is allocated, so
//! a cut-off file is recognised without reading to its end and a corrupted length cannot make
//! the reader allocate more than the file holds.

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

/// One top-level record.
pub(crate) struct RawRecord {
    pub offset: u64,
    pub opcode: u8,
    pub body: Vec<u8>,
}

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
        let opcode = prefix[0];
        let mut len_bytes = [0u8; 8];
        len_bytes.copy_from_slice(&prefix[1..]);
        let body_len = u64::from_le_bytes(len_bytes);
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
        Ok(Some(RawRecord { offset, opcode, body }))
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
