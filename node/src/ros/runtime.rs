//! The node's state between events, owned by its single async loop (`node`): what each input,
//! output poll, parameter change and diagnostics tick does.

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::Instant;

use ros2_client::parameters::raw;
use ros2_client::{MessageInfo, Node, Publisher, QosProfile, ReadResult};
use rustdds::Topic;
use sssmnet_msgs::compressed::decompress;
use sssmnet_msgs::diagnostic_msgs::DiagnosticArray;
use sssmnet_msgs::rosgraph_msgs::Clock;
use sssmnet_msgs::sensor_msgs::{CameraInfo, CompressedImage, Image, PointCloud2};
use sssmnet_msgs::stereo_msgs::DisparityImage;

use super::backend::StereoBackend;
use super::clock::SimClock;
use super::diagnostics::{self, Snapshot};
use super::param_convert::parameter_event;
use super::qos;
use super::ratelimit::LogLimiter;
use crate::params::{ParamStore, ParamValue};
use crate::pipeline::processor::{FrameProcessor, InputMessage, InputTopic};
use crate::sync::stamp_ns;

pub(super) enum Input {
    LeftImage(ReadResult<(Image, MessageInfo)>),
    RightImage(ReadResult<(Image, MessageInfo)>),
    LeftInfo(ReadResult<(CameraInfo, MessageInfo)>),
    RightInfo(ReadResult<(CameraInfo, MessageInfo)>),
    LeftCompressed(ReadResult<(CompressedImage, MessageInfo)>),
    RightCompressed(ReadResult<(CompressedImage, MessageInfo)>),
}

/// A compressed image decoded (a failure is the line that counts it as undecodable).
pub(super) fn decoded(read: ReadResult<(CompressedImage, MessageInfo)>) -> Result<InputMessage, String> {
    let (msg, _) = read.map_err(|e| format!("{e:?}"))?;
    decompress(&msg).map(InputMessage::Image).map_err(|e| e.to_string())
}

pub(super) struct Runtime {
    pub(super) fqn: String,
    pub(super) node_name: String,
    pub(super) store: ParamStore,
    pub(super) frames: FrameProcessor,
    pub(super) backend: Arc<dyn StereoBackend>,
    pub(super) pub_qos: QosProfile,
    pub(super) disparity: Publisher<DisparityImage>,
    pub(super) depth: Option<Publisher<Image>>,
    pub(super) confidence: Option<Publisher<Image>>,
    pub(super) publish_depth: bool,
    pub(super) publish_confidence: bool,
    pub(super) points: Option<Publisher<PointCloud2>>,
    pub(super) publish_points: bool,
    pub(super) t_depth: Topic,
    pub(super) t_confidence: Topic,
    pub(super) t_points: Topic,
    pub(super) t_clock: Topic,
    pub(super) diagnostics_pub: Publisher<DiagnosticArray>,
    pub(super) param_events: Publisher<raw::ParameterEvent>,
    pub(super) clock: Option<SimClock>,
    pub(super) outputs: u64,
    pub(super) last_snapshot: Snapshot,
    pub(super) last_diag: Instant,
    /// Stamps of recently submitted pairs, to catch outputs not stamped with an input stamp.
    pub(super) recent_stamps: VecDeque<i64>,
    pub(super) limit_input: LogLimiter,
    pub(super) limit_output: LogLimiter,
    pub(super) limit_service: LogLimiter,
}

pub(super) const RECENT_STAMPS: usize = 64;

