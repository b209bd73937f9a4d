//! Reading a bag: a single `.mcap` file, or a rosbag2 directory (`metadata.yaml` plus the files it
//! lists; a directory without `metadata.yaml`, as a crashed recording leaves it, is read from its
//! `.mcap` files in split order).
//!
//! [`BagReader::messages`] yields every intact message of every file in log-time order, then one
//! error per damaged file (one per damaged chunk with [`ReadOptions::skip_damaged_chunks`]). An
//! error is never followed by a message, so `for m in bag.messages() { let m = m?; ... }`
//! processes everything that can be read before failing.

use std::collections::{BTreeSet, HashMap, VecDeque};
use std::path::{Path, PathBuf};

use super::error::{BagError, BagResult};
use super::mcap_file::McapFile;
use super::metadata::BagMetadata;
use super::qos::QosProfile;
use super::stream::{FileStream, Pending};

/// Default [`ReadOptions::max_chunk_size`]: 256 MiB.
///
/// Chosen over a multiple of the compressed size because real chunks compress very unevenly: the
/// sample bag `bags/motorcycle.mcap` holds 20 identical frames in one 2.9 MB zstd chunk that
/// expands to 74 MB (26x). rosbag2 closes chunks at a few MiB, and one ROS message is at
/// most a few hundred MB in practice (an 8K RGBA image is 128 MiB), so 256 MiB refuses only
/// chunks no recorder writes, while bounding the memory a crafted one can take.
pub const DEFAULT_MAX_CHUNK_SIZE: u64 = 256 << 20;

/// How a bag is read: how much memory a chunk may take, and whether reading goes on past damage.
///
/// The default is strict: the first damaged record ends its file (the messages before it are
/// handed out, then the error). [`ReadOptions::tolerant`] goes on after damaged chunks and reads
/// the complete messages of a chunk cut off by the end of the file, which is what a replay with
/// `--allow-truncated` wants.
///
/// Memory: decoding a chunk allocates at most its declared uncompressed size, which must not
/// exceed `max_chunk_size`, plus the zstd window (at most `max_chunk_size` or zstd's default
/// limit of 128 MiB, whichever is larger; allocated by the C library), plus the
/// compressed record (which is in the file). The stream then holds the messages waiting for their
/// turn: one chunk's for files whose chunks are in time order, at most the file's messages
/// otherwise. So reading a file of `L` bytes takes at most about `3 * max_chunk_size + 2 * L`;
/// `msgs/tests/fuzz_readers.rs` checks that bound on damaged input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReadOptions {
    /// Largest uncompressed chunk accepted, in bytes; a chunk declaring more is reported as
    /// `Corrupt` without being decompressed, and one producing more than it declares is refused
    /// after `declared + 1` bytes. Default [`DEFAULT_MAX_CHUNK_SIZE`].
    pub max_chunk_size: u64,
    /// Go on after a damaged chunk or record (bad CRC, bad compression, a broken length): the
    /// damaged part is skipped, one `Corrupt` error per damage is reported after all messages,
    /// and reading continues at the next chunk, found from the summary's chunk index or, without
    /// a usable index, by searching for the next plausible chunk record. Default false.
    pub skip_damaged_chunks: bool,
    /// A chunk cut off by the end of the file (a recording that was killed; the file does not end
    /// with the MCAP magic) yields the complete messages before the cut, without the chunk CRC check (the CRC covers the whole chunk),
    /// then the `Truncated` error. Default false: the cut chunk yields nothing.
    pub read_cut_chunk: bool,
}

impl Default for ReadOptions {
    fn default() -> Self {
        ReadOptions { max_chunk_size: DEFAULT_MAX_CHUNK_SIZE, skip_damaged_chunks: false, read_cut_chunk: false }
    }
}

impl ReadOptions {
    /// Skips damaged chunks and reads a cut-off chunk up to the cut.
    pub fn tolerant() -> Self {
        ReadOptions { skip_damaged_chunks: true, read_cut_chunk: true, ..ReadOptions::default() }
    }
}

/// One message: raw CDR bytes plus what is needed to decode them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BagMessage {
    pub topic: String,
    /// e.g. `sensor_msgs/msg/Image`.
    pub schema_name: String,
    /// The channel's message encoding, `cdr` for ROS 2.
    pub encoding: String,
    /// Receive time, nanoseconds since the epoch.
    pub log_time: u64,
    /// Publish time as recorded (rosbag2 writes the receive time when it has no other).
    pub publish_time: u64,
    pub data: Vec<u8>,
}

