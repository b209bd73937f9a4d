//! `sssmnet replay`: the node's pipeline run over a rosbag2 bag. Frames come from the bag instead
//! of DDS and time is the bag's; everything else (synchronization, decoding, inference, online
//! learning, output messages) is the same code the live node runs.
//!
//! Every synchronized input pair produces exactly one output message with the input's stamp;
//! nothing is dropped for speed. The output bag holds all input messages plus the outputs.
//! `--realtime` instead plays the bag at its recorded rate into the live node's backend
//! ([`realtime`]): what it cannot infer in time is superseded and counted, as on the robot.

mod frames;
mod ground_truth;
mod output;
mod progress;
pub mod realtime;
pub mod report;
pub mod virtual_trainer;

use std::path::PathBuf;

use anyhow::{Context, Result};
use sssmnet::Model;
use sssmnet_msgs::bag::{BagReader, ReadOptions};
use sssmnet_msgs::sensor_msgs::{CameraInfo, CompressedImage, Image};
use sssmnet_msgs::RosMessage;

use crate::drops::DropCounters;
use crate::pipeline::processor::{FrameProcessor, InputTopic};
use crate::pipeline::settings::PipelineSettings;
use crate::sync::SyncPolicy;
use frames::FrameRunner;
use output::OutputBag;
use realtime::{Realtime, RealtimeStats};
use report::FrameRecord;
pub use virtual_trainer::TrainerCosts;

/// Topic names of one replay.
#[derive(Debug, Clone)]
pub struct Topics {
    pub left_image: String,
    pub right_image: String,
    pub left_info: String,
    pub right_info: String,
    pub disparity: String,
    pub depth: String,
    pub confidence: String,
    pub points: String,
    pub ground_truth: String,
    pub ground_truth_right: String,
}

impl Topics {
    /// The default names under a namespace, e.g. `/stereo`.
    pub fn under(ns: &str) -> Self {
        let ns = ns.trim_end_matches('/');
        let t = |s: &str| format!("{ns}/{s}");
        Self {
            left_image: t("left/image_rect"),
            right_image: t("right/image_rect"),
            left_info: t("left/camera_info"),
            right_info: t("right/camera_info"),
            disparity: t("disparity"),
            depth: t("depth"),
            confidence: t("confidence"),
            points: t("points2"),
            ground_truth: t("disparity_gt"),
            ground_truth_right: t("right/disparity_gt"),
        }
    }

    /// The topics this replay writes: never copied from the input bag, whatever is enabled (a
    /// bag recorded next to a running depth node, or a replay's own output, holds them).
    pub fn outputs(&self) -> [&str; 4] {
        [&self.disparity, &self.depth, &self.confidence, &self.points]
    }

    /// Which input `topic` is, if any.
    pub fn input(&self, topic: &str) -> Option<InputTopic> {
        [
            (&self.left_image, InputTopic::LeftImage),
            (&self.right_image, InputTopic::RightImage),
            (&self.left_info, InputTopic::LeftInfo),
            (&self.right_info, InputTopic::RightInfo),
        ]
        .into_iter()
        .find_map(|(name, input)| (name == topic).then_some(input))
    }
}

#[derive(Debug, Clone)]
pub struct ReplayOptions {
    pub bag: PathBuf,
    /// The output bag (the input's messages and the outputs); None writes none.
    pub out: Option<PathBuf>,
    pub topics: Topics,
    pub settings: PipelineSettings,
    pub sync: SyncPolicy,
    pub queue_size: usize,
    /// N > 0: before predicting each frame, N training steps on the buffer holding it (the paper's
    /// self-improving protocol, deterministic). 0: one step per frame, weights swapped every
    /// `steps_per_swap` steps, as the node does.
    pub adapt_steps: usize,
    pub allow_truncated: bool,
    pub report_dir: Option<PathBuf>,
    pub summary: Option<PathBuf>,
    /// How many frames get disparity and error PNGs in the report.
    pub report_images: usize,
    /// `--realtime` at this multiple of the recorded rate: the live pipeline, in wall-clock time.
    pub realtime: Option<f64>,
    /// `--trainer-ms`: the node's trainer in the bag's time, its steps and admissions this long
    /// ([`virtual_trainer`]).
    pub trainer_costs: Option<TrainerCosts>,
}

