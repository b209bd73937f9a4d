//! Bounds-checked parsing of the MCAP records the reader uses (https://mcap.dev/spec).
//!
//! The mcap crate's record parser (binrw) reserves memory for a length prefix before checking it
//! against the bytes present, so one flipped byte in a string length can ask for 4 GiB. Here
//! every length is checked against the record body first, and all failures are messages naming
//! the field. Fields after the ones listed in the spec are ignored, as the spec asks.

use std::collections::BTreeMap;

pub(crate) use mcap::records::op;

/// A little-endian reader over one record body.
struct Fields<'a> {
    buf: &'a [u8],
    pos: usize,
    record: &'static str,
}

type Parsed<T> = Result<T, String>;

impl<'a> Fields<'a> {
    fn new(buf: &'a [u8], record: &'static str) -> Self {
        Fields { buf, pos: 0, record }
    }

    fn take(&mut self, n: u64, field: &str) -> Parsed<&'a [u8]> {
        let remaining = (self.buf.len() - self.pos) as u64;
        if n > remaining {
            return Err(format!("{} record ends inside `{field}` (needs {n} bytes, {remaining} left)", self.record));
        }
        let start = self.pos;
        self.pos += n as usize;
        Ok(&self.buf[start..self.pos])
    }

    fn array<const N: usize>(&mut self, field: &str) -> Parsed<[u8; N]> {
        let bytes = self.take(N as u64, field)?;
        let mut out = [0u8; N];
        out.copy_from_slice(bytes);
        Ok(out)
    }

    fn u16(&mut self, field: &str) -> Parsed<u16> {
        self.array(field).map(u16::from_le_bytes)
    }

    fn u32(&mut self, field: &str) -> Parsed<u32> {
        self.array(field).map(u32::from_le_bytes)
    }

    fn u64(&mut self, field: &str) -> Parsed<u64> {
        self.array(field).map(u64::from_le_bytes)
    }

    fn string(&mut self, field: &str) -> Parsed<String> {
        let len = self.u32(field)?;
        let bytes = self.take(u64::from(len), field)?;
        String::from_utf8(bytes.to_vec()).map_err(|_| format!("{} record: `{field}` is not UTF-8", self.record))
    }

    fn bytes_u32(&mut self, field: &str) -> Parsed<&'a [u8]> {
        let len = self.u32(field)?;
        self.take(u64::from(len), field)
    }

    fn bytes_u64(&mut self, field: &str) -> Parsed<&'a [u8]> {
        let len = self.u64(field)?;
        self.take(len, field)
    }

    fn rest(&mut self) -> &'a [u8] {
        let start = self.pos;
        self.pos = self.buf.len();
        &self.buf[start..]
    }

    /// A map serialized as a u32 byte length followed by its entries.
    fn map<K: Ord, V>(
        &mut self,
        field: &str,
        mut entry: impl FnMut(&mut Fields<'a>) -> Parsed<(K, V)>,
    ) -> Parsed<BTreeMap<K, V>> {
        let bytes = self.bytes_u32(field)?;
        let mut inner = Fields::new(bytes, self.record);
        let mut map = BTreeMap::new();
        while inner.pos < inner.buf.len() {
            let (k, v) = entry(&mut inner)?;
            if map.insert(k, v).is_some() {
                return Err(format!("{} record: duplicate key in `{field}`", self.record));
            }
        }
        Ok(map)
    }

    fn string_map(&mut self, field: &str) -> Parsed<BTreeMap<String, String>> {
        self.map(field, |f| Ok((f.string(field)?, f.string(field)?)))
    }

    fn u16_u64_map(&mut self, field: &str) -> Parsed<BTreeMap<u16, u64>> {
        self.map(field, |f| Ok((f.u16(field)?, f.u64(field)?)))
    }
}

/// The Header record's profile (its library string is not used).
pub(crate) fn header_profile(body: &[u8]) -> Parsed<String> {
    let mut f = Fields::new(body, "Header");
    let profile = f.string("profile")?;
    let _library = f.string("library")?;
    Ok(profile)
}

pub(crate) struct Footer {
    pub summary_start: u64,
    pub summary_crc: u32,
}

/// Length of a footer record body.
pub(crate) const FOOTER_BODY_LEN: u64 = 8 + 8 + 4;

pub(crate) fn footer(body: &[u8]) -> Parsed<Footer> {
    let mut f = Fields::new(body, "Footer");
    let summary_start = f.u64("summary_start")?;
    let _summary_offset_start = f.u64("summary_offset_start")?;
    Ok(Footer { summary_start, summary_crc: f.u32("summary_crc")? })
}

