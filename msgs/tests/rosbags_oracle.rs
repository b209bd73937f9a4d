//! Our CDR, definitions and type hashes against independent implementations: rosbags (CDR
//! serializer/deserializer, `.msg` parser, RIHS01 hashing) and mcap_ros2 (decoding from the schema
//! text alone, as MCAP tools do). Requires `<workspace>/.venv/bin/python`; fails without it.

mod common;

use common::{assert_same_bytes, for_each_type, hex, oracle, unhex, PerType, Sample};
use serde_json::{json, Value};

/// Checks one group of answers (indexes into the whole batch's answers).
type Check = Box<dyn Fn(&[Value])>;

/// Collects requests for every sample, then checks the answers, so Python starts once per test.
#[derive(Default)]
struct Batch {
    requests: Vec<Value>,
    checks: Vec<Check>,
}

impl Batch {
    fn run(self) {
        let answers = oracle(&self.requests);
        for check in &self.checks {
            check(&answers);
        }
    }
}

fn from_json<T: Sample>(label: &str, v: &Value) -> T {
    serde_json::from_value(v.clone()).unwrap_or_else(|e| panic!("{label}: reference JSON {v}: {e}"))
}

/// rosbags serialises the same fields to the very same bytes, and each side decodes the other.
struct CdrBothWays(Batch);

impl PerType for CdrBothWays {
    fn check<T: Sample>(&mut self, samples: Vec<T>) {
        for (i, msg) in samples.into_iter().enumerate() {
            let label = format!("{}[{i}]", T::TYPE_NAME);
            let ours = msg.encode();
            let at = self.0.requests.len();
            self.0.requests.push(json!({
                "op": "serialize", "type": T::TYPE_NAME, "msg": serde_json::to_value(&msg).unwrap(),
            }));
            self.0.requests.push(json!({"op": "deserialize", "type": T::TYPE_NAME, "hex": hex(&ours)}));
            self.0.checks.push(Box::new(move |answers| {
                let theirs = unhex(answers[at]["hex"].as_str().expect("hex answer"));
                assert_same_bytes(&label, &ours, &theirs);
                let decoded = T::decode(&theirs).unwrap_or_else(|e| panic!("{label}: {e}"));
                assert_eq!(decoded, msg, "{label}: decoding rosbags' bytes");
                let read_back: T = from_json(&label, &answers[at + 1]["msg"]);
                assert_eq!(read_back, msg, "{label}: rosbags decoding our bytes");
            }));
        }
    }
}

#[test]
fn cdr_is_byte_identical_to_rosbags_both_ways() {
    let mut c = CdrBothWays(Batch::default());
    for_each_type(&mut c);
    assert!(c.0.requests.len() >= 40, "every type has samples");
    c.0.run();
}

/// Our `definition()` text parses with rosbags into exactly the official (Humble store) field
/// lists, and mcap_ros2, given only that text as the MCAP schema, decodes our bytes to our values.
struct Definitions(Batch);

impl PerType for Definitions {
    fn check<T: Sample>(&mut self, samples: Vec<T>) {
        let text = T::definition();
        let at = self.0.requests.len();
        self.0.requests.push(json!({"op": "parse_msgdef", "type": T::TYPE_NAME, "text": text}));
        self.0.requests.push(json!({"op": "type_hash", "type": T::TYPE_NAME}));
        let label = T::TYPE_NAME;
        self.0.checks.push(Box::new(move |answers| {
            let types = answers[at]["types"].as_object().expect("types answer");
            assert!(types.contains_key(label), "{label}: parsed types {types:?}");
            for (name, same) in types {
                assert_eq!(
                    same,
                    &json!(true),
                    "{label}: `{name}` parsed from our text differs from the official definition"
                );
            }
            assert_eq!(Some(answers[at + 1]["hash"].as_str().expect("hash")), T::TYPE_HASH, "{label}: RIHS01");
        }));
        for (i, msg) in samples.into_iter().enumerate() {
            let label = format!("{}[{i}]", T::TYPE_NAME);
            let at = self.0.requests.len();
            self.0.requests.push(json!({
                "op": "mcap_decode", "type": T::TYPE_NAME, "text": text, "hex": hex(&msg.encode()),
            }));
            self.0.checks.push(Box::new(move |answers| {
                let decoded: T = from_json(&label, &answers[at]["msg"]);
                assert_eq!(decoded, msg, "{label}: mcap_ros2 decoding with our schema");
            }));
        }
    }
}

#[test]
fn definitions_parse_as_official_and_drive_mcap_ros2_decoding() {
    let mut c = Definitions(Batch::default());
    for_each_type(&mut c);
    c.0.run();
}

#[test]
fn definitions_name_every_transitive_dependency() {
    use sssmnet_msgs::sensor_msgs::{CameraInfo, Image};
    use sssmnet_msgs::stereo_msgs::DisparityImage;
    use sssmnet_msgs::RosMessage;
    let cases = [
        (Image::TYPE_NAME, Image::definition(), vec!["std_msgs/msg/Header", "builtin_interfaces/msg/Time"]),
        (
            CameraInfo::TYPE_NAME,
            CameraInfo::definition(),
            vec!["std_msgs/msg/Header", "builtin_interfaces/msg/Time", "sensor_msgs/msg/RegionOfInterest"],
        ),
        (
            DisparityImage::TYPE_NAME,
            DisparityImage::definition(),
            vec![
                "std_msgs/msg/Header",
                "builtin_interfaces/msg/Time",
                "sensor_msgs/msg/Image",
                "sensor_msgs/msg/RegionOfInterest",
            ],
        ),
    ];
    let requests: Vec<Value> =
        cases.iter().map(|(ty, text, _)| json!({"op": "parse_msgdef", "type": ty, "text": text})).collect();
    for ((ty, _, deps), answer) in cases.iter().zip(oracle(&requests)) {
        let mut got: Vec<&str> = answer["types"].as_object().unwrap().keys().map(String::as_str).collect();
        let mut want: Vec<&str> = deps.iter().copied().chain([*ty]).collect();
        got.sort_unstable();
        want.sort_unstable();
        assert_eq!(got, want, "{ty}: types defined by its ros2msg text");
    }
}