/// The first bytes of every MCAP file (the MCAP specification's magic).
const MCAP_MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// Refuses a file that does not start with the MCAP magic, with that reason (a bag of another
/// format, e.g. sqlite3 or ROS 1, would otherwise read as a bag with no topics).
fn ensure_mcap(path: &std::path::Path) -> Result<()> {
    use std::io::Read;
    let mut head = [0u8; 8];
    let mut file = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    let n = file.read(&mut head).with_context(|| format!("reading {}", path.display()))?;
    if n < head.len() || &head != MCAP_MAGIC {
        let what = if head.starts_with(b"SQLite") {
            " (it is an SQLite file: a rosbag2 sqlite3 bag? convert it with `ros2 bag convert` to mcap)"
        } else if head.starts_with(b"#ROSBAG") {
            " (it is a ROS 1 bag)"
        } else {
            ""
        };
        anyhow::bail!("{} is not an MCAP file: it does not start with the MCAP magic{what}", path.display());
    }
    Ok(())
}

/// Opens `path` for writing without changing it (a file created for the probe is removed
/// again), so that an unwritable path fails at start rather than after the last frame.
fn writable(path: &std::path::Path) -> Result<()> {
    let existed = path.exists();
    std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .with_context(|| format!("cannot write {}", path.display()))?;
    if !existed {
        let _ = std::fs::remove_file(path);
    }
    Ok(())
}

/// Whether a message of type `schema_name` can be the input `topic` (an empty type: a channel
/// without a schema, read as the input).
/// Whether a message of `schema_name` on input `topic` is what the replay reads there: images in
/// the transport's type (`sensor_msgs/Image`, or `CompressedImage` with `image_transport:
/// compressed`), camera infos as such.
pub(crate) fn type_fits(opts: &ReplayOptions, topic: InputTopic, schema_name: &str) -> bool {
    schema_name.is_empty() || schema_name == input_type(opts, topic)
}

fn input_type(opts: &ReplayOptions, topic: InputTopic) -> &'static str {
    match (topic.is_image(), opts.settings.image_transport.as_str()) {
        (true, "compressed") => CompressedImage::TYPE_NAME,
        (true, _) => Image::TYPE_NAME,
        (false, _) => CameraInfo::TYPE_NAME,
    }
}

/// What a replay did.
#[derive(Debug)]
pub struct ReplayOutcome {
    pub frames_in: u64,
    pub frames_out: u64,
    pub frames: Vec<FrameRecord>,
    pub drops: DropCounters,
    /// Set when the bag ended early (truncated or corrupt).
    pub damage: Option<String>,
    pub realtime: Option<RealtimeStats>,
    /// `--trainer-ms`: what the virtual trainer did.
    pub virtual_trainer: Option<serde_json::Value>,
}

/// What handles the synchronized pairs: the offline runner (every pair, in bag order) or the
/// live backend in wall-clock time.
enum Runner<'a> {
    Offline(Box<FrameRunner<'a>>),
    Realtime(Box<Realtime>),
}

/// Opens the bag after the checks that must fail before the first frame: it is MCAP, the summary
/// path is writable, and both image topics are there in the input type.
fn open_checked(opts: &ReplayOptions) -> Result<BagReader> {
    // A damaged chunk costs its own messages only; a cut last chunk gives what was written before
    // the cut when truncation is allowed.
    let read_options =
        ReadOptions { skip_damaged_chunks: true, read_cut_chunk: opts.allow_truncated, ..ReadOptions::default() };
    if opts.bag.is_file() {
        ensure_mcap(&opts.bag)?;
    }
    let reader =
        BagReader::open_with(&opts.bag, &read_options).with_context(|| format!("opening {}", opts.bag.display()))?;
    for path in reader.file_paths() {
        ensure_mcap(path)?;
    }
    if let Some(path) = &opts.summary {
        writable(path)?;
    }
    for t in [&opts.topics.left_image, &opts.topics.right_image] {
        anyhow::ensure!(
            reader.topics().iter().any(|i| &i.name == t && type_fits(opts, InputTopic::LeftImage, &i.schema_name)),
            "bag {} has no topic {t} of type {}",
            opts.bag.display(),
            input_type(opts, InputTopic::LeftImage)
        );
    }
    Ok(reader)
}

