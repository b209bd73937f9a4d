//! Decoding one chunk: decompress with a hard limit, check the CRC, split into records.
//!
//! Done here rather than with the mcap crate's readers so that (a) the CRC is checked before any
//! record of the chunk is used (its `LinearReader` only does that with a single length limit that
//! must then also cover decompressed sizes, which are not bounded by the file size), and (b) the
//! output buffer grows with what the decompressor actually produces, never past the chunk's
//! declared `uncompressed_size`, and that declared size is refused above
//! [`ReadOptions::max_chunk_size`](super::reader::ReadOptions::max_chunk_size): a chunk that
//! expands to gigabytes (a zstd or lz4 "bomb") is a `Corrupt` error for that chunk, with memory
//! bounded by the limit.

use std::borrow::Cow;
use std::io::Read;

use super::framing::{Damage, Records};
use super::records::{self, op, Chunk};

/// Decompressed data is copied through a buffer of this size.
const READ_STEP: usize = 1 << 16;

/// The uncompressed records of a chunk, CRC-checked when the writer stored a CRC. `max`: the
/// largest uncompressed size accepted. `cut`: the chunk was cut off by the end of the file;
/// what decompresses is returned without length or CRC check.
pub(crate) fn decompress<'a>(chunk: &Chunk<'a>, offset: u64, max: u64, cut: bool) -> Result<Cow<'a, [u8]>, Damage> {
    let bad = |reason: String| Damage::Bad { offset, reason };
    let declared = chunk.uncompressed_size;
    if declared > max {
        return Err(bad(format!(
            "chunk declares {declared} bytes uncompressed, more than the reader's limit of {max} \
             (ReadOptions::max_chunk_size)"
        )));
    }
    let data: Cow<'a, [u8]> = match chunk.compression.as_str() {
        "" if cut => Cow::Borrowed(&chunk.records[..chunk.records.len().min(declared as usize)]),
        "" => Cow::Borrowed(chunk.records),
        "zstd" => {
            let mut decoder =
                zstd::stream::read::Decoder::with_buffer(chunk.records).map_err(|e| bad(format!("zstd chunk: {e}")))?;
            // The decoder's window is allocated from the frame header: keep it within the limit,
            // but never below zstd's own default limit (128 MiB), so that a small limit does not
            // refuse frames whose window is larger than their content.
            let window_log = (63 - max.max(1).leading_zeros()).clamp(27, 31);
            decoder.window_log_max(window_log).map_err(|e| bad(format!("zstd chunk: {e}")))?;
            Cow::Owned(read_bounded(decoder, declared, cut).map_err(|e| bad(format!("zstd chunk: {e}")))?)
        }
        "lz4" => {
            let decoder = lz4::Decoder::new(chunk.records).map_err(|e| bad(format!("lz4 chunk: {e}")))?;
            Cow::Owned(read_bounded(decoder, declared, cut).map_err(|e| bad(format!("lz4 chunk: {e}")))?)
        }
        other => {
            return Err(Damage::Unsupported { reason: format!("chunk at byte {offset} uses compression `{other}`") })
        }
    };
    if cut {
        return Ok(data);
    }
    if data.len() as u64 != declared {
        return Err(bad(if data.len() as u64 > declared {
            format!("chunk decompresses to more than the {declared} bytes its header declares (stopped there)")
        } else {
            format!("chunk holds {} bytes of records, its header says {declared}", data.len())
        }));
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

/// Reads at most `declared + 1` bytes, so overlong output is detected without storing it. The
/// buffer grows geometrically but never beyond `declared + 1`, whatever the input claims.
/// `tolerate_end`: a decoder error (input cut off) ends the output instead of failing.
fn read_bounded(mut decoder: impl Read, declared: u64, tolerate_end: bool) -> std::io::Result<Vec<u8>> {
    let limit = usize::try_from(declared.saturating_add(1)).unwrap_or(usize::MAX);
    let mut out: Vec<u8> = Vec::new();
    let mut step = vec![0u8; READ_STEP];
    while out.len() < limit {
        let n = match decoder.read(&mut step) {
            Ok(0) => break,
            Ok(n) => n.min(limit - out.len()),
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(_) if tolerate_end => break,
            Err(e) => return Err(e),
        };
        if out.capacity() - out.len() < n {
            let target = out.capacity().saturating_mul(2).max(out.len() + n).max(READ_STEP).min(limit);
            out.reserve_exact(target - out.len());
        }
        out.extend_from_slice(&step[..n]);
    }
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
/// `cut`: the data ends where the file was cut off; the complete records before the cut are
/// returned and the partial one at the end is dropped.
pub(crate) fn parse_records(data: &[u8], offset: u64, cut: bool) -> Result<Vec<ChunkRecord<'_>>, Damage> {
    let bad = |at: usize, reason: String| Damage::Bad { offset, reason: format!("chunk record at +{at}: {reason}") };
    let mut out = Vec::new();
    for record in Records::new(data) {
        let record = match record {
            Ok(record) => record,
            Err(_) if cut => break,
            Err(e) => return Err(bad(e.at(), e.describe("chunk"))),
        };
        let (at, body) = (record.at, record.body);
        let parsed = match record.opcode {
            op::SCHEMA => records::schema(body).map(|s| Some(ChunkRecord::Schema(s))),
            op::CHANNEL => records::channel(body).map(|c| Some(ChunkRecord::Channel(c))),
            op::MESSAGE => records::message(body).map(|(h, p)| Some(ChunkRecord::Message(h, p))),
            // The spec allows only the three above in a chunk; anything else is skipped like an
            // unknown record.
            _ => Ok(None),
        };
        out.extend(parsed.map_err(|e| bad(at, e))?);
    }
    Ok(out)
}