impl Runtime {
    pub(super) fn now_ns(&self) -> i64 {
        match &self.clock {
            Some(c) => c.now_ns(),
            None => std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX)),
        }
    }

    pub(super) fn on_input(&mut self, input: Input) {
        let debug = |e: ros2_client::ReadError| format!("{e:?}");
        let (topic, read) = match input {
            Input::LeftImage(r) => (InputTopic::LeftImage, r.map(|(m, _)| InputMessage::Image(m)).map_err(debug)),
            Input::RightImage(r) => (InputTopic::RightImage, r.map(|(m, _)| InputMessage::Image(m)).map_err(debug)),
            Input::LeftInfo(r) => {
                (InputTopic::LeftInfo, r.map(|(m, _)| InputMessage::Info(Box::new(m))).map_err(debug))
            }
            Input::RightInfo(r) => {
                (InputTopic::RightInfo, r.map(|(m, _)| InputMessage::Info(Box::new(m))).map_err(debug))
            }
            Input::LeftCompressed(r) => (InputTopic::LeftImage, decoded(r)),
            Input::RightCompressed(r) => (InputTopic::RightImage, decoded(r)),
        };
        // Live, receive times are not needed (outputs carry the input stamp).
        let pushed = match read {
            Ok(message) => self.frames.push(topic, message, 0),
            Err(e) => Err(self.frames.undecodable(topic, &e)),
        };
        match pushed {
            Ok(pairs) => {
                for fp in pairs {
                    self.recent_stamps.push_back(fp.pair.stamp_ns);
                    if self.recent_stamps.len() > RECENT_STAMPS {
                        self.recent_stamps.pop_front();
                    }
                    self.backend.submit(fp.pair);
                }
            }
            Err(line) => {
                let fqn = &self.fqn;
                self.limit_input.warn(|| format!("{fqn}: {line}"));
            }
        }
    }

    pub(super) fn publish_outputs(&mut self) {
        while let Some(out) = self.backend.try_next_output() {
            let stamp = &out.disparity.header.stamp;
            let t = stamp_ns(stamp.sec, stamp.nanosec);
            if !self.recent_stamps.contains(&t) {
                let fqn = &self.fqn;
                self.limit_output
                    .warn(|| format!("{fqn}: output stamp {t} ns is not the stamp of a recent input pair"));
            }
            let fqn = self.fqn.clone();
            if let Err(e) = self.disparity.publish(out.disparity) {
                self.limit_output.warn(|| format!("{fqn}: cannot publish disparity: {e:?}"));
            }
            if let (Some(img), Some(p), true) = (out.depth, &self.depth, self.publish_depth) {
                if let Err(e) = p.publish(img) {
                    self.limit_output.warn(|| format!("{fqn}: cannot publish depth: {e:?}"));
                }
            }
            if let (Some(img), Some(p), true) = (out.confidence, &self.confidence, self.publish_confidence) {
                if let Err(e) = p.publish(img) {
                    self.limit_output.warn(|| format!("{fqn}: cannot publish confidence: {e:?}"));
                }
            }
            if let (Some(cloud), Some(p), true) = (out.points, &self.points, self.publish_points) {
                if let Err(e) = p.publish(cloud) {
                    self.limit_output.warn(|| format!("{fqn}: cannot publish points2: {e:?}"));
                }
            }
            self.outputs += 1;
        }
    }

    pub(super) fn publish_diagnostics(&mut self) {
        // The backend's drops (after the synchronizer: superseded, not convertible) are inputs
        // lost too: 2 images a pair, as the replay counts them.
        let mut drops = *self.frames.drops();
        drops.add_pairs(&self.backend.drops());
        let now = Snapshot { stats: *self.frames.stats(), drops, outputs: self.outputs };
        let period = self.last_diag.elapsed().as_secs_f64();
        let status = diagnostics::status(
            &self.node_name,
            self.frames.policy(),
            &self.last_snapshot,
            &now,
            period,
            self.backend.diagnostics(),
            self.backend.health(),
        );
        self.last_snapshot = now;
        self.last_diag = Instant::now();
        let t = self.now_ns();
        let stamp = sssmnet_msgs::builtin_interfaces::Time {
            sec: i32::try_from(t.div_euclid(1_000_000_000)).unwrap_or(i32::MAX),
            nanosec: u32::try_from(t.rem_euclid(1_000_000_000)).unwrap_or(0),
        };
        if let Err(e) = self.diagnostics_pub.publish(diagnostics::array(stamp, status)) {
            let fqn = &self.fqn;
            self.limit_output.warn(|| format!("{fqn}: cannot publish diagnostics: {e:?}"));
        }
    }

    /// Post-set: publish the events, apply what the node itself owns, tell the backend.
    pub(super) fn post_set(&mut self, node: &mut Node, events: Vec<Vec<(String, ParamValue)>>) {
        for changes in events {
            let event = parameter_event(&self.fqn, self.now_ns(), &changes);
            if let Err(e) = self.param_events.publish(event) {
                log::warn!("{}: cannot publish /parameter_events: {e:?}", self.fqn);
            }
            for (name, value) in &changes {
                log::info!("{}: parameter {name} = {value}", self.fqn);
                let applied = match name.as_str() {
                    "publish_depth" | "publish_confidence" | "publish_point_cloud" => self.configure_outputs(node),
                    "use_sim_time" => self.configure_clock(node),
                    _ => Ok(()),
                };
                if let Err(e) = applied {
                    log::error!("{}: cannot apply {name}: {e:#}", self.fqn);
                }
                self.backend.on_parameter_changed(name, value);
            }
        }
    }

    /// Creates an optional publisher when it is first enabled; disabling only stops publishing
    /// (ros2-client does not announce removed writers, so a dropped one would linger in the graph).
    pub(super) fn configure_outputs(&mut self, node: &mut Node) -> anyhow::Result<()> {
        self.publish_depth = self.store.get_bool("publish_depth")?;
        self.publish_confidence = self.store.get_bool("publish_confidence")?;
        self.publish_points = self.store.get_bool("publish_point_cloud")?;
        if self.publish_points && self.points.is_none() {
            self.points = Some(node.create_publisher(&self.t_points, Some(self.pub_qos.clone()))?);
        }
        if self.publish_depth && self.depth.is_none() {
            self.depth = Some(node.create_publisher(&self.t_depth, Some(self.pub_qos.clone()))?);
        }
        if self.publish_confidence && self.confidence.is_none() {
            self.confidence = Some(node.create_publisher(&self.t_confidence, Some(self.pub_qos.clone()))?);
        }
        Ok(())
    }

    pub(super) fn configure_clock(&mut self, node: &mut Node) -> anyhow::Result<()> {
        if self.store.get_bool("use_sim_time")? {
            if self.clock.is_none() {
                let sub = node.create_subscription::<Clock>(&self.t_clock, Some(qos::clock()))?;
                self.clock = Some(SimClock::start(sub)?);
            }
        } else {
            self.clock = None;
        }
        Ok(())
    }
}