/// A topic of the bag.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicInfo {
    pub name: String,
    /// e.g. `sensor_msgs/msg/Image`.
    pub schema_name: String,
    /// `ros2msg` or `ros2idl`; empty for a topic known only from `metadata.yaml`.
    pub schema_encoding: String,
    /// The message definition, lossily decoded as UTF-8.
    pub schema_text: String,
    pub message_encoding: String,
    /// From the files' statistics (or a scan of files without a summary), else
    /// `metadata.yaml`; `None` when nothing records it.
    pub message_count: Option<u64>,
    pub qos: Vec<QosProfile>,
    /// `RIHS01_...` type description hash, when recorded.
    pub type_hash: Option<String>,
}

/// An opened bag.
pub struct BagReader {
    path: PathBuf,
    files: Vec<McapFile>,
    metadata: Option<BagMetadata>,
    topics: Vec<TopicInfo>,
}

impl BagReader {
    /// Opens a `.mcap` file or a rosbag2 directory and reads what it contains. Files without a
    /// summary are scanned once here. A damaged file still opens; its damage is reported by
    /// [`BagReader::messages`] after its intact messages. Uses [`ReadOptions::default`].
    pub fn open(path: impl AsRef<Path>) -> BagResult<BagReader> {
        Self::open_with(path, &ReadOptions::default())
    }

    /// [`BagReader::open`] with explicit options.
    pub fn open_with(path: impl AsRef<Path>, options: &ReadOptions) -> BagResult<BagReader> {
        let path = path.as_ref();
        let (file_paths, metadata) = if path.is_dir() {
            directory_files(path)?
        } else if path.is_file() {
            (vec![path.to_path_buf()], None)
        } else {
            return Err(BagError::io(
                path,
                std::io::Error::new(std::io::ErrorKind::NotFound, "no such file or directory"),
            ));
        };
        let files = file_paths.iter().map(|p| McapFile::open(p, options)).collect::<BagResult<Vec<_>>>()?;
        let topics = collect_topics(&files, metadata.as_ref())?;
        Ok(BagReader { path: path.to_path_buf(), files, metadata, topics })
    }

    /// The path given to [`BagReader::open`].
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The MCAP files, in split order.
    pub fn file_paths(&self) -> impl Iterator<Item = &Path> {
        self.files.iter().map(|f| f.path.as_path())
    }

    /// `metadata.yaml`, for a directory that has one.
    pub fn metadata(&self) -> Option<&BagMetadata> {
        self.metadata.as_ref()
    }

    /// The Header profile of each file (`ros2` for rosbag2 files), in split order.
    pub fn profiles(&self) -> impl Iterator<Item = &str> {
        self.files.iter().map(|f| f.profile.as_str())
    }

    pub fn topics(&self) -> &[TopicInfo] {
        &self.topics
    }

    pub fn topic(&self, name: &str) -> Option<&TopicInfo> {
        self.topics.iter().find(|t| t.name == name)
    }

    /// Total number of messages, when known for every topic.
    pub fn message_count(&self) -> Option<u64> {
        self.topics.iter().map(|t| t.message_count).sum()
    }

    /// First and last log time over all files, when known.
    pub fn time_range(&self) -> Option<(u64, u64)> {
        self.files.iter().filter_map(|f| f.time_range).reduce(|(a, b), (c, d)| (a.min(c), b.max(d)))
    }

    /// All messages in log-time order (ties: file order), then the damage found, one error per
    /// damaged file.
    pub fn messages(&self) -> Messages<'_> {
        Messages::new(&self.files, None)
    }

    /// Like [`BagReader::messages`], restricted to the given topics (others are not copied).
    pub fn messages_on<S: AsRef<str>>(&self, topics: impl IntoIterator<Item = S>) -> Messages<'_> {
        let wanted = topics.into_iter().map(|s| s.as_ref().to_string()).collect();
        Messages::new(&self.files, Some(wanted))
    }
}

