//! Shared by the integration tests: sample messages of every type (chosen to exercise alignment:
//! odd-length strings, padded image rows, empty sequences, negative stamps) and the runner for the
//! Python reference in `tests/py/rosbags_oracle.py`.
#![allow(dead_code)] // each test crate uses a different part

use std::fmt::Debug;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use serde::de::DeserializeOwned;
use serde::Serialize;
use serde_json::Value;
use sssmnet_msgs::builtin_interfaces::Time;
use sssmnet_msgs::diagnostic_msgs::{DiagnosticArray, DiagnosticStatus, KeyValue};
use sssmnet_msgs::rosgraph_msgs::Clock;
use sssmnet_msgs::sensor_msgs::{CameraInfo, CompressedImage, Image, PointCloud2, PointField, RegionOfInterest};
use sssmnet_msgs::std_msgs::Header;
use sssmnet_msgs::stereo_msgs::DisparityImage;
use sssmnet_msgs::RosMessage;

/// Everything a test needs of a message type.
pub trait Sample: RosMessage + Serialize + DeserializeOwned + PartialEq + Debug + Clone + 'static {}
impl<T: RosMessage + Serialize + DeserializeOwned + PartialEq + Debug + Clone + 'static> Sample for T {}

/// A check run once per message type with that type's samples.
pub trait PerType {
    fn check<T: Sample>(&mut self, samples: Vec<T>);
}

pub fn for_each_type(c: &mut impl PerType) {
    c.check(times());
    c.check(headers());
    c.check(rois());
    c.check(images());
    c.check(camera_infos());
    c.check(disparity_images());
    c.check(key_values());
    c.check(diagnostic_statuses());
    c.check(diagnostic_arrays());
    c.check(clocks());
    c.check(compressed_images());
    c.check(point_fields());
    c.check(point_clouds());
}

pub fn compressed_images() -> Vec<CompressedImage> {
    vec![
        CompressedImage {
            header: Header::new(Time { sec: 7, nanosec: 8 }, "left"),
            format: "rgb8; jpeg compressed bgr8".into(),
            data: vec![0xff, 0xd8, 0xff, 0xe0, 1, 2, 3],
        },
        CompressedImage { format: "mono8; jpeg compressed ".into(), ..CompressedImage::default() },
    ]
}

pub fn point_fields() -> Vec<PointField> {
    vec![
        PointField { name: "x".into(), offset: 0, datatype: PointField::FLOAT32, count: 1 },
        PointField { name: "rgb".into(), offset: 12, datatype: PointField::FLOAT32, count: 1 },
        PointField::default(),
    ]
}

pub fn point_clouds() -> Vec<PointCloud2> {
    vec![
        PointCloud2 {
            header: Header::new(Time { sec: 9, nanosec: 10 }, "left_camera_optical_frame"),
            height: 1,
            width: 2,
            fields: point_fields(),
            is_bigendian: false,
            point_step: 16,
            row_step: 32,
            data: (0u8..32).collect(),
            is_dense: true,
        },
        PointCloud2::default(),
    ]
}

pub fn times() -> Vec<Time> {
    vec![
        Time { sec: 1_714_000_000, nanosec: 123_456_789 },
        Time { sec: -7, nanosec: 999_999_999 },
        Time { sec: i32::MAX, nanosec: 0 },
    ]
}

pub fn headers() -> Vec<Header> {
    vec![
        Header::new(Time { sec: 12, nanosec: 34 }, "cam"), // 3 chars + NUL: ends aligned
        Header::new(Time { sec: -1, nanosec: 5 }, "left_camera_optical_frame"), // 25 + NUL
        Header::new(Time::default(), ""),
        Header::new(Time { sec: 3, nanosec: 4 }, "καμερα"), // multi-byte UTF-8
    ]
}

pub fn rois() -> Vec<RegionOfInterest> {
    vec![
        RegionOfInterest { x_offset: 8, y_offset: 4, height: 472, width: 632, do_rectify: true },
        RegionOfInterest::default(),
    ]
}

pub fn images() -> Vec<Image> {
    vec![
        // 3x2 bgr8 with 3 bytes of row padding; "bgr8" + NUL = 5 bytes, so is_bigendian sits at
        // an odd offset and step needs padding.
        Image {
            header: Header::new(Time { sec: 100, nanosec: 200 }, "left"),
            height: 2,
            width: 3,
            encoding: "bgr8".into(),
            is_bigendian: 0,
            step: 12,
            data: (0u8..24).map(|i| i.wrapping_mul(37)).collect(),
        },
        Image {
            header: Header::new(Time { sec: 1, nanosec: 2 }, "disp"),
            height: 1,
            width: 2,
            encoding: "32FC1".into(),
            is_bigendian: 1,
            step: 8,
            data: [1.5f32.to_be_bytes(), (-2.25f32).to_be_bytes()].concat(),
        },
        Image { encoding: "mono16".into(), ..Image::default() },
    ]
}

