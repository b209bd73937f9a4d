//! One opened MCAP file: its catalog, counts and time range (from the summary, or from a scan of
//! files without a usable one), where its messages lie, and any damage found while opening.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use super::catalog::Catalog;
use super::data_section::{finish_summary_section, read_header, walk_record, Block, Walk};
use super::error::{BagError, BagResult};
use super::framing::{Damage, RecordReader};
use super::reader::ReadOptions;
use super::records::op;
use super::summary::read_summary;

#[derive(Clone, Copy, Debug)]
enum DamageKind {
    Truncated,
    Corrupt,
    Unsupported,
}

/// Damage found when the file was opened, re-issued by every stream over it.
#[derive(Clone, Debug)]
pub(crate) struct StoredDamage {
    kind: DamageKind,
    pub offset: u64,
    pub reason: String,
}

impl StoredDamage {
    pub fn to_error(&self, path: &Path) -> BagError {
        let path = path.to_path_buf();
        let reason = self.reason.clone();
        match self.kind {
            DamageKind::Truncated => BagError::Truncated { path, offset: self.offset, reason },
            DamageKind::Corrupt => BagError::Corrupt { path, offset: self.offset, reason },
            DamageKind::Unsupported => BagError::Unsupported { path, reason },
        }
    }
}

/// Attributes reader damage to a file, or turns it into an I/O error. A file that still ends
/// with the MCAP magic was not cut off, so running out of bytes there means a corrupted length,
/// not truncation.
pub(crate) fn classify(damage: Damage, ends_with_magic: bool, path: &Path) -> Result<StoredDamage, BagError> {
    Ok(match damage {
        Damage::Cut { offset, reason } => StoredDamage {
            kind: if ends_with_magic { DamageKind::Corrupt } else { DamageKind::Truncated },
            offset,
            reason,
        },
        Damage::Bad { offset, reason } => StoredDamage { kind: DamageKind::Corrupt, offset, reason },
        Damage::Unsupported { reason } => StoredDamage { kind: DamageKind::Unsupported, offset: 0, reason },
        Damage::Io(e) => return Err(BagError::io(path, e)),
    })
}

/// An opened MCAP file.
pub(crate) struct McapFile {
    pub path: PathBuf,
    pub len: u64,
    pub ends_with_magic: bool,
    /// The Header profile (`ros2` for rosbag2), empty if unreadable.
    pub profile: String,
    pub catalog: Catalog,
    /// Messages per channel id, when the file says or a scan counted them.
    pub channel_counts: Option<BTreeMap<u16, u64>>,
    /// First and last log time, when known and the file has messages.
    pub time_range: Option<(u64, u64)>,
    /// The chunks (and unchunked messages) holding messages, by file offset.
    pub blocks: Vec<Block>,
    /// `suffix_min[i]`: smallest start time of `blocks[i..]`.
    suffix_min: Vec<u64>,
    pub damage: Option<StoredDamage>,
    pub options: ReadOptions,
}

impl McapFile {
    /// Opens and indexes a file. Fails only when it cannot be read at all; damage inside it is
    /// reported by the streams after the intact messages.
    pub fn open(path: &Path, options: &ReadOptions) -> BagResult<McapFile> {
        let io = |e| BagError::io(path, e);
        let mut file = File::open(path).map_err(io)?;
        let len = file.metadata().map_err(io)?.len();
        let ends_with_magic = ends_with_magic(&mut file, len).map_err(io)?;
        let (summary, summary_damage) = match read_summary(&mut file, len) {
            Ok(summary) => (summary, None),
            Err(damage) => (None, Some(classify(damage, ends_with_magic, path)?)),
        };
        let mut out = McapFile {
            path: path.to_path_buf(),
            len,
            ends_with_magic,
            profile: String::new(),
            catalog: Catalog::default(),
            channel_counts: None,
            time_range: None,
            blocks: Vec::new(),
            suffix_min: Vec::new(),
            damage: summary_damage,
            options: *options,
        };
        // The summary is enough when its chunk indexes cover every chunk (unchunked messages
        // would be missing from them).
        let usable = summary.filter(|s| match &s.statistics {
            Some(stats) => {
                stats.message_count == 0 || (s.chunk_indexes > 0 && stats.chunk_count as usize == s.chunk_indexes)
            }
            None => s.chunk_indexes > 0,
        });
        match usable {
            Some(summary) => {
                out.profile = read_profile(&file, len).unwrap_or_default();
                out.catalog = summary.catalog;
                out.channel_counts = summary.statistics.map(|s| s.channel_message_counts);
                out.time_range = summary.time_range;
                out.blocks = summary.blocks;
            }
            None => {
                let scanned = scan(file, len, options, ends_with_magic);
                out.profile = scanned.profile;
                out.catalog = scanned.catalog;
                out.channel_counts = Some(scanned.counts);
                out.time_range = scanned.time_range;
                out.blocks = scanned.blocks;
                if let Some(damage) = scanned.damage {
                    // Damage in the data section comes before any in the summary.
                    out.damage = Some(classify(damage, ends_with_magic, path)?);
                }
            }
        }
        let mut running = u64::MAX;
        out.suffix_min = out
            .blocks
            .iter()
            .rev()
            .map(|b| {
                running = running.min(b.start_time);
                running
            })
            .collect();
        out.suffix_min.reverse();
        Ok(out)
    }

