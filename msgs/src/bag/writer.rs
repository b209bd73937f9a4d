//! Writing rosbag2-compatible MCAP, the way `ros2 bag record -s mcap` does: profile `ros2`,
//! schemas `ros2msg`, messages `cdr`, channel metadata `offered_qos_profiles` (and
//! `topic_type_hash` when known), and a metadata record `rosbag2` whose `serialized_metadata`
//! holds the bag metadata document.
//!
//! A path ending in `.mcap` becomes that single file; a path without extension becomes a
//! rosbag2 directory `path/` holding `<name>_0.mcap` and, on [`BagWriter::finish`], a version 9
//! `metadata.yaml`. A writer dropped without `finish` still leaves a readable MCAP file (the mcap
//! crate closes it), but no `metadata.yaml`; the reader accepts such directories.

use std::collections::{BTreeMap, HashMap};
use std::fs::{self, File};
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Metadata};

use super::error::{BagError, BagResult};
use super::metadata::{BagMetadata, FileInformation, TopicWithMessageCount, WRITTEN_VERSION};
use super::qos::QosProfile;

/// Chunk compression.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Compression {
    #[default]
    Zstd,
    Lz4,
    None,
}

/// How to write.
#[derive(Debug, Clone)]
pub struct WriterOptions {
    pub compression: Compression,
    /// Target uncompressed chunk size in bytes; a chunk is closed once it grows past this.
    pub chunk_size: u64,
    /// Stored as `ros_distro` and `ROS_DISTRO`; defaults to `$ROS_DISTRO` (or empty).
    pub ros_distro: String,
    /// `custom_data` of the bag metadata.
    pub custom_data: BTreeMap<String, String>,
}

impl Default for WriterOptions {
    fn default() -> Self {
        WriterOptions {
            compression: Compression::Zstd,
            chunk_size: mcap::WriteOptions::DEFAULT_CHUNK_SIZE,
            ros_distro: std::env::var("ROS_DISTRO").unwrap_or_default(),
            custom_data: BTreeMap::new(),
        }
    }
}

impl WriterOptions {
    pub fn with_compression(mut self, compression: Compression) -> Self {
        self.compression = compression;
        self
    }
}

/// A topic added to a [`BagWriter`]; valid only for the writer that returned it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct TopicId(u16);

struct Topic {
    name: String,
    type_name: String,
    qos: QosProfile,
    type_hash: String,
    channel_id: u16,
    message_count: u64,
    sequence: u32,
}

/// Where the output goes.
enum Layout {
    File,
    /// The bag directory; the MCAP file inside it is `BagWriter::mcap_path`.
    Directory(PathBuf),
}

/// Writes one bag. Messages may come in any time order.
pub struct BagWriter {
    layout: Layout,
    mcap_path: PathBuf,
    mcap: mcap::Writer<BufWriter<File>>,
    options: WriterOptions,
    topics: Vec<Topic>,
    by_name: HashMap<String, usize>,
    time_range: Option<(u64, u64)>,
}

impl BagWriter {
    /// Creates `path` (a `.mcap` file, or a bag directory when it has no extension). Refuses to
    /// replace anything that exists; missing parent directories are created.
    pub fn create(path: impl AsRef<Path>, options: WriterOptions) -> BagResult<BagWriter> {
        let path = path.as_ref();
        if path.exists() {
            return Err(BagError::usage(path, "already exists; not overwriting"));
        }
        let (layout, mcap_path) = match path.extension() {
            Some(ext) if ext == "mcap" => (Layout::File, path.to_path_buf()),
            Some(_) => {
                return Err(BagError::usage(path, "expected a `.mcap` file or a bag directory path without extension"))
            }
            None => {
                let name = path.file_name().ok_or_else(|| BagError::usage(path, "a bag directory needs a name"))?;
                let file_name = format!("{}_0.mcap", name.to_string_lossy());
                fs::create_dir_all(path).map_err(|e| BagError::io(path, e))?;
                (Layout::Directory(path.to_path_buf()), path.join(file_name))
            }
        };
        if let Some(parent) = mcap_path.parent().filter(|p| !p.as_os_str().is_empty()) {
            fs::create_dir_all(parent).map_err(|e| BagError::io(parent, e))?;
        }
        let file = File::create_new(&mcap_path).map_err(|e| BagError::io(&mcap_path, e))?;
        let compression = match options.compression {
            Compression::Zstd => Some(mcap::Compression::Zstd),
            Compression::Lz4 => Some(mcap::Compression::Lz4),
            Compression::None => None,
        };
        let mcap = mcap::WriteOptions::new()
            .profile("ros2")
            .library(format!("sssmnet-msgs/{} {}", env!("CARGO_PKG_VERSION"), mcap::LIBRARY_IDENTIFIER))
            .compression(compression)
            .chunk_size(Some(options.chunk_size.max(1)))
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(|e| BagError::mcap(&mcap_path, e))?;
        Ok(BagWriter {
            layout,
            mcap_path,
            mcap,
            options,
            topics: Vec::new(),
            by_name: HashMap::new(),
            time_range: None,
        })
    }

    /// The MCAP file being written (inside the directory for the directory form).
    pub fn mcap_path(&self) -> &Path {
        &self.mcap_path
    }

