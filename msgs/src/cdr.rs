//! Plain CDR (XCDR1) as ROS 2 puts it on the wire and rosbag2 stores it: a 4-byte encapsulation
//! header, then the fields in declaration order, each primitive aligned to `min(size, 8)` bytes
//! counted from the first byte *after* the header.
//!
//! `string` is a `u32` byte count that includes a trailing NUL, the bytes, then the NUL;
//! `sequence<T>` is a `u32` element count then the elements; fixed arrays (`float64[9]`) are the
//! elements alone; `bool` is one byte (0 or 1). Nested structs add no alignment of their own.
//!
//! The writer always emits little-endian (`CDR_LE`, what every ROS 2 RMW on x86/ARM sends). The
//! reader also accepts `CDR_BE`, so a bag from a big-endian machine still decodes. The reader
//! checks every length against the buffer before it allocates or slices, so no input, however
//! truncated or corrupt, makes it panic or reserve more memory than the input could describe.

use thiserror::Error;

/// Encapsulation header of little-endian plain CDR: representation id `0x0001`, options `0x0000`.
pub const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
/// Encapsulation header of big-endian plain CDR: representation id `0x0000`, options `0x0000`.
pub const CDR_BE: [u8; 4] = [0x00, 0x00, 0x00, 0x00];

const HEADER_LEN: usize = 4;

/// Why a CDR buffer could not be decoded. Offsets count from the start of the whole buffer
/// (encapsulation header included), so they match a hex dump of the message.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum CdrError {
    #[error("CDR data ends early: needed {needed} more bytes at offset {at}, buffer is {len} bytes")]
    UnexpectedEnd { needed: usize, at: usize, len: usize },
    #[error("unsupported CDR encapsulation {found:02x?}: expected plain CDR (00 01 = LE or 00 00 = BE)")]
    BadEncapsulation { found: [u8; 2] },
    #[error("string field `{field}` is not valid UTF-8")]
    InvalidUtf8 { field: &'static str },
    #[error("string field `{field}` (length {length}) does not end in the NUL that CDR requires")]
    MissingNul { field: &'static str, length: u32 },
    #[error("bool field `{field}` holds byte {value:#04x}, expected 0 or 1")]
    BadBool { field: &'static str, value: u8 },
    #[error(
        "sequence field `{field}` claims {count} elements of at least {elem_size} bytes, \
         but only {remaining} bytes remain"
    )]
    SequenceTooLong { field: &'static str, count: u32, elem_size: usize, remaining: usize },
}

/// A struct that knows its own CDR body (no encapsulation header): fields in `.msg` order.
pub trait CdrCodec: Sized {
    /// Appends this value's fields to `w`.
    fn write_cdr(&self, w: &mut CdrWriter);
    /// Reads this value's fields from `r`.
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError>;
}

/// Builds one little-endian CDR message, encapsulation header included.
#[derive(Debug, Clone)]
pub struct CdrWriter {
    buf: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::new()
    }
}

macro_rules! write_primitive {
    ($($name:ident: $ty:ty),* $(,)?) => {$(
        #[doc = concat!("Appends a `", stringify!($ty), "`, aligned to its size (at most 8).")]
        pub fn $name(&mut self, v: $ty) {
            self.align(std::mem::size_of::<$ty>());
            self.buf.extend_from_slice(&v.to_le_bytes());
        }
    )*};
}

impl CdrWriter {
    pub fn new() -> Self {
        Self::with_capacity(64)
    }

    /// A writer whose buffer already holds `payload` bytes beyond the header (avoids regrowing
    /// for image-sized messages).
    pub fn with_capacity(payload: usize) -> Self {
        let mut buf = Vec::with_capacity(HEADER_LEN + payload);
        buf.extend_from_slice(&CDR_LE);
        Self { buf }
    }

    /// Pads with zeros so the next byte sits at a multiple of `n` from the end of the header.
    fn align(&mut self, n: usize) {
        let pos = self.buf.len() - HEADER_LEN;
        let pad = (n - pos % n) % n;
        self.buf.resize(self.buf.len() + pad, 0);
    }

    write_primitive!(
        write_u8: u8, write_i8: i8, write_u16: u16, write_i16: i16, write_u32: u32,
        write_i32: i32, write_u64: u64, write_i64: i64, write_f32: f32, write_f64: f64,
    );

    pub fn write_bool(&mut self, v: bool) {
        self.buf.push(u8::from(v));
    }

    /// Appends a `string`: length (with NUL), bytes, NUL.
    pub fn write_string(&mut self, s: &str) {
        self.write_len(s.len() + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }

    /// Appends the `u32` element count that opens a `sequence<T>`.
    ///
    /// # Panics
    /// If `len` exceeds `u32::MAX`: CDR cannot represent such a sequence, and such a message
    /// (over 4 GiB) could not be sent anyway.
    pub fn write_len(&mut self, len: usize) {
        let len = u32::try_from(len).expect("CDR sequence/string longer than u32::MAX");
        self.write_u32(len);
    }

    /// Appends a `uint8[]` / `byte[]` sequence in one copy.
    pub fn write_octets(&mut self, bytes: &[u8]) {
        self.write_len(bytes.len());
        self.buf.extend_from_slice(bytes);
    }

    /// Appends a `float64[]` sequence (count, then elements).
    pub fn write_f64_seq(&mut self, values: &[f64]) {
        self.write_len(values.len());
        self.write_f64_array(values);
    }

    /// Appends a fixed-size `float64[N]` array: the elements, no count.
    pub fn write_f64_array(&mut self, values: &[f64]) {
        for &v in values {
            self.write_f64(v);
        }
    }

    /// Appends a sequence of structs (count, then each body).
    pub fn write_seq<T: CdrCodec>(&mut self, items: &[T]) {
        self.write_len(items.len());
        for item in items {
            item.write_cdr(self);
        }
    }

    /// The finished message, encapsulation header first.
    pub fn into_bytes(self) -> Vec<u8> {
        self.buf
    }
}

/// Reads one CDR message; created from the whole buffer, encapsulation header included.
#[derive(Debug, Clone)]
pub struct CdrReader<'a> {
    buf: &'a [u8],
    /// Absolute offset of the next unread byte.
    pos: usize,
    big_endian: bool,
}

