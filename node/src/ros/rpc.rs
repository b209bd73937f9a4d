//! Request/reply framing of ROS 2 services over DDS, for both layouts a caller may use, so that
//! `ros2 param set` works whichever middleware the caller runs:
//! * rmw_cyclonedds prefixes request and reply bodies with `{uint64 guid; int64 seq}` (the
//!   client's publication handle and request number; the reply echoes them);
//! * rmw_fastrtps (DDS-RPC "enhanced") sends the plain body and carries the request identity as
//!   `related_sample_identity` in inline QoS; the reply's related_sample_identity must name the
//!   client's reply reader (from the request's related identity) and the request's sequence
//!   number.
//!
//! ros2-client 0.12 fixes one mapping per server, so we decode ourselves. The layout is chosen per
//! request: a related_sample_identity in inline QoS means plain; otherwise the writer's vendor
//! (first two GUID-prefix bytes, by RTPS convention) picks the layout to try first — Cyclone DDS
//! (0x0110) the prefixed one, Fast DDS (0x010f), RustDDS (0x0112) and others the plain one — and
//! the other layout is tried if the body does not decode exactly. The reply uses the layout of
//! the request.

use std::marker::PhantomData;

use byteorder::{BigEndian, LittleEndian};
use rustdds::bytes::Bytes;
use rustdds::cdr_encoding;
use rustdds::no_key::{Decode, DefaultDecoder, DeserializerAdapter, SerializerAdapter};
use rustdds::{RepresentationIdentifier, SampleIdentity, SequenceNumber, GUID};
use serde::{de::DeserializeOwned, Serialize};

pub const VENDOR_CYCLONE: [u8; 2] = [0x01, 0x10];
pub const VENDOR_FASTDDS: [u8; 2] = [0x01, 0x0f];
pub const VENDOR_RUSTDDS: [u8; 2] = [0x01, 0x12];

/// Length of rmw_cyclonedds' request header.
const CYCLONE_HEADER_LEN: usize = 16;

#[derive(Debug, thiserror::Error)]
pub enum RpcError {
    #[error("unsupported data representation {0:?} (expected plain CDR)")]
    Representation(RepresentationIdentifier),
    #[error("request body does not decode in either layout (plain: {plain}; cyclone: {cyclone})")]
    Undecodable { plain: String, cyclone: String },
    #[error("cannot encode reply: {0}")]
    Encode(String),
}

/// How the reply must be framed and addressed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReplyTo {
    /// rmw_cyclonedds layout: echo the header in the reply body.
    Cyclone { guid: u64, seq: i64 },
    /// Plain layout: identity in the reply's inline QoS.
    Plain { related: SampleIdentity },
}

impl ReplyTo {
    /// The related_sample_identity to put in the reply's inline QoS, if any.
    pub fn related_sample_identity(&self) -> Option<SampleIdentity> {
        match self {
            ReplyTo::Cyclone { .. } => None,
            ReplyTo::Plain { related } => Some(*related),
        }
    }
}

/// A received request sample: the body after the 4-byte encapsulation header, plus what the
/// DDS reader knows about it.
#[derive(Debug, Clone)]
pub struct IncomingRequest<'a> {
    pub body: &'a [u8],
    pub encoding: RepresentationIdentifier,
    pub writer_guid: GUID,
    pub sequence_number: SequenceNumber,
    pub related: Option<SampleIdentity>,
}

fn vendor_of(guid: &GUID) -> [u8; 2] {
    let b = guid.to_bytes();
    [b[0], b[1]]
}

/// Decodes all of `bytes` as `T`; trailing bytes beyond CDR's final padding mean "wrong layout".
fn decode_exact<T: DeserializeOwned>(bytes: &[u8], big_endian: bool) -> Result<T, String> {
    let (value, used) = if big_endian {
        cdr_encoding::from_bytes::<T, BigEndian>(bytes)
    } else {
        cdr_encoding::from_bytes::<T, LittleEndian>(bytes)
    }
    .map_err(|e| e.to_string())?;
    let rest = bytes.len().saturating_sub(used);
    if rest >= 4 {
        return Err(format!("{rest} bytes left over"));
    }
    Ok(value)
}

