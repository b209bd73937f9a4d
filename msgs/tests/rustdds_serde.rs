//! The serde derives against RustDDS's CDR serializer (the `cdr-encoding` crate: RustDDS's
//! `serialization::to_vec` re-exports it and `CDRSerializerAdapter::to_bytes` calls its
//! `to_writer`), i.e. what ros2-client publishes when handed these structs: the same body bytes
//! as our codec, and either side decodes the other.

mod common;

use byteorder::{BigEndian, LittleEndian};
use common::{assert_same_bytes, for_each_type, PerType, Sample};
use sssmnet_msgs::cdr::{CDR_BE, CDR_LE};
use sssmnet_msgs::sensor_msgs::CameraInfo;

struct SameAsRustDds;

impl PerType for SameAsRustDds {
    fn check<T: Sample>(&mut self, samples: Vec<T>) {
        for (i, msg) in samples.into_iter().enumerate() {
            let label = format!("{}[{i}]", T::TYPE_NAME);
            let ours = msg.encode();
            assert_eq!(ours[..4], CDR_LE, "{label}: encapsulation");
            let body = cdr_encoding::to_vec::<T, LittleEndian>(&msg).expect("RustDDS serialises");
            assert_same_bytes(&label, &ours[4..], &body);

            let (theirs, used) = cdr_encoding::from_bytes::<T, LittleEndian>(&ours[4..])
                .unwrap_or_else(|e| panic!("{label}: RustDDS decoding ours: {e}"));
            assert_eq!(theirs, msg, "{label}: RustDDS decoding ours");
            assert_eq!(used, ours.len() - 4, "{label}: RustDDS consumed the whole body");

            // Big-endian bodies (RustDDS with `BigEndian`) decode too, given the CDR_BE header.
            let be = [&CDR_BE[..], &cdr_encoding::to_vec::<T, BigEndian>(&msg).unwrap()].concat();
            assert_eq!(T::decode(&be).unwrap_or_else(|e| panic!("{label}: BE: {e}")), msg, "{label}: BE");
        }
    }
}

#[test]
fn serde_derives_match_rustdds_cdr() {
    for_each_type(&mut SameAsRustDds);
}

/// How RustDDS's serde CDR treats the two array kinds: `Vec<f64>` goes through `serialize_seq`
/// (u32 count, then elements), `[f64; N]` through `serialize_tuple` (elements only), which is
/// exactly `float64[]` vs `float64[9]` in CDR.
#[test]
fn rustdds_writes_count_for_vec_but_not_for_fixed_array() {
    let d: Vec<f64> = vec![1.0, 2.0];
    let seq = cdr_encoding::to_vec::<_, LittleEndian>(&d).unwrap();
    assert_eq!(seq[..4], 2u32.to_le_bytes());
    assert_eq!(seq.len(), 4 + 4 + 16, "count, padding to 8, two f64");

    let k = [1.0f64; 9];
    let arr = cdr_encoding::to_vec::<_, LittleEndian>(&k).unwrap();
    assert_eq!(arr.len(), 9 * 8, "no count before a fixed array");
    assert_eq!(arr[..8], 1.0f64.to_le_bytes());

    let info = CameraInfo { d, k, ..CameraInfo::default() };
    let body = cdr_encoding::to_vec::<_, LittleEndian>(&info).unwrap();
    assert_eq!(body, info_encode_body(&info));
}

fn info_encode_body(info: &CameraInfo) -> Vec<u8> {
    use sssmnet_msgs::RosMessage;
    info.encode()[4..].to_vec()
}