    /// The smallest start time of the blocks from `next_block` on: no message still unread can
    /// be earlier.
    pub fn watermark(&self, next_block: usize) -> u64 {
        self.suffix_min.get(next_block).copied().unwrap_or(u64::MAX)
    }
}

fn ends_with_magic(file: &mut File, len: u64) -> std::io::Result<bool> {
    let magic_len = mcap::MAGIC.len() as u64;
    if len < 2 * magic_len {
        return Ok(false);
    }
    let mut tail = [0u8; 8];
    file.seek(SeekFrom::Start(len - magic_len))?;
    file.read_exact(&mut tail)?;
    Ok(tail == mcap::MAGIC)
}

/// The Header profile of a file whose summary was intact.
fn read_profile(file: &File, len: u64) -> Option<String> {
    let file = file.try_clone().ok()?;
    let mut reader = RecordReader::open(file, len).ok()?;
    read_header(&mut reader).ok()
}

/// Everything a linear pass over the file learns.
struct Scan {
    profile: String,
    catalog: Catalog,
    counts: BTreeMap<u16, u64>,
    time_range: Option<(u64, u64)>,
    blocks: Vec<Block>,
    damage: Option<Damage>,
}

/// Reads the whole file in order, as the stream will: stopping at the first damage, or with
/// [`ReadOptions::skip_damaged_chunks`] going on after it (`damage` is then the first one).
fn scan(file: File, len: u64, options: &ReadOptions, ends_with_magic: bool) -> Scan {
    let mut out = Scan {
        profile: String::new(),
        catalog: Catalog::default(),
        counts: BTreeMap::new(),
        time_range: None,
        blocks: Vec::new(),
        damage: None,
    };
    if let Err(damage) = scan_into(file, len, options, ends_with_magic, &mut out) {
        out.damage.get_or_insert(damage);
    }
    out
}

/// Damage after which reading can go on at a later record: bad bytes, or a record running past
/// the end of a file that still ends with the magic (a corrupted length, not a cut).
pub(crate) fn can_resync(damage: &Damage, ends_with_magic: bool) -> bool {
    match damage {
        Damage::Bad { .. } => true,
        Damage::Cut { .. } => ends_with_magic,
        Damage::Unsupported { .. } | Damage::Io(_) => false,
    }
}

fn scan_into(file: File, len: u64, options: &ReadOptions, ends_with_magic: bool, out: &mut Scan) -> Result<(), Damage> {
    let mut reader = RecordReader::open(file, len)?;
    out.profile = read_header(&mut reader)?;
    loop {
        let offset = reader.position();
        let record = match reader.read_record(options.read_cut_chunk && !ends_with_magic) {
            Ok(Some(record)) => record,
            Ok(None) => {
                return Err(Damage::Cut {
                    offset: reader.position(),
                    reason: "the file ends inside the data section".into(),
                })
            }
            Err(damage) if options.skip_damaged_chunks && can_resync(&damage, ends_with_magic) => {
                // The framing is broken here: go on at the next plausible chunk.
                out.damage.get_or_insert(damage);
                match reader.find_chunk(offset + 1)? {
                    Some(next) => {
                        reader.seek(next)?;
                        continue;
                    }
                    None => return Ok(()),
                }
            }
            Err(damage) => return Err(damage),
        };
        let mut block: Option<Block> = None;
        let walk = walk_record(&record, &reader, &mut out.catalog, options, |_, channel, header, _| {
            *out.counts.entry(channel.id).or_default() += 1;
            let t = header.log_time;
            out.time_range = Some(match out.time_range {
                None => (t, t),
                Some((lo, hi)) => (lo.min(t), hi.max(t)),
            });
            let b = block.get_or_insert(Block { offset: record.offset, start_time: t });
            b.start_time = b.start_time.min(t);
        });
        // Before any error: the messages of a cut chunk were visited.
        out.blocks.extend(block);
        match walk {
            Ok(Walk::Continue) => {}
            Ok(Walk::DataEnd) => return finish_summary_section(&mut reader),
            Ok(Walk::Footer) => return reader.expect_end_magic(),
            Err(damage)
                if options.skip_damaged_chunks
                    && !record.cut
                    && matches!(record.opcode, op::CHUNK | op::MESSAGE)
                    && can_resync(&damage, ends_with_magic) =>
            {
                // The record's framing was intact: go on with the next one.
                out.damage.get_or_insert(damage);
            }
            Err(damage) => return Err(damage),
        }
    }
}
