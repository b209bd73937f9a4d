//! The CDR layer on its own: exact bytes for hand-computed layouts, typed errors for each kind of
//! bad input, and no panic (or runaway allocation) on truncated, corrupted or random buffers.

mod common;

use common::{for_each_type, Noise, PerType, Sample};
use sssmnet_msgs::builtin_interfaces::Time;
use sssmnet_msgs::cdr::{CdrError, CdrReader, CdrWriter, CDR_LE};
use sssmnet_msgs::diagnostic_msgs::DiagnosticArray;
use sssmnet_msgs::sensor_msgs::{Image, RegionOfInterest};
use sssmnet_msgs::std_msgs::Header;
use sssmnet_msgs::RosMessage;

#[test]
fn alignment_counts_from_after_the_header() {
    let mut w = CdrWriter::new();
    w.write_u8(0xaa);
    w.write_f64(1.0); // payload offset 1 -> 7 bytes of padding (not 3, as buffer offset 5 would give)
    w.write_bool(true);
    w.write_u16(0x0102); // offset 17 -> 1 byte padding
    w.write_u32(7); // offset 20, aligned
    let mut expected = CDR_LE.to_vec();
    expected.extend([0xaa, 0, 0, 0, 0, 0, 0, 0]);
    expected.extend(1.0f64.to_le_bytes());
    expected.extend([1, 0, 0x02, 0x01, 7, 0, 0, 0]);
    assert_eq!(w.into_bytes(), expected);
}

#[test]
fn header_layout_by_hand() {
    let h = Header::new(Time { sec: 1, nanosec: 2 }, "ab");
    let expected = [
        0, 1, 0, 0, // CDR_LE
        1, 0, 0, 0, 2, 0, 0, 0, // stamp
        3, 0, 0, 0, b'a', b'b', 0, // "ab": length counts the NUL
    ];
    assert_eq!(h.encode(), expected);
    assert_eq!(Header::decode(&expected), Ok(h));
}

#[test]
fn image_layout_by_hand() {
    let img = Image {
        header: Header::new(Time { sec: 0, nanosec: 0 }, ""),
        height: 1,
        width: 2,
        encoding: "mono8".into(),
        is_bigendian: 0,
        step: 2,
        data: vec![9, 8],
    };
    let mut expected = CDR_LE.to_vec();
    expected.extend([0; 8]); // stamp
    expected.extend([1, 0, 0, 0, 0, 0, 0, 0]); // "" = length 1 + NUL, 3 padding
    expected.extend([1, 0, 0, 0, 2, 0, 0, 0]); // height, width
    expected.extend([6, 0, 0, 0, b'm', b'o', b'n', b'o', b'8', 0]); // encoding
    expected.extend([0]); // is_bigendian, payload offset 34
    expected.extend([0, 2, 0, 0, 0]); // 1 padding, step
    expected.extend([2, 0, 0, 0, 9, 8]); // data: count, bytes
    assert_eq!(img.encode(), expected);
}

#[test]
fn big_endian_input_is_read() {
    let bytes = [0, 0, 0, 0, 0xff, 0xff, 0xff, 0xfe, 0, 0, 0, 9];
    assert_eq!(Time::decode(&bytes), Ok(Time { sec: -2, nanosec: 9 }));
}

#[test]
fn trailing_padding_is_ignored() {
    let mut bytes = Time { sec: 5, nanosec: 6 }.encode();
    bytes.extend([0, 0, 0]);
    assert_eq!(Time::decode(&bytes), Ok(Time { sec: 5, nanosec: 6 }));
}

#[test]
fn short_buffer_reports_where_and_how_much() {
    assert_eq!(Time::decode(&[0, 1]), Err(CdrError::UnexpectedEnd { needed: 4, at: 0, len: 2 }));
    assert_eq!(Time::decode(&[0, 1, 0, 0, 1, 0]), Err(CdrError::UnexpectedEnd { needed: 4, at: 4, len: 6 }));
    // A u8 at payload offset 0 then a u32: the 3 padding bytes count towards `needed`.
    let mut r = CdrReader::new(&[0, 1, 0, 0, 7, 0, 0]).unwrap();
    assert_eq!(r.read_u8(), Ok(7));
    assert_eq!(r.read_u32(), Err(CdrError::UnexpectedEnd { needed: 7, at: 5, len: 7 }));
}

