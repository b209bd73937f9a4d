//! The output bag of a replay: every input message copied, plus the node's outputs.

use std::collections::HashMap;

use anyhow::{Context, Result};
use sssmnet_msgs::bag::{BagMessage, BagReader, BagWriter, QosProfile, TopicId, WriterOptions};
use sssmnet_msgs::sensor_msgs::{Image, PointCloud2};
use sssmnet_msgs::stereo_msgs::DisparityImage;
use sssmnet_msgs::RosMessage;

use super::ReplayOptions;
use crate::pipeline::convert::FrameMessages;

pub(super) struct OutputBag {
    writer: BagWriter,
    inputs: HashMap<String, TopicId>,
    disparity: TopicId,
    depth: Option<TopicId>,
    confidence: Option<TopicId>,
    points: Option<TopicId>,
}

impl OutputBag {
    /// The input bag's topics with their QoS, and the output topics the settings enable.
    pub fn create(reader: &BagReader, opts: &ReplayOptions) -> Result<Self> {
        let mut writer = BagWriter::create(&opts.out, WriterOptions::default())
            .with_context(|| format!("creating {}", opts.out.display()))?;
        let mut inputs = HashMap::new();
        for t in reader.topics() {
            let qos = t.qos.first().copied().unwrap_or_default();
            let id = writer.add_topic(&t.name, &t.schema_name, &t.schema_text, &qos, t.type_hash.as_deref())?;
            inputs.insert(t.name.clone(), id);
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
        Ok(Self { writer, inputs, disparity, depth, confidence, points })
    }

    pub fn copy_input(&mut self, msg: &BagMessage) -> Result<()> {
        if let Some(id) = self.inputs.get(&msg.topic) {
            self.writer.write(*id, msg.log_time, msg.publish_time, &msg.data)?;
        }
        Ok(())
    }

    /// The outputs of one frame, at the log time of its input pair and with its stamp.
    pub fn write_frame(&mut self, log_time: u64, stamp: u64, m: &FrameMessages) -> Result<()> {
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

    pub fn finish(self) -> Result<()> {
        self.writer.finish().context("finishing the output bag")
    }
}
