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
use super::mcap_file::{can_resync, classify, McapFile, StoredDamage};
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

/// Where reading goes on after damage (with `ReadOptions::skip_damaged_chunks`).
enum Resume {
    /// Nowhere: the damage ends the file.
    Stop,
    /// The record at this offset was damaged inside but framed correctly: the next record follows.
    After(u64),
    /// The framing is broken from this offset on: go on at the next indexed block after it.
    From(u64),
    /// An indexed block was skipped over (a length before it was wrong): go back to it.
    At(u64),
}

struct Failure {
    damage: Damage,
    resume: Resume,
}

impl Failure {
    fn stop(damage: impl Into<Damage>) -> Self {
        Failure { damage: damage.into(), resume: Resume::Stop }
    }
}

/// The messages of one file in log-time order (ties in file order), then its damage if any.
pub(crate) struct FileStream<'a> {
    file: &'a McapFile,
    /// Opened on first use, so a file that cannot be read reports through `take_errors`.
    reader: Option<RecordReader>,
    catalog: Catalog,
    heap: BinaryHeap<Reverse<Pending>>,
    /// The first of `file.blocks` not read yet.
    next_block: usize,
    done: bool,
    /// Damage found by this stream, in file order (more than one only when skipping).
    damages: Vec<StoredDamage>,
    /// An I/O error that ended the stream.
    fatal: Option<BagError>,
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
            damages: Vec::new(),
            fatal: None,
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
            if let Err(failure) = self.advance(wanted) {
                let file = self.file;
                let skip = file.options.skip_damaged_chunks && can_resync(&failure.damage, file.ends_with_magic);
                match classify(failure.damage, file.ends_with_magic, &file.path) {
                    Ok(stored) => self.damages.push(stored),
                    Err(io) => {
                        self.fatal = Some(io);
                        self.done = true;
                        continue;
                    }
                }
                let resumed = skip
                    && self.resume(failure.resume).unwrap_or_else(|damage| {
                        if let Ok(stored) = classify(damage, file.ends_with_magic, &file.path) {
                            self.damages.push(stored);
                        }
                        false
                    });
                if !resumed {
                    self.done = true;
                }
            }
        }
    }

    /// Positions the reader after damage; false if nothing readable is left.
    fn resume(&mut self, resume: Resume) -> Result<bool, Damage> {
        let blocks = &self.file.blocks;
        let Some(reader) = self.reader.as_mut() else { return Ok(false) };
        match resume {
            Resume::Stop => Ok(false),
            Resume::After(failed) => {
                while blocks.get(self.next_block).is_some_and(|b| b.offset <= failed) {
                    self.next_block += 1;
                }
                Ok(true)
            }
            Resume::From(from) => {
                while blocks.get(self.next_block).is_some_and(|b| b.offset < from) {
                    self.next_block += 1;
                }
                // The blocks come from the summary's chunk index or from the scan, which went on
                // past the same damage: no block means nothing readable is left.
                match blocks.get(self.next_block) {
                    Some(block) => {
                        reader.seek(block.offset)?;
                        Ok(true)
                    }
                    None => Ok(false),
                }
            }
            Resume::At(offset) => {
                reader.seek(offset)?;
                Ok(true)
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
    /// With `ReadOptions::skip_damaged_chunks`, every damage the stream went past, counted.
    pub fn take_errors(&mut self) -> Vec<BagError> {
        if self.reported {
            return Vec::new();
        }
        self.reported = true;
        let path = &self.file.path;
        let mut damages = std::mem::take(&mut self.damages);
        if damages.is_empty() {
            damages.extend(self.file.damage.clone());
        }
        let count = damages.len();
        let mut out: Vec<BagError> = damages
            .into_iter()
            .enumerate()
            .map(|(i, mut d)| {
                if self.file.options.skip_damaged_chunks {
                    d.reason =
                        format!("{} (damage {} of {count} in this file; reading went on after it)", d.reason, i + 1);
                }
                d.to_error(path)
            })
            .collect();
        out.extend(self.fatal.take());
        out
    }

    /// Handles the next record; sets `done` at the end of the data section.
    fn advance(&mut self, wanted: Option<&BTreeSet<String>>) -> Result<(), Failure> {
        let reader = match self.reader.take() {
            Some(reader) => reader,
            None => {
                let file = File::open(&self.file.path).map_err(Failure::stop)?;
                let mut reader = RecordReader::open(file, self.file.len).map_err(Failure::stop)?;
                read_header(&mut reader).map_err(Failure::stop)?;
                reader
            }
        };
        let options = self.file.options;
        let reader = self.reader.insert(reader);
        let offset = reader.position();
        let record = match reader.read_record(options.read_cut_chunk && !self.file.ends_with_magic) {
            Ok(Some(record)) => record,
            Ok(None) => {
                return Err(Failure::stop(Damage::Cut {
                    offset: reader.position(),
                    reason: "the file ends inside the data section".into(),
                }))
            }
            Err(damage) => return Err(Failure { damage, resume: Resume::From(offset + 1) }),
        };
        if let Err(damage) = check_block(self.file, self.next_block, Some(&record)) {
            let listed = self.file.blocks[self.next_block].offset;
            let resume = if listed < record.offset { Resume::At(listed) } else { Resume::From(listed + 1) };
            return Err(Failure { damage, resume });
        }
        let heap = &mut self.heap;
        let walk = walk_record(&record, reader, &mut self.catalog, &options, |index, channel, h, data| {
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
        });
        let walk = walk.map_err(|damage| {
            let framed = !record.cut && record.opcode != op::DATA_END;
            Failure { damage, resume: if framed { Resume::After(record.offset) } else { Resume::Stop } }
        })?;
        if self.file.blocks.get(self.next_block).is_some_and(|b| b.offset == record.offset) {
            self.next_block += 1;
        }
        match walk {
            Walk::Continue => return Ok(()),
            Walk::DataEnd => {}
            Walk::Footer => reader.expect_end_magic().map_err(Failure::stop)?,
        }
        if let Err(damage) = check_block(self.file, self.next_block, None) {
            let listed = self.file.blocks[self.next_block].offset;
            return Err(Failure { damage, resume: Resume::At(listed) });
        }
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
