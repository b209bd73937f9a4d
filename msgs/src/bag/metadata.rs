//! rosbag2 `metadata.yaml` (root key `rosbag2_bagfile_information`), read from any version and
//! written as version 9. The same document, without the root key, is what rosbag2 embeds in an
//! MCAP metadata record named `rosbag2` under `serialized_metadata`.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use serde_yaml::Value;

use super::qos::QosProfile;

/// Root key of `metadata.yaml`.
pub const ROOT_KEY: &str = "rosbag2_bagfile_information";
/// The metadata version this module writes.
pub const WRITTEN_VERSION: u32 = 9;

/// A parsed `metadata.yaml`. Times are nanoseconds.
#[derive(Debug, Clone, PartialEq)]
pub struct BagMetadata {
    pub version: u32,
    pub storage_identifier: String,
    pub duration_ns: u64,
    pub starting_time_ns: u64,
    pub message_count: u64,
    pub topics: Vec<TopicWithMessageCount>,
    /// Non-empty means file or message compression, which the reader does not support.
    pub compression_format: String,
    pub compression_mode: String,
    pub relative_file_paths: Vec<String>,
    pub files: Vec<FileInformation>,
    pub custom_data: BTreeMap<String, String>,
    pub ros_distro: String,
}

/// One entry of `topics_with_message_count`.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicWithMessageCount {
    pub name: String,
    /// e.g. `sensor_msgs/msg/Image`.
    pub type_name: String,
    pub serialization_format: String,
    pub offered_qos_profiles: Vec<QosProfile>,
    /// `RIHS01_...`, empty when unknown.
    pub type_description_hash: String,
    pub message_count: u64,
}

/// One entry of `files` (metadata version >= 5).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FileInformation {
    pub path: String,
    pub starting_time_ns: u64,
    pub duration_ns: u64,
    pub message_count: u64,
}

// The serde mirror of the YAML layout. Field order is the order rosbag2 writes.

#[derive(Deserialize, Serialize)]
struct Root {
    rosbag2_bagfile_information: Raw,
}

#[derive(Deserialize, Serialize)]
struct Raw {
    version: u32,
    storage_identifier: String,
    #[serde(default)]
    duration: Nanoseconds,
    #[serde(default)]
    starting_time: NanosecondsSinceEpoch,
    #[serde(default)]
    message_count: u64,
    #[serde(default)]
    topics_with_message_count: Vec<RawTopicCount>,
    #[serde(default)]
    compression_format: String,
    #[serde(default)]
    compression_mode: String,
    #[serde(default)]
    relative_file_paths: Vec<String>,
    #[serde(default)]
    files: Vec<RawFile>,
    // rosbags writes `null` for "none".
    #[serde(default)]
    custom_data: Option<BTreeMap<String, String>>,
    #[serde(default)]
    ros_distro: String,
}

#[derive(Deserialize, Serialize, Default)]
struct Nanoseconds {
    nanoseconds: u64,
}

#[derive(Deserialize, Serialize, Default)]
struct NanosecondsSinceEpoch {
    nanoseconds_since_epoch: u64,
}

#[derive(Deserialize, Serialize)]
struct RawTopicCount {
    topic_metadata: RawTopic,
    #[serde(default)]
    message_count: u64,
}

#[derive(Deserialize, Serialize)]
struct RawTopic {
    name: String,
    #[serde(rename = "type")]
    type_name: String,
    #[serde(default)]
    serialization_format: String,
    // A string up to v8, a list from v9; parsed by `QosProfile::list_from_value`.
    #[serde(default)]
    offered_qos_profiles: Value,
    #[serde(default)]
    type_description_hash: String,
}

#[derive(Deserialize, Serialize)]
struct RawFile {
    path: String,
    #[serde(default)]
    starting_time: NanosecondsSinceEpoch,
    #[serde(default)]
    duration: Nanoseconds,
    #[serde(default)]
    message_count: u64,
}