/// Decodes a request body and tells how to reply.
pub fn decode_request<R: DeserializeOwned>(req: &IncomingRequest) -> Result<(R, ReplyTo), RpcError> {
    let big_endian = match req.encoding {
        RepresentationIdentifier::CDR_LE => false,
        RepresentationIdentifier::CDR_BE => true,
        other => return Err(RpcError::Representation(other)),
    };
    let plain = || -> Result<(R, ReplyTo), String> {
        let value = decode_exact::<R>(req.body, big_endian)?;
        Ok((value, ReplyTo::Plain { related: plain_reply_identity(req) }))
    };
    let cyclone = || -> Result<(R, ReplyTo), String> {
        if req.body.len() < CYCLONE_HEADER_LEN {
            return Err("shorter than the 16-byte header".into());
        }
        let (guid, seq) = decode_exact::<(u64, i64)>(&req.body[..CYCLONE_HEADER_LEN], big_endian)?;
        let value = decode_exact::<R>(&req.body[CYCLONE_HEADER_LEN..], big_endian)?;
        Ok((value, ReplyTo::Cyclone { guid, seq }))
    };
    if req.related.is_some() {
        // An explicit request identity: only the plain layout carries one.
        return plain().map_err(|plain| RpcError::Undecodable {
            plain,
            cyclone: "not tried (the request has a related_sample_identity)".into(),
        });
    }
    let cyclone_first = vendor_of(&req.writer_guid) == VENDOR_CYCLONE;
    let first = if cyclone_first { cyclone() } else { plain() };
    first.or_else(|e1| {
        let retry = if cyclone_first { plain() } else { cyclone() };
        retry.map_err(|e2| {
            let (plain, cyclone) = if cyclone_first { (e2, e1) } else { (e1, e2) };
            RpcError::Undecodable { plain, cyclone }
        })
    })
}

/// rmw_fastrtps: the reply names the client's reply reader (the request's related identity) and
/// the request's own sequence number; Fast DDS leaves the related sequence number unknown.
fn plain_reply_identity(req: &IncomingRequest) -> SampleIdentity {
    match req.related {
        Some(r) if r.writer_guid.to_bytes() != [0u8; 16] => SampleIdentity {
            writer_guid: r.writer_guid,
            sequence_number: if i64::from(r.sequence_number) <= 0 {
                // UNKNOWN (high = -1) or unset: sequence numbers start at 1.
                req.sequence_number
            } else {
                r.sequence_number
            },
        },
        _ => SampleIdentity { writer_guid: req.writer_guid, sequence_number: req.sequence_number },
    }
}

/// Encodes a reply body (little-endian CDR, without the encapsulation header) for `to`.
pub fn encode_reply<R: Serialize>(reply: &R, to: &ReplyTo) -> Result<Vec<u8>, RpcError> {
    let enc = |e: cdr_encoding::Error| RpcError::Encode(e.to_string());
    let mut out = Vec::with_capacity(256);
    if let ReplyTo::Cyclone { guid, seq } = to {
        cdr_encoding::to_writer::<_, LittleEndian, _>(&mut out, &(*guid, *seq)).map_err(enc)?;
    }
    // The body starts 8-aligned in both layouts, so it can be encoded on its own.
    let body = cdr_encoding::to_vec::<R, LittleEndian>(reply).map_err(enc)?;
    out.extend_from_slice(&body);
    Ok(out)
}

/// A sample's bytes as received, with its representation identifier.
#[derive(Debug, Clone)]
pub struct RawSample {
    pub body: Bytes,
    pub encoding: RepresentationIdentifier,
}

/// Pass-through (de)serializer adapters: the service code decodes bodies itself.
pub struct RawAdapter<D>(PhantomData<D>);

#[derive(Debug, thiserror::Error)]
#[error("raw sample adapter: {0}")]
pub struct RawAdapterError(String);

impl DeserializerAdapter<RawSample> for RawAdapter<RawSample> {
    type Error = RawAdapterError;
    type Decoded = RawSample;

    fn supported_encodings() -> &'static [RepresentationIdentifier] {
        // Everything plain-CDR-like; decode_request refuses what it cannot read, with a reason.
        &[
            RepresentationIdentifier::CDR_LE,
            RepresentationIdentifier::CDR_BE,
            RepresentationIdentifier::CDR2_LE,
            RepresentationIdentifier::CDR2_BE,
        ]
    }

    fn transform_decoded(decoded: RawSample) -> RawSample {
        decoded
    }
}

#[derive(Clone)]
pub struct RawDecoder;

impl<'de> Decode<'de, RawSample> for RawDecoder {
    type Error = RawAdapterError;
    fn decode_bytes(
        self,
        input_bytes: &'de [u8],
        encoding: RepresentationIdentifier,
    ) -> Result<RawSample, Self::Error> {
        Ok(RawSample { body: Bytes::copy_from_slice(input_bytes), encoding })
    }
}

impl DefaultDecoder<RawSample> for RawAdapter<RawSample> {
    type Decoder = RawDecoder;
    const DECODER: Self::Decoder = RawDecoder;
}

