//! `replay --realtime`: the bag played at its recorded rate (times `--rate`, as `ros2 bag play
//! --rate` does) into the live node's own backend ([`LiveBackend`]): its inference and trainer
//! threads, its newest-wins hand-off (a pair that arrives while inference is busy replaces the
//! waiting one and is counted as superseded), and its training budget. What comes out is what the
//! node would publish on the robot; the pairs it would not have inferred are counted, not lost.

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use serde::Serialize;
use sssmnet::Model;
use sssmnet_msgs::bag::BagReader;

use super::ground_truth::{raw_disparity, GroundTruth};
use super::output::OutputBag;
use super::report::{self, FrameRecord};
use super::ReplayOptions;
use crate::drops::DropCounters;
use crate::pipeline::convert::FrameMessages;
use crate::pipeline::frame::geometry;
use crate::pipeline::live::LiveBackend;
use crate::pipeline::processor::FramePair;
use crate::pipeline::thread_cpu::ThreadCpu;
use crate::ros::backend::{FrameOutput, StereoBackend};

/// How long the last pairs may take to come out after the bag has ended.
const DRAIN_TIMEOUT: Duration = Duration::from_secs(300);
/// How often outputs are collected while waiting for the next message's time.
const POLL: Duration = Duration::from_millis(2);

/// A pair handed to the backend, until its output (or its drop).
struct Submitted {
    log_time_ns: u64,
    cx_offset: f64,
    at: Instant,
}

/// What the node did in wall-clock time.
#[derive(Debug, Clone, Serialize)]
pub struct RealtimeStats {
    pub rate: f64,
    pub wall_s: f64,
    pub pairs_submitted: u64,
    pub pairs_superseded: u64,
    pub frames_out: u64,
    pub inferred_per_s: f64,
    pub trainer_steps: u64,
    pub trainer_steps_per_s: f64,
    pub trainer_rollbacks: u64,
    /// Cores each role of thread used over the whole run (`pipeline::thread_cpu`; `/diagnostics`
    /// has the last 30 s): inference, the trainer, the replay's own threads (`other`), threads
    /// that ended (`exited`).
    pub cpu_cores: BTreeMap<String, f64>,
    /// The backend's `/diagnostics` values at the end.
    pub diagnostics: HashMap<String, String>,
}

pub(super) struct Realtime {
    rate: f64,
    backend: LiveBackend,
    ground_truth: GroundTruth,
    /// Wall time, log time and the threads' CPU time at the first message.
    origin: Option<(Instant, u64, ThreadCpu)>,
    /// By stamp; a bag may hold several pairs of one stamp, taken out in submission order.
    submitted: HashMap<i64, VecDeque<Submitted>>,
    pairs_submitted: u64,
    steps_seen: u64,
    pub records: Vec<FrameRecord>,
}

impl Realtime {
    pub fn new(opts: &ReplayOptions, model: Model, reader: &BagReader, rate: f64) -> Result<Self> {
        anyhow::ensure!(rate.is_finite() && rate > 0.0, "--rate must be a positive number, not {rate}");
        Ok(Self {
            rate,
            backend: LiveBackend::start(model, &opts.settings)?,
            ground_truth: GroundTruth::read(reader, &opts.topics),
            origin: None,
            submitted: HashMap::new(),
            pairs_submitted: 0,
            steps_seen: 0,
            records: Vec::new(),
        })
    }

    /// Waits until the message logged at `log_time_ns` is due, writing outputs as they come.
    pub fn pace(&mut self, log_time_ns: u64, out: &mut OutputBag) -> Result<()> {
        let (t0, first, _) = *self.origin.get_or_insert_with(|| (Instant::now(), log_time_ns, ThreadCpu::now()));
        let due = t0 + Duration::from_secs_f64(log_time_ns.saturating_sub(first) as f64 * 1e-9 / self.rate);
        loop {
            self.collect(out)?;
            let now = Instant::now();
            if now >= due {
                return Ok(());
            }
            std::thread::sleep((due - now).min(POLL));
        }
    }