macro_rules! read_primitive {
    ($($name:ident: $ty:ty),* $(,)?) => {$(
        #[doc = concat!("Reads a `", stringify!($ty), "`, skipping alignment padding first.")]
        pub fn $name(&mut self) -> Result<$ty, CdrError> {
            let bytes = self.take_array::<{ std::mem::size_of::<$ty>() }>()?;
            Ok(if self.big_endian { <$ty>::from_be_bytes(bytes) } else { <$ty>::from_le_bytes(bytes) })
        }
    )*};
}

impl<'a> CdrReader<'a> {
    /// Checks the encapsulation header and positions the reader on the first field.
    pub fn new(bytes: &'a [u8]) -> Result<Self, CdrError> {
        let Some(header) = bytes.first_chunk::<HEADER_LEN>() else {
            return Err(CdrError::UnexpectedEnd { needed: HEADER_LEN, at: 0, len: bytes.len() });
        };
        // Bytes 2..4 are options (rmw uses them for the count of trailing padding); ignored.
        let big_endian = match [header[0], header[1]] {
            [0x00, 0x01] => false,
            [0x00, 0x00] => true,
            found => return Err(CdrError::BadEncapsulation { found }),
        };
        Ok(Self { buf: bytes, pos: HEADER_LEN, big_endian })
    }

    /// Absolute offset of the next unread byte.
    pub fn position(&self) -> usize {
        self.pos
    }

    /// Bytes not yet read (trailing padding included).
    pub fn remaining(&self) -> usize {
        self.buf.len() - self.pos
    }

    /// Skips padding to `align`, then returns the next `size` bytes.
    fn take(&mut self, align: usize, size: usize) -> Result<&'a [u8], CdrError> {
        let rel = self.pos - HEADER_LEN;
        let pad = (align - rel % align) % align;
        let needed = pad.saturating_add(size);
        let end = self.pos.saturating_add(needed);
        match self.buf.get(self.pos + pad..end) {
            Some(bytes) => {
                self.pos = end;
                Ok(bytes)
            }
            _ => Err(CdrError::UnexpectedEnd { needed, at: self.pos, len: self.buf.len() }),
        }
    }

    fn take_array<const N: usize>(&mut self) -> Result<[u8; N], CdrError> {
        let bytes = self.take(N.min(8), N)?;
        let mut out = [0u8; N];
        out.copy_from_slice(bytes);
        Ok(out)
    }

    read_primitive!(
        read_u8: u8, read_i8: i8, read_u16: u16, read_i16: i16, read_u32: u32,
        read_i32: i32, read_u64: u64, read_i64: i64, read_f32: f32, read_f64: f64,
    );

    pub fn read_bool(&mut self, field: &'static str) -> Result<bool, CdrError> {
        match self.read_u8()? {
            0 => Ok(false),
            1 => Ok(true),
            value => Err(CdrError::BadBool { field, value }),
        }
    }

    pub fn read_string(&mut self, field: &'static str) -> Result<String, CdrError> {
        let length = self.read_u32()?;
        let bytes = self.take(1, length as usize)?;
        let Some((&0, text)) = bytes.split_last() else {
            return Err(CdrError::MissingNul { field, length });
        };
        std::str::from_utf8(text).map(str::to_owned).map_err(|_| CdrError::InvalidUtf8 { field })
    }

    /// Reads a sequence count and checks that `count` elements of at least `elem_size` bytes
    /// could fit in what is left, so callers may allocate for `count` elements.
    pub fn read_len(&mut self, field: &'static str, elem_size: usize) -> Result<usize, CdrError> {
        let count = self.read_u32()?;
        let remaining = self.remaining();
        if (count as usize).saturating_mul(elem_size) > remaining {
            return Err(CdrError::SequenceTooLong { field, count, elem_size, remaining });
        }
        Ok(count as usize)
    }

    /// Reads a `uint8[]` / `byte[]` sequence in one copy.
    pub fn read_octets(&mut self, field: &'static str) -> Result<Vec<u8>, CdrError> {
        let count = self.read_len(field, 1)?;
        Ok(self.take(1, count)?.to_vec())
    }

    /// Reads a `float64[]` sequence.
    pub fn read_f64_seq(&mut self, field: &'static str) -> Result<Vec<f64>, CdrError> {
        let count = self.read_len(field, 8)?;
        (0..count).map(|_| self.read_f64()).collect()
    }

    /// Reads a fixed-size `float64[N]` array (no count on the wire).
    pub fn read_f64_array<const N: usize>(&mut self) -> Result<[f64; N], CdrError> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.read_f64()?;
        }
        Ok(out)
    }

    /// Reads a sequence of structs. `min_size` is the smallest body a `T` can have on the wire
    /// (it bounds `count` before anything is allocated).
    pub fn read_seq<T: CdrCodec>(&mut self, field: &'static str, min_size: usize) -> Result<Vec<T>, CdrError> {
        let count = self.read_len(field, min_size.max(1))?;
        (0..count).map(|_| T::read_cdr(self)).collect()
    }
}