/// The files of a bag directory, and its metadata when present.
fn directory_files(dir: &Path) -> BagResult<(Vec<PathBuf>, Option<BagMetadata>)> {
    let yaml_path = dir.join("metadata.yaml");
    if !yaml_path.is_file() {
        return Ok((mcap_files_in(dir)?, None));
    }
    let text = std::fs::read_to_string(&yaml_path).map_err(|e| BagError::io(&yaml_path, e))?;
    let metadata = BagMetadata::from_yaml(&text).map_err(|e| BagError::metadata(&yaml_path, e))?;
    if metadata.storage_identifier != "mcap" {
        return Err(BagError::Unsupported {
            path: yaml_path,
            reason: format!("storage `{}` (only mcap bags are read)", metadata.storage_identifier),
        });
    }
    let mode = metadata.compression_mode.to_ascii_lowercase();
    if !metadata.compression_format.is_empty() || !(mode.is_empty() || mode == "none") {
        return Err(BagError::Unsupported {
            path: yaml_path,
            reason: format!(
                "rosbag2 {} compression `{}` (MCAP chunk compression is read; file and message \
                 compression are not)",
                metadata.compression_mode, metadata.compression_format
            ),
        });
    }
    let names: Vec<&str> = if metadata.relative_file_paths.is_empty() {
        metadata.files.iter().map(|f| f.path.as_str()).collect()
    } else {
        metadata.relative_file_paths.iter().map(String::as_str).collect()
    };
    if names.is_empty() {
        return Err(BagError::metadata(&yaml_path, "lists no files"));
    }
    let paths = names
        .into_iter()
        .map(|name| {
            let direct = dir.join(name);
            if direct.is_file() {
                return Ok(direct);
            }
            // Versions before 4 stored paths that include the bag directory's own name.
            if let Some(base) = Path::new(name).file_name() {
                let flat = dir.join(base);
                if flat.is_file() {
                    return Ok(flat);
                }
            }
            Err(BagError::io(
                &direct,
                std::io::Error::new(std::io::ErrorKind::NotFound, "listed in metadata.yaml but missing"),
            ))
        })
        .collect::<BagResult<Vec<_>>>()?;
    Ok((paths, Some(metadata)))
}

/// The `.mcap` files of a directory without metadata, `name_2` before `name_10`.
fn mcap_files_in(dir: &Path) -> BagResult<Vec<PathBuf>> {
    let entries = std::fs::read_dir(dir).map_err(|e| BagError::io(dir, e))?;
    let mut paths = Vec::new();
    for entry in entries {
        let path = entry.map_err(|e| BagError::io(dir, e))?.path();
        if path.is_file() && path.extension().is_some_and(|e| e == "mcap") {
            paths.push(path);
        }
    }
    if paths.is_empty() {
        return Err(BagError::usage(dir, "not a bag: no metadata.yaml and no .mcap files"));
    }
    paths.sort_by_cached_key(|p| split_key(p));
    Ok(paths)
}

/// (stem without its trailing number, that number, full name).
fn split_key(path: &Path) -> (String, u64, String) {
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let digits = stem.len() - stem.trim_end_matches(|c: char| c.is_ascii_digit()).len();
    let (prefix, number) = stem.split_at(stem.len() - digits);
    (prefix.to_string(), number.parse().unwrap_or(0), path.to_string_lossy().into_owned())
}

/// Topics of all files, keyed by name and type; `metadata.yaml` adds QoS, hashes, counts and
/// topics without channels.
fn collect_topics(files: &[McapFile], metadata: Option<&BagMetadata>) -> BagResult<Vec<TopicInfo>> {
    let mut topics: Vec<TopicInfo> = Vec::new();
    let mut index: HashMap<(String, String), usize> = HashMap::new();
    for file in files {
        for (id, channel) in &file.catalog.channels {
            let schema = channel.schema.as_deref();
            let schema_name = schema.map(|s| s.name.clone()).unwrap_or_default();
            let count = file.channel_counts.as_ref().map(|c| c.get(id).copied().unwrap_or(0));
            let key = (channel.topic.clone(), schema_name.clone());
            if let Some(&i) = index.get(&key) {
                let known = &mut topics[i];
                known.message_count = known.message_count.zip(count).map(|(a, b)| a + b);
                continue;
            }
            let qos = match channel.metadata.get("offered_qos_profiles") {
                Some(text) => QosProfile::parse_list(text)
                    .map_err(|e| BagError::metadata(&file.path, format!("channel `{}`: {e}", channel.topic)))?,
                None => Vec::new(),
            };
            index.insert(key, topics.len());
            topics.push(TopicInfo {
                name: channel.topic.clone(),
                schema_name,
                schema_encoding: schema.map(|s| s.encoding.clone()).unwrap_or_default(),
                schema_text: schema.map(|s| String::from_utf8_lossy(&s.data).into_owned()).unwrap_or_default(),
                message_encoding: channel.message_encoding.clone(),
                message_count: count,
                qos,
                type_hash: channel.metadata.get("topic_type_hash").filter(|h| !h.is_empty()).cloned(),
            });
        }
    }
    for entry in metadata.map(|m| m.topics.as_slice()).unwrap_or_default() {
        let found = index
            .get(&(entry.name.clone(), entry.type_name.clone()))
            .copied()
            .or_else(|| topics.iter().position(|t| t.name == entry.name));
        let hash = Some(entry.type_description_hash.clone()).filter(|h| !h.is_empty());
        match found {
            Some(i) => {
                let known = &mut topics[i];
                known.qos = entry.offered_qos_profiles.clone();
                known.type_hash = known.type_hash.take().or(hash);
                known.message_count = known.message_count.or(Some(entry.message_count));
            }
            None => topics.push(TopicInfo {
                name: entry.name.clone(),
                schema_name: entry.type_name.clone(),
                schema_encoding: String::new(),
                schema_text: String::new(),
                message_encoding: entry.serialization_format.clone(),
                message_count: Some(entry.message_count),
                qos: entry.offered_qos_profiles.clone(),
                type_hash: hash,
            }),
        }
    }
    Ok(topics)
}

