//! The messages of one MCAP file in log-time order.
//!
//! The stream reads the data section front to back, so everything it hands out has passed the
//! chunk CRC (and, at the end, the data section CRC). Messages wait in a heap until no unread
//! part of the file can hold an earlier one: the watermark is the smallest start time of the
//! blocks not read yet, known from the summary's chunk indexes or from the scan. For the usual
//! file, chunks in time order, the heap holds one chunk.

use std::cmp::{Ordering, Reverse};
use std::collections::{BTreeSet, BinaryHeap};
use std::fs::File;
use std::sync::Arc;

use super::catalog::{Catalog, ChannelInfo};
use super::data_section::{read_header, walk_record, Walk};
use super::error::BagError;
use super::framing::{Damage, RawRecord, RecordReader};
use super::mcap_file::{classify, McapFile};
use super::records::op;

/// A message waiting in a stream's heap, ordered by log time, then file position.
pub(crate) struct Pending {
    pub log_time: u64,
    offset: u64,
    index: u32,
    pub publish_time: u64,
    pub channel: Arc<ChannelInfo>,
    pub data: Vec<u8>,
}

impl Pending {
    fn key(&self) -> (u64, u64, u32) {
        (self.log_time, self.offset, self.index)
    }
}

impl PartialEq for Pending {
    fn eq(&self, other: &Self) -> bool {
        self.key() == other.key()
    }
}

impl Eq for Pending {}

impl PartialOrd for Pending {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Pending {
    fn cmp(&self, other: &Self) -> Ordering {
        self.key().cmp(&other.key())
    }
}

/// The messages of one file in log-time order (ties in file order), then its damage if any.
pub(crate) struct FileStream<'a> {
    file: &'a McapFile,
    /// Opened on first use, so a file that cannot be read reports through `take_error`.
    reader: Option<RecordReader>,
    catalog: Catalog,
    heap: BinaryHeap<Reverse<Pending>>,
    /// The first of `file.blocks` not read yet.
    next_block: usize,
    done: bool,
    error: Option<BagError>,
    reported: bool,
}

impl<'a> FileStream<'a> {
    pub fn new(file: &'a McapFile) -> Self {
        FileStream {
            file,
            reader: None,
            catalog: file.catalog.clone(),
            heap: BinaryHeap::new(),
            next_block: 0,
            done: false,
            error: None,
            reported: false,
        }
    }

    /// Reads until the earliest remaining message is known (true) or none is left (false).
    /// `wanted`: topics to keep, `None` for all.
    pub fn ready(&mut self, wanted: Option<&BTreeSet<String>>) -> bool {
        loop {
            match self.heap.peek() {
                Some(Reverse(top)) if self.done || top.log_time <= self.file.watermark(self.next_block) => return true,
                None if self.done => return false,
                _ => {}
            }
            if let Err(damage) = self.advance(wanted) {
                self.done = true;
                let path = &self.file.path;
                self.error = Some(match classify(damage, self.file.ends_with_magic, path) {
                    Ok(stored) => stored.to_error(path),
                    Err(io) => io,
                });
            }
        }
    }

    /// Log time of the earliest remaining message; call after `ready` returned true.
    pub fn peek_time(&self) -> Option<u64> {
        self.heap.peek().map(|Reverse(p)| p.log_time)
    }

    pub fn pop(&mut self) -> Option<Pending> {
        self.heap.pop().map(|Reverse(p)| p)
    }

    /// After the last message: the damage that ended the stream or was found on opening, once.
    pub fn take_error(&mut self) -> Option<BagError> {
        if self.reported {
            return None;
        }
        self.reported = true;
        let path = &self.file.path;
        self.error.take().or_else(|| self.file.damage.as_ref().map(|d| d.to_error(path)))
    }

    /// Handles the next record; sets `done` at the end of the data section.
    fn advance(&mut self, wanted: Option<&BTreeSet<String>>) -> Result<(), Damage> {
        let reader = match self.reader.take() {
            Some(reader) => reader,
            None => {
                let file = File::open(&self.file.path)?;
                let mut reader = RecordReader::open(file, self.file.len)?;
                read_header(&mut reader)?;
                reader
            }
        };
        let reader = self.reader.insert(reader);
        let Some(record) = reader.next_record()? else {
            return Err(Damage::Cut {
                offset: reader.position(),
                reason: "the file ends inside the data section".into(),
            });
        };
        check_block(self.file, self.next_block, Some(&record))?;
        let heap = &mut self.heap;
        let walk = walk_record(&record, reader, &mut self.catalog, |index, channel, h, data| {
            if wanted.is_none_or(|w| w.contains(&channel.topic)) {
                heap.push(Reverse(Pending {
                    log_time: h.log_time,
                    offset: record.offset,
                    index,
                    publish_time: h.publish_time,
                    channel: channel.clone(),
                    data: data.to_vec(),
                }));
            }
        })?;
        if self.file.blocks.get(self.next_block).is_some_and(|b| b.offset == record.offset) {
            self.next_block += 1;
        }
        match walk {
            Walk::Continue => return Ok(()),
            Walk::DataEnd => {}
            Walk::Footer => reader.expect_end_magic()?,
        }
        check_block(self.file, self.next_block, None)?;
        self.done = true;
        Ok(())
    }
}

/// Every indexed block must be read where the index puts it: a chunk whose opcode or length was
/// damaged would otherwise be skipped like an unknown record, leaving a silent gap. `record`:
/// the record about to be handled, `None` at the end of the data section.
fn check_block(file: &McapFile, next_block: usize, record: Option<&RawRecord>) -> Result<(), Damage> {
    let Some(block) = file.blocks.get(next_block) else {
        return Ok(());
    };
    let listed = block.offset;
    let reason = match record {
        None => format!("the summary lists a chunk at byte {listed} that was never reached"),
        Some(r) if listed < r.offset => {
            format!("the summary lists a chunk at byte {listed}, but no record starts there")
        }
        Some(r) if listed == r.offset && !matches!(r.opcode, op::CHUNK | op::MESSAGE) => {
            format!("the summary lists a chunk at byte {listed}, but the record there has opcode {:#04x}", r.opcode)
        }
        Some(_) => return Ok(()),
    };
    Err(Damage::Bad { offset: listed, reason })
}
