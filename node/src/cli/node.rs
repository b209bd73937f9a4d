//! `sssmnet node [--ros-args ...]`: the live ROS 2 node.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Context, Result};
use sssmnet_node::params::{self, ParamStore};
use sssmnet_node::pipeline::live::{resume_from_checkpoints, LiveBackend, SHUTDOWN_DEADLINE};
use sssmnet_node::pipeline::settings::PipelineSettings;
use sssmnet_node::ros::{run_node, RosArgs, StereoBackend};

use super::common;

const HELP: &str = "\
The live ROS 2 node: disparity (and depth, confidence) from rectified stereo images, learning online.

Usage: sssmnet node [--ros-args [-r FROM:=TO]... [-p NAME:=VALUE]... [--params-file FILE]... [--log-level LEVEL]]
       sssmnet node --dump-params
       sssmnet node --help

  --ros-args          ROS 2 arguments follow (as rclcpp takes them)
    -r, --remap FROM:=TO   remap a name (__ns:=/stereo, __node:=sssmnet, left/image_rect:=/cam/left)
    -p, --param NAME:=VALUE set a parameter (see --dump-params for every one with its range)
    --params-file FILE     a ROS 2 parameter file (launch-configs/default.yaml)
    --log-level LEVEL      debug, info, warn, error
  --dump-params       print every parameter with its default, description and range, as a parameter file
  -h, --help          print this help

Topics (relative to the namespace): in left/image_rect, right/image_rect, left/camera_info,
right/camera_info; out disparity, depth, confidence, and /diagnostics.
";

pub fn run(argv: Vec<String>) -> Result<()> {
    // Before --ros-args only: after it, `-h` is not a ROS argument and stays an error.
    if matches!(argv.first().map(String::as_str), Some("--help" | "-h")) {
        print!("{HELP}");
        return Ok(());
    }
    // The parameter file at the defaults (launch-configs/default.yaml is this output).
    if argv.first().map(String::as_str) == Some("--dump-params") {
        print!("{}", params::defaults_yaml());
        return Ok(());
    }
    let args = RosArgs::parse(argv).context("parsing the node's arguments")?;
    let level = args.log_levels.iter().rev().find(|l| !l.contains(":=")).cloned().unwrap_or_else(|| "info".into());
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or(level)).init();
    if let Some(extra) = args.other.first() {
        anyhow::bail!("unexpected argument `{extra}` (node options go after --ros-args, e.g. -p name:=value)");
    }
    let mut store = ParamStore::new();
    args.apply_params(&mut store).context("invalid parameters")?;
    let settings = PipelineSettings::from_params(&store)?;
    let mut model = common::load_pipeline_model(&settings)?;
    let max_disp = settings.max_disparity;
    anyhow::ensure!(
        max_disp == 0 || max_disp == model.config().volume.max_disparity,
        "model.max_disparity = {max_disp} does not match the weights' {} (0 = the weights' value)",
        model.config().volume.max_disparity
    );
    let mut scenes = Vec::new();
    if !settings.checkpoint_dir.is_empty() {
        let dir = PathBuf::from(&settings.checkpoint_dir);
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        if let Some(r) = resume_from_checkpoints(&dir, &mut model, settings.online.scene_memory > 0) {
            log::info!("resumed from checkpoint {} ({} scenes remembered)", r.path.display(), r.scenes.len());
            scenes = r.scenes;
        }
    }
    log::info!(
        "{} preset ({} parameters) on {:?}; online learning {}",
        model.config().preset,
        model.parameter_count(),
        model.device(),
        if settings.online_enabled { "on" } else { "off" }
    );
    let backend = Arc::new(LiveBackend::start_resumed(model, &settings, scenes)?);
    let result = run_node(args, backend.clone() as Arc<dyn StereoBackend>);
    // SIGINT/SIGTERM ended run_node, which told the backend to stop: the trainer finishes its
    // admission or step and writes its final checkpoint, within the deadline.
    if !backend.shutdown_within(SHUTDOWN_DEADLINE) {
        // A thread is still inside libtorch: leave without running its exit-time destructors.
        // What is on disk is complete (atomic writes; a killed save's temporary file is removed
        // at the next start).
        // SAFETY: _exit(2) ends the process; nothing of ours runs after it.
        unsafe { libc::_exit(1) };
    }
    result
}
