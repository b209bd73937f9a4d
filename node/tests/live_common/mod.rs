//! Fixtures shared by the tests that drive the live backend in process (`live_backend`,
//! `fault_injection`): its settings and model, reading `/diagnostics`, waiting for an output.
#![allow(dead_code)] // each test binary uses a subset

use std::time::{Duration, Instant};

use sssmnet::{Model, NetConfig};
use sssmnet_msgs::sensor_msgs::Image;
use sssmnet_node::params::ParamStore;
use sssmnet_node::pipeline::live::LiveBackend;
use sssmnet_node::pipeline::settings::PipelineSettings;
use sssmnet_node::ros::{FrameOutput, StereoBackend};

/// Generous: two shared CPU cores, a long training run beside us.
pub const TIMEOUT: Duration = Duration::from_secs(120);

/// The declared defaults on the CPU, learning as `online` says, swapping every 2 steps.
pub fn settings(online: bool) -> PipelineSettings {
    let mut s = PipelineSettings::from_params(&ParamStore::new()).unwrap();
    s.online_enabled = online;
    s.device = "cpu".into();
    s.online.steps_per_swap = 2;
    s
}

/// A freshly initialised `fast` network (the tests check plumbing, not accuracy).
pub fn model(seed: i64) -> Model {
    Model::new(&NetConfig::preset("fast").unwrap(), tch::Device::Cpu, seed).unwrap()
}

pub fn diag(b: &LiveBackend, key: &str) -> String {
    b.diagnostics().into_iter().find(|kv| kv.key == key).unwrap_or_else(|| panic!("diagnostics have no `{key}`")).value
}

/// The frame number k of an output stamped 1000 + k s.
pub fn stamp_of(o: &FrameOutput) -> i32 {
    o.disparity.header.stamp.sec - 1000
}

/// Waits for the output of the pair with stamp 1000 + k s (earlier ones are discarded).
pub fn wait_output(b: &LiveBackend, k: i32) -> FrameOutput {
    let end = Instant::now() + TIMEOUT;
    while Instant::now() < end {
        while let Some(o) = b.try_next_output() {
            if stamp_of(&o) == k {
                return o;
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    panic!("no output for frame {k} within {TIMEOUT:?}: {:?}", b.diagnostics());
}

/// How many samples of a 32FC1 image are not finite.
pub fn non_finite_count(img: &Image) -> usize {
    img.data.chunks_exact(4).filter(|c| !f32::from_le_bytes([c[0], c[1], c[2], c[3]]).is_finite()).count()
}