impl BagMetadata {
    /// Parses `metadata.yaml`, or the same document without the root key (the MCAP
    /// `serialized_metadata` form). The error says which field is wrong.
    pub fn from_yaml(text: &str) -> Result<BagMetadata, String> {
        let document: Value = serde_yaml::from_str(text).map_err(|e| e.to_string())?;
        let inner = match document.get(ROOT_KEY) {
            Some(inner) => inner.clone(),
            None => document,
        };
        let raw: Raw = serde_yaml::from_value(inner).map_err(|e| e.to_string())?;
        let topics = raw
            .topics_with_message_count
            .into_iter()
            .map(|t| {
                let qos = QosProfile::list_from_value(&t.topic_metadata.offered_qos_profiles)
                    .map_err(|e| format!("topic {}: {e}", t.topic_metadata.name))?;
                Ok(TopicWithMessageCount {
                    name: t.topic_metadata.name,
                    type_name: t.topic_metadata.type_name,
                    serialization_format: t.topic_metadata.serialization_format,
                    offered_qos_profiles: qos,
                    type_description_hash: t.topic_metadata.type_description_hash,
                    message_count: t.message_count,
                })
            })
            .collect::<Result<Vec<_>, String>>()?;
        Ok(BagMetadata {
            version: raw.version,
            storage_identifier: raw.storage_identifier,
            duration_ns: raw.duration.nanoseconds,
            starting_time_ns: raw.starting_time.nanoseconds_since_epoch,
            message_count: raw.message_count,
            topics,
            compression_format: raw.compression_format,
            compression_mode: raw.compression_mode,
            relative_file_paths: raw.relative_file_paths,
            files: raw
                .files
                .into_iter()
                .map(|f| FileInformation {
                    path: f.path,
                    starting_time_ns: f.starting_time.nanoseconds_since_epoch,
                    duration_ns: f.duration.nanoseconds,
                    message_count: f.message_count,
                })
                .collect(),
            custom_data: raw.custom_data.unwrap_or_default(),
            ros_distro: raw.ros_distro,
        })
    }

    fn to_raw(&self) -> Raw {
        Raw {
            version: self.version,
            storage_identifier: self.storage_identifier.clone(),
            duration: Nanoseconds { nanoseconds: self.duration_ns },
            starting_time: NanosecondsSinceEpoch { nanoseconds_since_epoch: self.starting_time_ns },
            message_count: self.message_count,
            topics_with_message_count: self
                .topics
                .iter()
                .map(|t| RawTopicCount {
                    topic_metadata: RawTopic {
                        name: t.name.clone(),
                        type_name: t.type_name.clone(),
                        serialization_format: t.serialization_format.clone(),
                        offered_qos_profiles: QosProfile::list_to_value(&t.offered_qos_profiles),
                        type_description_hash: t.type_description_hash.clone(),
                    },
                    message_count: t.message_count,
                })
                .collect(),
            compression_format: self.compression_format.clone(),
            compression_mode: self.compression_mode.clone(),
            relative_file_paths: self.relative_file_paths.clone(),
            files: self
                .files
                .iter()
                .map(|f| RawFile {
                    path: f.path.clone(),
                    starting_time: NanosecondsSinceEpoch { nanoseconds_since_epoch: f.starting_time_ns },
                    duration: Nanoseconds { nanoseconds: f.duration_ns },
                    message_count: f.message_count,
                })
                .collect(),
            custom_data: Some(self.custom_data.clone()),
            ros_distro: self.ros_distro.clone(),
        }
    }

    /// `metadata.yaml` text: the root key and the v9 list form of QoS profiles.
    pub fn to_yaml(&self) -> String {
        serde_yaml::to_string(&Root { rosbag2_bagfile_information: self.to_raw() })
            .expect("metadata of strings, integers and maps always serializes")
    }

    /// The document without the root key, as rosbag2 stores it in the MCAP `rosbag2` record.
    pub fn to_serialized_metadata(&self) -> String {
        serde_yaml::to_string(&self.to_raw()).expect("metadata of strings, integers and maps always serializes")
    }
}