pub(crate) struct Schema {
    pub id: u16,
    pub name: String,
    pub encoding: String,
    pub data: Vec<u8>,
}

pub(crate) fn schema(body: &[u8]) -> Parsed<Schema> {
    let mut f = Fields::new(body, "Schema");
    Ok(Schema {
        id: f.u16("id")?,
        name: f.string("name")?,
        encoding: f.string("encoding")?,
        data: f.bytes_u32("data")?.to_vec(),
    })
}

pub(crate) struct Channel {
    pub id: u16,
    pub schema_id: u16,
    pub topic: String,
    pub message_encoding: String,
    pub metadata: BTreeMap<String, String>,
}

pub(crate) fn channel(body: &[u8]) -> Parsed<Channel> {
    let mut f = Fields::new(body, "Channel");
    Ok(Channel {
        id: f.u16("id")?,
        schema_id: f.u16("schema_id")?,
        topic: f.string("topic")?,
        message_encoding: f.string("message_encoding")?,
        metadata: f.string_map("metadata")?,
    })
}

#[derive(Clone, Copy)]
pub(crate) struct MessageHeader {
    pub channel_id: u16,
    pub log_time: u64,
    pub publish_time: u64,
}

/// Splits a message record into its header and payload.
pub(crate) fn message(body: &[u8]) -> Parsed<(MessageHeader, &[u8])> {
    let mut f = Fields::new(body, "Message");
    let channel_id = f.u16("channel_id")?;
    let _sequence = f.u32("sequence")?;
    let header = MessageHeader { channel_id, log_time: f.u64("log_time")?, publish_time: f.u64("publish_time")? };
    Ok((header, f.rest()))
}

pub(crate) struct Chunk<'a> {
    pub uncompressed_size: u64,
    pub uncompressed_crc: u32,
    pub compression: String,
    pub records: &'a [u8],
}

pub(crate) fn chunk(body: &[u8]) -> Parsed<Chunk<'_>> {
    chunk_fields(body, false)
}

/// A chunk record cut off by the end of the file: `records` holds what is there of them.
pub(crate) fn cut_chunk(body: &[u8]) -> Parsed<Chunk<'_>> {
    chunk_fields(body, true)
}

fn chunk_fields(body: &[u8], cut: bool) -> Parsed<Chunk<'_>> {
    let mut f = Fields::new(body, "Chunk");
    let _message_start_time = f.u64("message_start_time")?;
    let _message_end_time = f.u64("message_end_time")?;
    let uncompressed_size = f.u64("uncompressed_size")?;
    let uncompressed_crc = f.u32("uncompressed_crc")?;
    let compression = f.string("compression")?;
    let records = if cut {
        let len = f.u64("records")?;
        let rest = f.rest();
        &rest[..rest.len().min(usize::try_from(len).unwrap_or(usize::MAX))]
    } else {
        f.bytes_u64("records")?
    };
    Ok(Chunk { uncompressed_size, uncompressed_crc, compression, records })
}

pub(crate) struct ChunkIndex {
    pub message_start_time: u64,
    pub message_end_time: u64,
    pub chunk_start_offset: u64,
}

pub(crate) fn chunk_index(body: &[u8]) -> Parsed<ChunkIndex> {
    let mut f = Fields::new(body, "ChunkIndex");
    Ok(ChunkIndex {
        message_start_time: f.u64("message_start_time")?,
        message_end_time: f.u64("message_end_time")?,
        chunk_start_offset: f.u64("chunk_start_offset")?,
    })
}

pub(crate) struct Statistics {
    pub message_count: u64,
    pub chunk_count: u32,
    pub message_start_time: u64,
    pub message_end_time: u64,
    pub channel_message_counts: BTreeMap<u16, u64>,
}

pub(crate) fn statistics(body: &[u8]) -> Parsed<Statistics> {
    let mut f = Fields::new(body, "Statistics");
    let message_count = f.u64("message_count")?;
    let _schema_count = f.u16("schema_count")?;
    let _channel_count = f.u32("channel_count")?;
    let _attachment_count = f.u32("attachment_count")?;
    let _metadata_count = f.u32("metadata_count")?;
    Ok(Statistics {
        message_count,
        chunk_count: f.u32("chunk_count")?,
        message_start_time: f.u64("message_start_time")?,
        message_end_time: f.u64("message_end_time")?,
        channel_message_counts: f.u16_u64_map("channel_message_counts")?,
    })
}

pub(crate) fn data_end(body: &[u8]) -> Parsed<u32> {
    Fields::new(body, "DataEnd").u32("data_section_crc")
}