#[test]
fn non_plain_cdr_encapsulations_are_rejected() {
    for found in [[0x00, 0x06], [0x00, 0x07], [0x00, 0x03], [0x01, 0x00]] {
        let bytes = [found[0], found[1], 0, 0, 0, 0, 0, 0, 0, 0, 0, 0];
        assert_eq!(Time::decode(&bytes), Err(CdrError::BadEncapsulation { found }));
    }
}

#[test]
fn bad_bool_names_the_field() {
    let mut bytes = RegionOfInterest { do_rectify: true, ..Default::default() }.encode();
    *bytes.last_mut().unwrap() = 2;
    assert_eq!(
        RegionOfInterest::decode(&bytes),
        Err(CdrError::BadBool { field: "RegionOfInterest.do_rectify", value: 2 })
    );
}

#[test]
fn bad_strings_name_the_field() {
    let good = Header::new(Time::default(), "ab").encode();

    let mut invalid = good.clone();
    invalid[16] = 0xff;
    assert_eq!(Header::decode(&invalid), Err(CdrError::InvalidUtf8 { field: "Header.frame_id" }));

    let mut no_nul = good.clone();
    *no_nul.last_mut().unwrap() = b'c';
    assert_eq!(Header::decode(&no_nul), Err(CdrError::MissingNul { field: "Header.frame_id", length: 3 }));

    let mut zero_length = good[..12].to_vec();
    zero_length.extend([0, 0, 0, 0]);
    assert_eq!(Header::decode(&zero_length), Err(CdrError::MissingNul { field: "Header.frame_id", length: 0 }));
}

#[test]
fn absurd_sequence_counts_fail_before_allocating() {
    let img = Image { encoding: "mono8".into(), ..Image::default() }.encode();
    let mut bytes = img.clone();
    let n = bytes.len();
    bytes[n - 4..].copy_from_slice(&u32::MAX.to_le_bytes());
    assert_eq!(
        Image::decode(&bytes),
        Err(CdrError::SequenceTooLong { field: "Image.data", count: u32::MAX, elem_size: 1, remaining: 0 })
    );

    // A DiagnosticArray claiming 4 billion statuses in 16 bytes.
    let mut arr = DiagnosticArray::default().encode();
    let n = arr.len();
    arr[n - 4..].copy_from_slice(&u32::MAX.to_le_bytes());
    arr.extend([0; 16]);
    assert!(matches!(
        DiagnosticArray::decode(&arr),
        Err(CdrError::SequenceTooLong { field: "DiagnosticArray.status", count: u32::MAX, remaining: 16, .. })
    ));
}

struct NeverPanics;

impl PerType for NeverPanics {
    fn check<T: Sample>(&mut self, samples: Vec<T>) {
        let mut noise = Noise(0x9e37_79b9_7f4a_7c15 ^ T::TYPE_NAME.len() as u64);
        for msg in samples {
            let good = msg.encode();
            // Every strict prefix is an error (the last field always reaches the end), and the
            // error is about running out of data.
            for cut in 0..good.len() {
                match T::decode(&good[..cut]) {
                    Err(CdrError::UnexpectedEnd { .. } | CdrError::SequenceTooLong { .. }) => {}
                    other => panic!("{}: prefix of {cut} bytes gave {other:?}", T::TYPE_NAME),
                }
            }
            // Corrupt a few bytes (keeping the header) many times: any result but a panic is fine.
            for _ in 0..2000 {
                let mut bad = good.clone();
                for _ in 0..1 + noise.below(4) {
                    let at = 4 + noise.below(bad.len().saturating_sub(4).max(1));
                    if let Some(b) = bad.get_mut(at) {
                        *b = noise.next() as u8;
                    }
                }
                let _ = T::decode(&bad);
            }
        }
        // Pure noise after a valid header, in many lengths.
        for len in 0..300 {
            let mut bytes = CDR_LE.to_vec();
            bytes.extend((0..len).map(|_| noise.next() as u8));
            let _ = T::decode(&bytes);
        }
    }
}

#[test]
fn truncated_corrupted_and_random_input_never_panics() {
    for_each_type(&mut NeverPanics);
}
