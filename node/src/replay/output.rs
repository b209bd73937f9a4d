//! The output bag of a replay: the input bag's messages copied, plus the node's outputs.
//!
//! Copied: every topic of the input bag except the replay's own output topics (`disparity`, `points2`,
//! `depth`, `confidence`, whether enabled or not): the output bag must hold one disparity per pair,
//! this run's, as a second replay of it or a bag recorded beside a running depth node would
//! otherwise interleave two estimators' messages on one topic with the same stamps. A topic
//! recorded with two types (`ros2 bag record -a` while publishers disagree) is copied in one: the
//! input's type for an input topic, else the first found; the other type's messages are passed
//! over, as ros2 bag play itself can replay only one type per topic. What is passed over is
//! printed at the end.
//!
//! Without `--out` nothing is written: an evaluation that keeps only the report spends no time on
//! the bag. That matters most for `--realtime`, which is to measure what the node does on the
//! robot: compressing the copied and output images runs on threads of their own, beside
//! inference and the trainer, and takes the trainer's time (BENCHMARKS.md, "Live adaptation",
//! "the output bag's cost").

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use anyhow::{Context, Result};
use sssmnet_msgs::bag::{BagMessage, BagReader, BagWriter, QosProfile, TopicId, WriterOptions};
use sssmnet_msgs::sensor_msgs::{Image, PointCloud2};
use sssmnet_msgs::stereo_msgs::DisparityImage;
use sssmnet_msgs::RosMessage;

use super::ReplayOptions;
use crate::pipeline::convert::FrameMessages;

/// The output bag, or nothing when the replay writes none.
pub(super) struct OutputBag(Option<Bag>);

struct Bag {
    writer: BagWriter,
    /// Copied topics by (name, type).
    inputs: HashMap<(String, String), TopicId>,
    /// Topics of the input bag not copied, with why.
    passed_over: BTreeMap<String, String>,
    disparity: TopicId,
    depth: Option<TopicId>,
    confidence: Option<TopicId>,
    points: Option<TopicId>,
}

impl OutputBag {
    /// The input bag's topics with their QoS, and the output topics the settings enable, in
    /// `opts.out`; nothing without it.
    pub fn create(reader: &BagReader, opts: &ReplayOptions) -> Result<Self> {
        opts.out.as_deref().map(|out| Bag::create(reader, opts, out)).transpose().map(Self)
    }

    pub fn copy_input(&mut self, msg: &BagMessage) -> Result<()> {
        self.0.as_mut().map_or(Ok(()), |b| b.copy_input(msg))
    }

    /// The outputs of one frame, at the log time of its input pair and with its stamp.
    pub fn write_frame(&mut self, log_time: u64, stamp: u64, m: &FrameMessages) -> Result<()> {
        self.0.as_mut().map_or(Ok(()), |b| b.write_frame(log_time, stamp, m))
    }

    /// Topics of the input bag that are not in the output, with why.
    pub fn passed_over(&self) -> impl Iterator<Item = (&String, &String)> {
        self.0.iter().flat_map(|b| b.passed_over.iter())
    }

    pub fn finish(self) -> Result<()> {
        self.0.map_or(Ok(()), |b| b.writer.finish().context("finishing the output bag"))
    }
}

impl Bag {
    fn create(reader: &BagReader, opts: &ReplayOptions, out: &Path) -> Result<Self> {
        let mut writer =
            BagWriter::create(out, WriterOptions::default()).with_context(|| format!("creating {}", out.display()))?;
        let mut inputs = HashMap::new();
        let mut passed_over = BTreeMap::new();
        let outputs = opts.topics.outputs();
        // Input topics of the input's type first, so that they win over a second type.
        let mut order: Vec<_> = reader.topics().iter().collect();
        order.sort_by_key(|t| !opts.topics.input(&t.name).is_some_and(|i| super::type_fits(opts, i, &t.schema_name)));
        let mut copied: HashMap<&str, &str> = HashMap::new();
        for t in order {
            if outputs.contains(&t.name.as_str()) {
                passed_over.insert(t.name.clone(), "an output topic of this replay (rewritten by it)".to_string());
                continue;
            }
            if let Some(kept) = copied.get(t.name.as_str()) {
                passed_over.insert(format!("{} [{}]", t.name, t.schema_name), format!("the topic is copied as {kept}"));
                continue;
            }
            let qos = t.qos.first().copied().unwrap_or_default();
            let id = writer.add_topic(&t.name, &t.schema_name, &t.schema_text, &qos, t.type_hash.as_deref())?;
            copied.insert(&t.name, &t.schema_name);
            inputs.insert((t.name.clone(), t.schema_name.clone()), id);
        }
        let qos = QosProfile::reliable(1);
        let image_topic = |writer: &mut BagWriter, name: &str, on: bool| -> Result<Option<TopicId>> {
            Ok(if on {
                Some(writer.add_topic(name, Image::TYPE_NAME, &Image::definition(), &qos, Image::TYPE_HASH)?)
            } else {
                None
            })
        };
        let output = &opts.settings.output;
        let disparity = writer.add_topic(
            &opts.topics.disparity,
            DisparityImage::TYPE_NAME,
            &DisparityImage::definition(),
            &qos,
            DisparityImage::TYPE_HASH,
        )?;
        let depth = image_topic(&mut writer, &opts.topics.depth, output.publish_depth)?;
        let confidence = image_topic(&mut writer, &opts.topics.confidence, output.publish_confidence)?;
        let points = if output.publish_point_cloud {
            let (name, def) = (&opts.topics.points, PointCloud2::definition());
            Some(writer.add_topic(name, PointCloud2::TYPE_NAME, &def, &qos, PointCloud2::TYPE_HASH)?)
        } else {
            None
        };
        Ok(Self { writer, inputs, passed_over, disparity, depth, confidence, points })
    }

    fn copy_input(&mut self, msg: &BagMessage) -> Result<()> {
        if let Some(id) = self.inputs.get(&(msg.topic.clone(), msg.schema_name.clone())) {
            self.writer.write(*id, msg.log_time, msg.publish_time, &msg.data)?;
        }
        Ok(())
    }

    fn write_frame(&mut self, log_time: u64, stamp: u64, m: &FrameMessages) -> Result<()> {
        self.writer.write(self.disparity, log_time, stamp, &m.disparity.encode())?;
        for (id, image) in [(self.depth, &m.depth), (self.confidence, &m.confidence)] {
            if let (Some(id), Some(image)) = (id, image) {
                self.writer.write(id, log_time, stamp, &image.encode())?;
            }
        }
        if let (Some(id), Some(points)) = (self.points, &m.points) {
            self.writer.write(id, log_time, stamp, &points.encode())?;
        }
        Ok(())
    }
}
