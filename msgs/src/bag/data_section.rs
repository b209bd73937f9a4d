//! Walking the records of a file in order: the header, the data section record by record (with
//! chunks opened and checked), and the summary section up to the closing magic. Shared by the
//! scan of files without a summary and by the message stream, so both see the same damage.

use std::sync::Arc;

use super::catalog::{Catalog, ChannelInfo};
use super::chunk::{self, ChunkRecord};
use super::framing::{Damage, RawRecord, RecordReader};
use super::reader::ReadOptions;
use super::records::{self, op, MessageHeader};

/// A part of the data section that holds messages: a chunk or an unchunked message record.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Block {
    pub offset: u64,
    /// Smallest log time in it.
    pub start_time: u64,
}

/// What handling one data-section record led to.
pub(crate) enum Walk {
    Continue,
    /// The DataEnd record: the summary section follows.
    DataEnd,
    /// A footer without DataEnd before it: only the closing magic may follow.
    Footer,
}

/// Reads the Header record that must open the file; returns its profile.
pub(crate) fn read_header(reader: &mut RecordReader) -> Result<String, Damage> {
    let offset = reader.position();
    match reader.next_record()? {
        Some(record) if record.opcode == op::HEADER => {
            records::header_profile(&record.body).map_err(|reason| Damage::Bad { offset, reason })
        }
        Some(record) => Err(Damage::Bad {
            offset,
            reason: format!("the first record has opcode {:#04x}, not a Header", record.opcode),
        }),
        None => Err(Damage::Cut { offset, reason: "the file ends before the Header record".into() }),
    }
}

/// Handles one record of the data section: catalog records go into `catalog`, each message is
/// passed to `visit` with its index in the record, in file order. A chunk is decoded and checked
/// completely before `visit` sees any of its messages, except a chunk cut off by the end of the
/// file (`record.cut`, only read with [`ReadOptions::read_cut_chunk`]): its complete messages are
/// visited, then `Damage::Cut` is returned.
pub(crate) fn walk_record(
    record: &RawRecord,
    reader: &RecordReader,
    catalog: &mut Catalog,
    options: &ReadOptions,
    mut visit: impl FnMut(u32, &Arc<ChannelInfo>, MessageHeader, &[u8]),
) -> Result<Walk, Damage> {
    let offset = record.offset;
    let bad = |reason: String| Damage::Bad { offset, reason };
    match record.opcode {
        op::SCHEMA => catalog.add_schema(records::schema(&record.body).map_err(bad)?).map_err(bad)?,
        op::CHANNEL => catalog.add_channel(records::channel(&record.body).map_err(bad)?).map_err(bad)?,
        op::MESSAGE => {
            let (header, data) = records::message(&record.body).map_err(bad)?;
            let channel = catalog.channel(&header).map_err(bad)?;
            visit(0, channel, header, data);
        }
        op::CHUNK => {
            let cut = record.cut;
            let parsed = if cut { records::cut_chunk(&record.body) } else { records::chunk(&record.body) };
            let parsed = parsed.map_err(bad)?;
            let data = chunk::decompress(&parsed, offset, options.max_chunk_size, cut)?;
            let inner = chunk::parse_records(&data, offset, cut)?;
            let mut messages = Vec::new();
            for item in inner {
                match item {
                    ChunkRecord::Schema(s) => catalog.add_schema(s).map_err(bad)?,
                    ChunkRecord::Channel(c) => catalog.add_channel(c).map_err(bad)?,
                    ChunkRecord::Message(header, payload) => {
                        let channel = catalog.channel(&header).map_err(bad)?.clone();
                        messages.push((channel, header, payload));
                    }
                }
            }
            let count = messages.len();
            for (index, (channel, header, payload)) in messages.into_iter().enumerate() {
                visit(index as u32, &channel, header, payload);
            }
            if cut {
                return Err(Damage::Cut {
                    offset,
                    reason: format!(
                        "the file ends inside this chunk, {} bytes into it; the {count} complete \
                         messages before the cut were read (without the chunk CRC check)",
                        record.body.len()
                    ),
                });
            }
        }
        op::DATA_END => {
            let stored = records::data_end(&record.body).map_err(bad)?;
            if let Some(calculated) = reader.data_section_crc() {
                if stored != 0 && stored != calculated {
                    return Err(bad(format!(
                        "data section CRC mismatch (stored {stored:#010x}, computed \
                         {calculated:#010x})"
                    )));
                }
            }
            return Ok(Walk::DataEnd);
        }
        op::FOOTER => return Ok(Walk::Footer),
        op::HEADER => return Err(bad("a second Header record".into())),
        // Message indexes, attachments, metadata and unknown records carry no messages.
        _ => {}
    }
    Ok(Walk::Continue)
}

/// After DataEnd: the summary section must hold no messages and lead to the footer and the
/// closing magic. Nothing in it is needed here (the summary was either read already or is the
/// reason for scanning).
pub(crate) fn finish_summary_section(reader: &mut RecordReader) -> Result<(), Damage> {
    loop {
        let offset = reader.position();
        match reader.next_record()? {
            None => return Err(Damage::Cut { offset, reason: "the file ends before the footer".into() }),
            Some(record) => match record.opcode {
                op::FOOTER => return reader.expect_end_magic(),
                // A damaged opcode can fake a DataEnd; messages after it would be lost silently.
                op::CHUNK | op::MESSAGE => {
                    return Err(Damage::Bad {
                        offset,
                        reason: format!("a record with opcode {:#04x} after the DataEnd record", record.opcode),
                    })
                }
                _ => {}
            },
        }
    }
}