/// Iterator over a bag's messages; see [`BagReader::messages`].
pub struct Messages<'a> {
    files: &'a [McapFile],
    wanted: Option<BTreeSet<String>>,
    /// Files not opened yet, by (first log time, split index).
    pending: VecDeque<usize>,
    active: Vec<(usize, FileStream<'a>)>,
    errors: Vec<(usize, BagError)>,
    draining: bool,
}

impl<'a> Messages<'a> {
    fn new(files: &'a [McapFile], wanted: Option<BTreeSet<String>>) -> Self {
        let mut pending: Vec<usize> = (0..files.len()).collect();
        pending.sort_by_key(|&i| (start_time(&files[i]), i));
        Messages { files, wanted, pending: pending.into(), active: Vec::new(), errors: Vec::new(), draining: false }
    }

    fn next_message(&mut self) -> Option<Pending> {
        loop {
            // The earliest ready message over the open files; drop finished files.
            let mut best: Option<(u64, usize, usize)> = None;
            let mut i = 0;
            while i < self.active.len() {
                let (file, stream) = &mut self.active[i];
                if stream.ready(self.wanted.as_ref()) {
                    if let Some(t) = stream.peek_time() {
                        if best.is_none_or(|(bt, bf, _)| (t, *file) < (bt, bf)) {
                            best = Some((t, *file, i));
                        }
                    }
                    i += 1;
                } else {
                    let (file, mut stream) = self.active.swap_remove(i);
                    self.errors.extend(stream.take_errors().into_iter().map(|e| (file, e)));
                }
            }
            // Split files are opened only once they can hold the next message.
            if let Some(&next) = self.pending.front() {
                let opens_first = best.is_none_or(|(bt, bf, _)| (start_time(&self.files[next]), next) <= (bt, bf));
                if opens_first {
                    self.pending.pop_front();
                    self.active.push((next, FileStream::new(&self.files[next])));
                    continue;
                }
            }
            let (_, _, at) = best?;
            return self.active[at].1.pop();
        }
    }
}

fn start_time(file: &McapFile) -> u64 {
    file.time_range.map_or(0, |(start, _)| start)
}

impl Iterator for Messages<'_> {
    type Item = BagResult<BagMessage>;

    fn next(&mut self) -> Option<Self::Item> {
        if !self.draining {
            if let Some(p) = self.next_message() {
                return Some(Ok(BagMessage {
                    topic: p.channel.topic.clone(),
                    schema_name: p.channel.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default(),
                    encoding: p.channel.message_encoding.clone(),
                    log_time: p.log_time,
                    publish_time: p.publish_time,
                    data: p.data,
                }));
            }
            self.draining = true;
            // Report in split order, not in the order the files ran out (and in file order within
            // a file: the sort is stable).
            self.errors.reverse();
            self.errors.sort_by_key(|(file, _)| std::cmp::Reverse(*file));
        }
        self.errors.pop().map(|(_, e)| Err(e))
    }
}

impl std::iter::FusedIterator for Messages<'_> {}