    /// Hands a pair to the node's backend, as the node's receiving side does.
    pub fn submit(&mut self, fp: FramePair) {
        // A pair without usable geometry is dropped by the backend and counted there.
        let cx_offset = geometry(&fp.pair).map_or(0.0, |g| g.cx_offset());
        let s = Submitted { log_time_ns: fp.log_time_ns, cx_offset, at: Instant::now() };
        self.submitted.entry(fp.pair.stamp_ns).or_default().push_back(s);
        self.pairs_submitted += 1;
        self.backend.submit(fp.pair);
    }

    /// Writes and scores the outputs that are ready.
    fn collect(&mut self, out: &mut OutputBag) -> Result<()> {
        while let Some(o) = self.backend.try_next_output() {
            self.record(o, out)?;
        }
        Ok(())
    }

    fn record(&mut self, o: FrameOutput, out: &mut OutputBag) -> Result<()> {
        let stamp = o.disparity.header.stamp.as_nanos();
        let s = self
            .submitted
            .get_mut(&stamp)
            .and_then(VecDeque::pop_front)
            .context("an output of a pair that was not submitted")?;
        let latency_ms = s.at.elapsed().as_secs_f64() * 1e3;
        let raw = raw_disparity(&o.disparity, s.cx_offset, |_| true)?;
        let steps = self.backend.trainer_steps();
        let record = FrameRecord {
            index: self.records.len(),
            stamp_ns: stamp,
            width: raw.width,
            height: raw.height,
            train_steps: steps.saturating_sub(self.steps_seen),
            loss: f64::NAN,
            infer_ms: latency_ms,
            train_ms: 0.0,
            metrics: self.ground_truth.evaluate(&raw, stamp, s.cx_offset)?,
            wall_s: self.origin.as_ref().map(|(t0, ..)| t0.elapsed().as_secs_f64()),
        };
        self.steps_seen = steps;
        let messages =
            FrameMessages { disparity: o.disparity, depth: o.depth, confidence: o.confidence, points: o.points };
        out.write_frame(s.log_time_ns, stamp.max(0) as u64, &messages)?;
        if let Some(line) = report::frame_line(&record) {
            eprintln!("{line}");
        }
        self.records.push(record);
        Ok(())
    }

    /// After the last message: waits for every submitted pair to be out or dropped, stops the
    /// backend (its final checkpoint included) and returns its drops (pairs) and what it did.
    pub fn finish(&mut self, out: &mut OutputBag) -> Result<(DropCounters, RealtimeStats)> {
        let end = Instant::now() + DRAIN_TIMEOUT;
        while self.backend.pairs_done() < self.pairs_submitted {
            anyhow::ensure!(
                Instant::now() < end,
                "{} of {} pairs still in the pipeline after {DRAIN_TIMEOUT:?}",
                self.pairs_submitted - self.backend.pairs_done(),
                self.pairs_submitted
            );
            self.collect(out)?;
            std::thread::sleep(POLL);
        }
        self.collect(out)?;
        let (wall_s, cpu_cores) = match &self.origin {
            Some((t0, _, cpu)) => {
                let wall_s = t0.elapsed().as_secs_f64();
                (wall_s, ThreadCpu::now().cores_since(cpu, wall_s))
            }
            None => (0.0, BTreeMap::new()),
        };
        let diagnostics: HashMap<String, String> =
            self.backend.diagnostics().into_iter().map(|kv| (kv.key, kv.value)).collect();
        self.backend.shutdown();
        let steps = self.backend.trainer_steps();
        let per_s = |n: u64| if wall_s > 0.0 { n as f64 / wall_s } else { f64::NAN };
        let stats = RealtimeStats {
            rate: self.rate,
            wall_s,
            pairs_submitted: self.pairs_submitted,
            pairs_superseded: self.backend.superseded(),
            frames_out: self.records.len() as u64,
            inferred_per_s: per_s(self.records.len() as u64),
            trainer_steps: steps,
            trainer_steps_per_s: per_s(steps),
            trainer_rollbacks: self.backend.rollbacks(),
            cpu_cores,
            diagnostics,
        };
        Ok((self.backend.drops(), stats))
    }

    /// The latest output's bad-1 and the trainer's steps, for the progress line.
    pub fn note(&self) -> String {
        let bad1 = self.records.last().and_then(|f| f.metrics).map(|e| format!("bad-1 {:.2}% ", e.noc.bad_1));
        format!("{}steps {}", bad1.unwrap_or_default(), self.steps_seen)
    }
}
