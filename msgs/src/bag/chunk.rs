//! Decoding one chunk: decompress, check the CRC, split into records.
//!
//! Done here rather than with the mcap crate's readers so that (a) the CRC is checked before any
//! record of the chunk is used (its `LinearReader` only does that with a single length limit that
//! must then also cover decompressed sizes, which are not bounded by the file size), and (b) the
//! output buffer grows with what the decompressor actually produces instead of being allocated
//! from the unverified `uncompressed_size` in the chunk header.

use std::borrow::Cow;
use std::io::Read;

use super::framing::{Damage, RECORD_PREFIX_LEN};
use super::records::{self, op, Chunk};

/// Up-front reservation for decompressed data; more is grown on demand.
const MAX_PREALLOCATION: u64 = 64 << 20;

/// The uncompressed records of a chunk, CRC-checked when the writer stored a CRC.
pub(crate) fn decompress<'a>(chunk: &Chunk<'a>, offset: u64) -> Result<Cow<'a, [u8]>, Damage> {
    let bad = |reason: String| Damage::Bad { offset, reason };
    let declared = chunk.uncompressed_size;
    let data: Cow<'a, [u8]> = match chunk.compression.as_str() {
        "" => Cow::Borrowed(chunk.records),
        "zstd" => {
            let decoder =
                zstd::stream::read::Decoder::with_buffer(chunk.records).map_err(|e| bad(format!("zstd chunk: {e}")))?;
            Cow::Owned(read_bounded(decoder, declared).map_err(|e| bad(format!("zstd chunk: {e}")))?)
        }
        "lz4" => {
            let decoder = lz4::Decoder::new(chunk.records).map_err(|e| bad(format!("lz4 chunk: {e}")))?;
            Cow::Owned(read_bounded(decoder, declared).map_err(|e| bad(format!("lz4 chunk: {e}")))?)
        }
        other => {
            return Err(Damage::Unsupported { reason: format!("chunk at byte {offset} uses compression `{other}`") })
        }
    };
    if data.len() as u64 != declared {
        return Err(bad(format!("chunk holds {} bytes of records, its header says {declared}", data.len())));
    }
    if chunk.uncompressed_crc != 0 {
        let calculated = crc32fast::hash(&data);
        if calculated != chunk.uncompressed_crc {
            return Err(bad(format!(
                "chunk CRC mismatch (stored {:#010x}, computed {calculated:#010x})",
                chunk.uncompressed_crc
            )));
        }
    }
    Ok(data)
}

/// Reads at most `declared + 1` bytes, so overlong output is detected without storing it.
fn read_bounded(decoder: impl Read, declared: u64) -> std::io::Result<Vec<u8>> {
    let mut out = Vec::with_capacity(declared.min(MAX_PREALLOCATION) as usize);
    decoder.take(declared.saturating_add(1)).read_to_end(&mut out)?;
    Ok(out)
}

/// A record inside a chunk: schemas, channels and messages.
pub(crate) enum ChunkRecord<'a> {
    Schema(records::Schema),
    Channel(records::Channel),
    Message(records::MessageHeader, &'a [u8]),
}

/// Parses every record of a decompressed chunk, all or nothing: a chunk that fails anywhere
/// contributes no messages, since without a CRC that is the only sign its content is wrong.
pub(crate) fn parse_records(data: &[u8], offset: u64) -> Result<Vec<ChunkRecord<'_>>, Damage> {
    let bad = |at: usize, reason: String| Damage::Bad { offset, reason: format!("chunk record at +{at}: {reason}") };
    let mut out = Vec::new();
    let mut pos = 0usize;
    while pos < data.len() {
        let left = data.len() - pos;
        if (left as u64) < RECORD_PREFIX_LEN {
            return Err(bad(pos, format!("{left} stray bytes at the end of the chunk")));
        }
        let opcode = data[pos];
        let mut len_bytes = [0u8; 8];
        len_bytes.copy_from_slice(&data[pos + 1..pos + RECORD_PREFIX_LEN as usize]);
        let len = u64::from_le_bytes(len_bytes);
        let body_start = pos + RECORD_PREFIX_LEN as usize;
        if len > (data.len() - body_start) as u64 {
            return Err(bad(pos, format!("record (opcode {opcode:#04x}) of {len} bytes overruns the chunk")));
        }
        let body = &data[body_start..body_start + len as usize];
        let record = match opcode {
            op::SCHEMA => Some(ChunkRecord::Schema(records::schema(body).map_err(|e| bad(pos, e))?)),
            op::CHANNEL => Some(ChunkRecord::Channel(records::channel(body).map_err(|e| bad(pos, e))?)),
            op::MESSAGE => {
                let (header, payload) = records::message(body).map_err(|e| bad(pos, e))?;
                Some(ChunkRecord::Message(header, payload))
            }
            0 => return Err(bad(pos, "invalid opcode 0x00".into())),
            // The spec allows only the three above in a chunk; anything else is skipped like an
            // unknown record.
            _ => None,
        };
        out.extend(record);
        pos = body_start + len as usize;
    }
    Ok(out)
}