    /// Registers a topic. `schema_text` is the full `ros2msg` definition (dependencies included,
    /// as `ros2 bag record` stores it; an IDL definition is recognised and stored as `ros2idl`).
    /// `type_hash` is the `RIHS01_...` hash, stored when given.
    pub fn add_topic(
        &mut self,
        name: &str,
        schema_name: &str,
        schema_text: &str,
        qos: &QosProfile,
        type_hash: Option<&str>,
    ) -> BagResult<TopicId> {
        if name.is_empty() || schema_name.is_empty() {
            return Err(BagError::usage(&self.mcap_path, "a topic needs a name and a type"));
        }
        if self.by_name.contains_key(name) {
            return Err(BagError::usage(&self.mcap_path, format!("topic `{name}` added twice")));
        }
        let io_err = |e| BagError::mcap(&self.mcap_path, e);
        let encoding =
            if schema_text.starts_with(&format!("{}\nIDL: ", "=".repeat(80))) { "ros2idl" } else { "ros2msg" };
        let schema_id = self.mcap.add_schema(schema_name, encoding, schema_text.as_bytes()).map_err(io_err)?;
        let mut metadata = BTreeMap::new();
        metadata.insert("offered_qos_profiles".to_string(), QosProfile::list_to_yaml(std::slice::from_ref(qos)));
        if let Some(hash) = type_hash {
            metadata.insert("topic_type_hash".to_string(), hash.to_string());
        }
        let channel_id = self.mcap.add_channel(schema_id, name, "cdr", &metadata).map_err(io_err)?;
        self.by_name.insert(name.to_string(), self.topics.len());
        self.topics.push(Topic {
            name: name.to_string(),
            type_name: schema_name.to_string(),
            qos: *qos,
            type_hash: type_hash.unwrap_or_default().to_string(),
            channel_id,
            message_count: 0,
            sequence: 0,
        });
        Ok(TopicId((self.topics.len() - 1) as u16))
    }

    /// Writes one CDR-serialized message. Times are nanoseconds since the epoch.
    pub fn write(&mut self, topic: TopicId, log_time_ns: u64, publish_time_ns: u64, cdr: &[u8]) -> BagResult<()> {
        let Some(entry) = self.topics.get_mut(topic.0 as usize) else {
            return Err(BagError::usage(&self.mcap_path, format!("unknown topic id {}", topic.0)));
        };
        let header = MessageHeader {
            channel_id: entry.channel_id,
            sequence: entry.sequence,
            log_time: log_time_ns,
            publish_time: publish_time_ns,
        };
        self.mcap.write_to_known_channel(&header, cdr).map_err(|e| BagError::mcap(&self.mcap_path, e))?;
        entry.sequence = entry.sequence.wrapping_add(1);
        entry.message_count += 1;
        self.time_range = Some(match self.time_range {
            None => (log_time_ns, log_time_ns),
            Some((lo, hi)) => (lo.min(log_time_ns), hi.max(log_time_ns)),
        });
        Ok(())
    }

    /// The bag metadata as it stands; what `finish` writes.
    pub fn metadata(&self) -> BagMetadata {
        let file_name = self.mcap_path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        // rosbag2 records an empty bag as starting at the largest time point.
        let (start, duration) = match self.time_range {
            Some((lo, hi)) => (lo, hi - lo),
            None => (i64::MAX as u64, 0),
        };
        let message_count = self.topics.iter().map(|t| t.message_count).sum();
        BagMetadata {
            version: WRITTEN_VERSION,
            storage_identifier: "mcap".into(),
            duration_ns: duration,
            starting_time_ns: start,
            message_count,
            topics: self
                .topics
                .iter()
                .map(|t| TopicWithMessageCount {
                    name: t.name.clone(),
                    type_name: t.type_name.clone(),
                    serialization_format: "cdr".into(),
                    offered_qos_profiles: vec![t.qos],
                    type_description_hash: t.type_hash.clone(),
                    message_count: t.message_count,
                })
                .collect(),
            compression_format: String::new(),
            compression_mode: String::new(),
            relative_file_paths: vec![file_name.clone()],
            files: vec![FileInformation {
                path: file_name,
                starting_time_ns: start,
                duration_ns: duration,
                message_count,
            }],
            custom_data: self.options.custom_data.clone(),
            ros_distro: self.options.ros_distro.clone(),
        }
    }

    /// Writes the `rosbag2` metadata record, the summary and footer, flushes and syncs the
    /// file, then writes `metadata.yaml` for the directory form.
    pub fn finish(self) -> BagResult<()> {
        let metadata = self.metadata();
        let BagWriter { layout, mcap_path, mut mcap, options, .. } = self;
        let mcap_err = |e| BagError::mcap(&mcap_path, e);
        let record = Metadata {
            name: "rosbag2".into(),
            metadata: BTreeMap::from([
                ("serialized_metadata".to_string(), metadata.to_serialized_metadata()),
                ("ROS_DISTRO".to_string(), options.ros_distro.clone()),
            ]),
        };
        mcap.write_metadata(&record).map_err(mcap_err)?;
        mcap.finish().map_err(mcap_err)?;
        let file = mcap.into_inner().into_inner().map_err(|e| BagError::io(&mcap_path, e.into_error()))?;
        file.sync_all().map_err(|e| BagError::io(&mcap_path, e))?;
        if let Layout::Directory(dir) = layout {
            // Written aside and renamed, so a crash never leaves a half-written metadata.yaml.
            let yaml_path = dir.join("metadata.yaml");
            let tmp_path = dir.join("metadata.yaml.tmp");
            fs::write(&tmp_path, metadata.to_yaml()).map_err(|e| BagError::io(&tmp_path, e))?;
            fs::rename(&tmp_path, &yaml_path).map_err(|e| BagError::io(&yaml_path, e))?;
        }
        Ok(())
    }
}