pub fn run(opts: &ReplayOptions, model: Model) -> Result<ReplayOutcome> {
    let reader = open_checked(opts)?;
    anyhow::ensure!(
        opts.realtime.is_none() || opts.adapt_steps == 0,
        "--realtime runs the node's own training budget; --adapt-steps is the offline protocol"
    );
    anyhow::ensure!(
        opts.trainer_costs.is_none() || (opts.realtime.is_none() && opts.adapt_steps == 0),
        "--trainer-ms replays the node's trainer in virtual time; it goes with neither --realtime nor --adapt-steps"
    );
    let mut runner = match opts.realtime {
        Some(rate) => Runner::Realtime(Box::new(Realtime::new(opts, model, &reader, rate)?)),
        None => Runner::Offline(Box::new(FrameRunner::new(opts, model, &reader)?)),
    };
    let mut out = OutputBag::create(&reader, opts)?;
    if let Some(dir) = &opts.report_dir {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut input =
        FrameProcessor::new(opts.sync, opts.queue_size, false).with_transport(&opts.settings.image_transport);
    let mut progress = progress::Progress::new(reader.topic(&opts.topics.left_image).and_then(|t| t.message_count));
    let (mut frames_in, mut damage) = (0u64, None);
    // A read error that is not damage (e.g. an unsupported chunk compression): the rest of the bag
    // is intact but unreadable, which `--allow-truncated` must not accept.
    let mut unreadable = None;
    for item in reader.messages() {
        let msg = match item {
            Ok(m) => m,
            Err(e) if e.is_damage() => {
                damage = Some(e.to_string());
                break;
            }
            Err(e) => {
                unreadable = Some(e);
                break;
            }
        };
        if let Runner::Realtime(rt) = &mut runner {
            rt.pace(msg.log_time, &mut out)?;
        }
        out.copy_input(&msg)?;
        let Some(topic) = opts.topics.input(&msg.topic) else { continue };
        // One topic with two types (`ros2 bag record -a`): only the input's type is read.
        if !type_fits(opts, topic, &msg.schema_name) {
            continue;
        }
        frames_in += u64::from(topic == InputTopic::LeftImage);
        let pairs = input.push_cdr(topic, &msg.data, msg.log_time).unwrap_or_else(|e| {
            eprintln!("replay: {e} (on {} at {} ns)", msg.topic, msg.log_time);
            Vec::new()
        });
        for pair in pairs {
            let (done, note) = match &mut runner {
                Runner::Offline(r) => {
                    if let Some(reason) = r.process(pair, &mut out)? {
                        input.record_drop(reason, 2);
                    }
                    (r.records.len(), r.note())
                }
                Runner::Realtime(rt) => {
                    rt.submit(pair);
                    (rt.records.len(), rt.note())
                }
            };
            progress.update(done as u64, &note);
        }
    }
    input.flush();
    let mut drops = *input.drops();
    let (frames, realtime, virtual_trainer) = match runner {
        Runner::Offline(r) => {
            let trainer = r.trainer_summary();
            (r.records, None, trainer)
        }
        Runner::Realtime(mut rt) => {
            let (backend_drops, stats) = rt.finish(&mut out)?;
            drops.add_pairs(&backend_drops);
            (rt.records, Some(stats), None)
        }
    };
    progress.finish();
    for (topic, why) in out.passed_over() {
        eprintln!("replay: passed over {topic}: {why}");
    }
    out.finish()?;
    if let Some(e) = unreadable {
        return Err(anyhow::Error::new(e).context(format!(
            "reading the bag (the {} frames before the error were processed and written)",
            frames.len()
        )));
    }
    let outcome =
        ReplayOutcome { frames_in, frames_out: frames.len() as u64, frames, drops, damage, realtime, virtual_trainer };
    report::write_reports(opts, &outcome)?;
    Ok(outcome)
}
