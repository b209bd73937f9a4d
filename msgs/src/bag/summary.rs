//! The footer and summary section at the end of an MCAP file: schemas, channels, statistics and
//! chunk indexes, so a complete file needs no scan. Checked against the summary CRC.

use std::fs::File;
use std::io::{Read, Seek, SeekFrom};

use super::catalog::Catalog;
use super::data_section::Block;
use super::framing::{Damage, Records, RECORD_PREFIX_LEN};
use super::records::{self, op};

/// Larger summary sections are taken for a damaged footer.
const MAX_SUMMARY_LEN: u64 = 1 << 30;

/// What the footer and summary section at the end of the file say.
pub(crate) struct Summary {
    pub catalog: Catalog,
    pub blocks: Vec<Block>,
    pub statistics: Option<records::Statistics>,
    pub chunk_indexes: usize,
    pub time_range: Option<(u64, u64)>,
}

/// Reads the footer and, if there is one, the summary. `Ok(None)`: no footer or no summary.
pub(crate) fn read_summary(file: &mut File, len: u64) -> Result<Option<Summary>, Damage> {
    let magic_len = mcap::MAGIC.len() as u64;
    let footer_len = RECORD_PREFIX_LEN + records::FOOTER_BODY_LEN;
    if len < 2 * magic_len + footer_len {
        return Ok(None);
    }
    let footer_pos = len - magic_len - footer_len;
    let mut tail = vec![0u8; (footer_len + magic_len) as usize];
    file.seek(SeekFrom::Start(footer_pos))?;
    file.read_exact(&mut tail)?;
    let (footer_record, magic) = tail.split_at(footer_len as usize);
    let expected_prefix = {
        let mut p = vec![op::FOOTER];
        p.extend_from_slice(&records::FOOTER_BODY_LEN.to_le_bytes());
        p
    };
    if magic != mcap::MAGIC || footer_record[..RECORD_PREFIX_LEN as usize] != expected_prefix[..] {
        return Ok(None);
    }
    let bad = |reason: String| Damage::Bad { offset: footer_pos, reason };
    let footer = records::footer(&footer_record[RECORD_PREFIX_LEN as usize..]).map_err(bad)?;
    if footer.summary_start == 0 {
        return Ok(None);
    }
    if footer.summary_start < magic_len || footer.summary_start > footer_pos {
        return Err(bad(format!("footer points to a summary at byte {}, outside the file", footer.summary_start)));
    }
    let section_len = footer_pos - footer.summary_start;
    // A damaged summary_start must not make us load the whole file: real summaries are small
    // (about 100 bytes per chunk).
    if section_len > MAX_SUMMARY_LEN {
        return Err(bad(format!("footer points to a summary of {section_len} bytes")));
    }
    let mut section = vec![0u8; section_len as usize];
    file.seek(SeekFrom::Start(footer.summary_start))?;
    file.read_exact(&mut section)?;
    if footer.summary_crc != 0 {
        // The CRC runs from the summary start through the footer's summary_offset_start.
        let mut hasher = crc32fast::Hasher::new();
        hasher.update(&section);
        hasher.update(&footer_record[..footer_len as usize - 4]);
        let calculated = hasher.finalize();
        if calculated != footer.summary_crc {
            return Err(Damage::Bad {
                offset: footer.summary_start,
                reason: format!(
                    "summary section CRC mismatch (stored {:#010x}, computed {calculated:#010x})",
                    footer.summary_crc
                ),
            });
        }
    }
    parse_summary(&section, footer.summary_start)
}

fn parse_summary(section: &[u8], start: u64) -> Result<Option<Summary>, Damage> {
    let mut catalog = Catalog::default();
    let mut blocks = Vec::new();
    let mut statistics = None;
    let mut chunk_indexes = 0;
    let mut index_range: Option<(u64, u64)> = None;
    for record in Records::new(section) {
        let record =
            record.map_err(|e| Damage::Bad { offset: start + e.at() as u64, reason: e.describe("summary") })?;
        let offset = start + record.at as u64;
        let bad = |reason: String| Damage::Bad { offset, reason };
        let body = record.body;
        match record.opcode {
            op::SCHEMA => catalog.add_schema(records::schema(body).map_err(bad)?).map_err(bad)?,
            op::CHANNEL => catalog.add_channel(records::channel(body).map_err(bad)?).map_err(bad)?,
            op::CHUNK_INDEX => {
                let index = records::chunk_index(body).map_err(bad)?;
                if index.chunk_start_offset < mcap::MAGIC.len() as u64 || index.chunk_start_offset >= start {
                    return Err(bad(format!(
                        "chunk index points to byte {}, outside the data section",
                        index.chunk_start_offset
                    )));
                }
                chunk_indexes += 1;
                // A chunk without messages (start > end, as rosbags writes it) cannot hold back
                // others.
                if index.message_start_time <= index.message_end_time {
                    blocks.push(Block { offset: index.chunk_start_offset, start_time: index.message_start_time });
                    index_range = Some(match index_range {
                        None => (index.message_start_time, index.message_end_time),
                        Some((lo, hi)) => (lo.min(index.message_start_time), hi.max(index.message_end_time)),
                    });
                }
            }
            op::STATISTICS => statistics = Some(records::statistics(body).map_err(bad)?),
            _ => {}
        }
    }
    blocks.sort_by_key(|b| b.offset);
    blocks.dedup_by_key(|b| b.offset);
    let time_range = match &statistics {
        Some(s) if s.message_count > 0 => Some((s.message_start_time, s.message_end_time)),
        Some(_) => None,
        None => index_range,
    };
    Ok(Some(Summary { catalog, blocks, statistics, chunk_indexes, time_range }))
}