fn plumb_bob_info(frame: &str, tx: f64) -> CameraInfo {
    CameraInfo {
        header: Header::new(Time { sec: 1_700_000_001, nanosec: 999 }, frame),
        height: 480,
        width: 640,
        distortion_model: "plumb_bob".into(),
        d: vec![-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05, 0.0],
        k: [458.654, 0.0, 367.215, 0.0, 457.296, 248.375, 0.0, 0.0, 1.0],
        r: [0.99, -0.01, 0.02, 0.01, 0.99, -0.03, -0.02, 0.03, 0.99],
        p: [435.2, 0.0, 367.4, tx, 0.0, 435.2, 252.2, 0.0, 0.0, 0.0, 1.0, 0.0],
        binning_x: 1,
        binning_y: 2,
        roi: RegionOfInterest { x_offset: 1, y_offset: 2, height: 3, width: 4, do_rectify: true },
    }
}

pub fn camera_infos() -> Vec<CameraInfo> {
    vec![
        plumb_bob_info("left_optical", 0.0),
        plumb_bob_info("r", -435.2 * 0.11),
        // Empty `d` right before the 8-aligned `k`; 11-char model name.
        CameraInfo { distortion_model: "equidistant".into(), d: vec![], ..plumb_bob_info("", 0.0) },
    ]
}

pub fn disparity_images() -> Vec<DisparityImage> {
    let header = Header::new(Time { sec: 55, nanosec: 66 }, "left_rect");
    let pixels = [0.5f32, 12.25, -1.0, 191.9375, 3.0, 7.125];
    let image = Image::from_mono_f32(header.clone(), 3, 2, &pixels).expect("valid 3x2 image");
    vec![
        DisparityImage {
            header,
            image,
            f: 995.5,
            t: 0.193,
            valid_window: RegionOfInterest { x_offset: 1, y_offset: 0, height: 2, width: 2, do_rectify: false },
            min_disparity: 0.0,
            max_disparity: 192.0,
            delta_d: 0.0625,
        },
        DisparityImage::default(),
    ]
}

pub fn key_values() -> Vec<KeyValue> {
    vec![KeyValue::new("fps", "29.97"), KeyValue::new("", "x"), KeyValue::new("latency_ms", "")]
}

pub fn diagnostic_statuses() -> Vec<DiagnosticStatus> {
    vec![
        DiagnosticStatus {
            level: DiagnosticStatus::WARN,
            name: "sssmnet: stereo depth".into(),
            message: "slow".into(),
            hardware_id: "".into(),
            values: key_values(),
        },
        DiagnosticStatus { level: DiagnosticStatus::STALE, ..DiagnosticStatus::default() },
    ]
}

pub fn diagnostic_arrays() -> Vec<DiagnosticArray> {
    vec![
        DiagnosticArray {
            header: Header::new(Time { sec: 9, nanosec: 8 }, "base_link"),
            status: diagnostic_statuses(),
        },
        DiagnosticArray::default(),
    ]
}

pub fn clocks() -> Vec<Clock> {
    vec![Clock { clock: Time { sec: 42, nanosec: 500_000_000 } }]
}

/// The workspace's virtual environment interpreter (CI creates it; the tests need it).
pub fn venv_python() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python")
}

/// Sends `requests` to the Python reference and returns its answers, failing the test on any
/// problem (missing interpreter included: these tests must not silently pass without it).
pub fn oracle(requests: &[Value]) -> Vec<Value> {
    let python = venv_python();
    assert!(
        python.exists(),
        "{} is missing: the CDR/definition tests compare against rosbags and mcap_ros2 and do not \
         skip. Create it at the workspace root: `python3.11 -m venv .venv && .venv/bin/pip install \
         rosbags mcap-ros2-support numpy`",
        python.display()
    );
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/py/rosbags_oracle.py");
    let mut child = Command::new(&python)
        .arg(&script)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", python.display()));
    let input = serde_json::to_vec(requests).expect("requests serialise");
    // A write error means Python died early; its stderr below says why.
    let _ = child.stdin.take().expect("piped stdin").write_all(&input);
    let out = child.wait_with_output().expect("python ran");
    assert!(
        out.status.success(),
        "{} failed ({}):\n{}",
        script.display(),
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let answers: Vec<Value> = serde_json::from_slice(&out.stdout).expect("oracle answers JSON");
    assert_eq!(answers.len(), requests.len(), "one answer per request");
    for (req, ans) in requests.iter().zip(&answers) {
        if let Some(err) = ans.get("error") {
            panic!("oracle failed on {} {}:\n{}", req["op"], req["type"], err.as_str().unwrap_or(""));
        }
    }
    answers
}

pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

pub fn unhex(s: &str) -> Vec<u8> {
    (0..s.len()).step_by(2).map(|i| u8::from_str_radix(&s[i..i + 2], 16).expect("hex from oracle")).collect()
}

/// Asserts byte equality, pointing at the first differing offset.
pub fn assert_same_bytes(label: &str, ours: &[u8], theirs: &[u8]) {
    if ours != theirs {
        let at = ours.iter().zip(theirs).position(|(a, b)| a != b).unwrap_or(ours.len().min(theirs.len()));
        panic!(
            "{label}: CDR differs at byte {at} (ours {} bytes, reference {} bytes)\n ours: {}\n ref:  {}",
            ours.len(),
            theirs.len(),
            hex(ours),
            hex(theirs)
        );
    }
}

/// xorshift64*: deterministic, dependency-free noise for the fuzz-style tests.
pub struct Noise(pub u64);

impl Noise {
    pub fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    /// Uniform in 0..n (0 for n = 0).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}