/// An encoded reply body (little-endian CDR).
#[derive(Debug, Clone)]
pub struct RawReply(pub Bytes);

impl SerializerAdapter<RawReply> for RawAdapter<RawReply> {
    type Error = RawAdapterError;
    fn output_encoding() -> RepresentationIdentifier {
        RepresentationIdentifier::CDR_LE
    }
    fn to_bytes(value: &RawReply) -> Result<Bytes, Self::Error> {
        Ok(value.0.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    struct ListReq {
        prefixes: Vec<String>,
        depth: u64,
    }

    fn guid(vendor: [u8; 2]) -> GUID {
        let mut b = [7u8; 16];
        b[0] = vendor[0];
        b[1] = vendor[1];
        GUID::from_bytes(b)
    }

    fn req<'a>(body: &'a [u8], vendor: [u8; 2], related: Option<SampleIdentity>) -> IncomingRequest<'a> {
        IncomingRequest {
            body,
            encoding: RepresentationIdentifier::CDR_LE,
            writer_guid: guid(vendor),
            sequence_number: SequenceNumber::from(42i64),
            related,
        }
    }

    fn sample() -> ListReq {
        ListReq { prefixes: vec!["qos".into()], depth: 2 }
    }

    #[test]
    fn cyclone_layout_round_trip() {
        let header = (0x1122_3344_5566_7788u64, 5i64);
        let mut body = cdr_encoding::to_vec::<_, LittleEndian>(&header).unwrap();
        body.extend(cdr_encoding::to_vec::<_, LittleEndian>(&sample()).unwrap());
        let (r, to) = decode_request::<ListReq>(&req(&body, VENDOR_CYCLONE, None)).unwrap();
        assert_eq!(r, sample());
        assert_eq!(to, ReplyTo::Cyclone { guid: header.0, seq: 5 });
        assert!(to.related_sample_identity().is_none());
        let reply = encode_reply(&7u32, &to).unwrap();
        assert_eq!(&reply[..16], &body[..16], "the header is echoed");
        assert_eq!(&reply[16..], &7u32.to_le_bytes());
    }

    #[test]
    fn plain_layout_from_cyclone_vendor_falls_back() {
        let body = cdr_encoding::to_vec::<_, LittleEndian>(&sample()).unwrap();
        let (r, to) = decode_request::<ListReq>(&req(&body, VENDOR_CYCLONE, None)).unwrap();
        assert_eq!(r, sample());
        let ReplyTo::Plain { related } = to else { panic!("{to:?}") };
        assert_eq!(related.writer_guid, guid(VENDOR_CYCLONE));
        assert_eq!(i64::from(related.sequence_number), 42);
    }

    #[test]
    fn fastdds_related_identity_names_reply_reader() {
        let body = cdr_encoding::to_vec::<_, LittleEndian>(&sample()).unwrap();
        let reader = guid([0x01, 0x0f]);
        let rel = SampleIdentity { writer_guid: reader, sequence_number: SequenceNumber::UNKNOWN };
        let (_, to) = decode_request::<ListReq>(&req(&body, VENDOR_FASTDDS, Some(rel))).unwrap();
        assert_eq!(
            to.related_sample_identity(),
            Some(SampleIdentity { writer_guid: reader, sequence_number: SequenceNumber::from(42i64) })
        );
        let reply = encode_reply(&7u32, &to).unwrap();
        assert_eq!(reply, 7u32.to_le_bytes());
    }

    #[test]
    fn cyclone_layout_from_other_vendor_is_found() {
        let mut body = cdr_encoding::to_vec::<_, LittleEndian>(&(9u64, 1i64)).unwrap();
        body.extend(cdr_encoding::to_vec::<_, LittleEndian>(&sample()).unwrap());
        let (_, to) = decode_request::<ListReq>(&req(&body, VENDOR_RUSTDDS, None)).unwrap();
        assert_eq!(to, ReplyTo::Cyclone { guid: 9, seq: 1 });
    }

    #[test]
    fn garbage_is_an_error_not_a_panic() {
        for body in [&[][..], &[1, 2, 3][..], &[0xff; 40][..]] {
            let e = decode_request::<ListReq>(&req(body, VENDOR_CYCLONE, None)).unwrap_err();
            assert!(matches!(e, RpcError::Undecodable { .. }), "{e}");
        }
        let mut r = req(&[0; 8], VENDOR_CYCLONE, None);
        r.encoding = RepresentationIdentifier::PL_CDR_LE;
        assert!(matches!(decode_request::<ListReq>(&r), Err(RpcError::Representation(_))));
    }
}
