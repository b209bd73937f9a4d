//! `sssmnet replay BAG [--out OUT]`: offline evaluation through the node's own pipeline.

use std::path::PathBuf;

use anyhow::{Context, Result};
use sssmnet_node::params::{parse_assignment, ParamFile, ParamStore, ParamValue};
use sssmnet_node::pipeline::settings::PipelineSettings;
use sssmnet_node::replay::{self, ReplayOptions, Topics};

use super::common;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// A `.mcap` file or a rosbag2 directory.
    bag: PathBuf,
    /// Output bag: a `.mcap` file, or a rosbag2 directory when it has no extension. Without it no
    /// bag is written (the accuracy, `--report` and `--summary` are the same): with `--realtime`
    /// writing one takes CPU time the node on the robot would not spend.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Set a node parameter, e.g. `--set online_learning.enabled=false` (repeatable).
    #[arg(long = "set", value_name = "NAME=VALUE")]
    set: Vec<String>,
    /// A ROS 2 parameter file (`/**:` or `sssmnet:` then `ros__parameters:`), e.g. launch-configs/default.yaml.
    #[arg(long)]
    params: Vec<PathBuf>,
    /// Before predicting each frame, run N training steps on the replay buffer holding it
    /// (deterministic; 100 is the paper's self-improving protocol).
    #[arg(long, default_value_t = 0)]
    adapt_steps: usize,
    /// Pair left/right images whose stamps differ by at most this many seconds.
    #[arg(long, value_name = "SECONDS")]
    approximate_sync: Option<f64>,
    /// Exit 0 even when the bag is truncated or corrupt (what was intact is still processed).
    #[arg(long)]
    allow_truncated: bool,
    /// Write per-frame CSV/JSON, disparity and error PNGs and plots here.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Write one JSON object summarising the run here.
    #[arg(long)]
    summary: Option<PathBuf>,
    /// Namespace of the topics in the bag.
    #[arg(long, default_value = "/stereo")]
    namespace: String,
    /// Frames that get PNGs in the report.
    #[arg(long, default_value_t = 4)]
    report_images: usize,
    #[arg(long)]
    threads: Option<usize>,
    /// Play the bag at its recorded rate through the live node's pipeline (its threads,
    /// newest-wins hand-off and training budget): pairs inference cannot keep up with are
    /// superseded and counted, as on the robot.
    #[arg(long)]
    realtime: bool,
    /// With --realtime: play at this multiple of the recorded rate (as `ros2 bag play --rate`).
    #[arg(long, value_name = "X", requires = "realtime")]
    rate: Option<f64>,
    /// The node's trainer in the bag's time instead of the machine's (deterministic): every frame
    /// inferred, and each training step and frame admission taking these milliseconds, e.g. the
    /// robot's `trainer_step_ms` and `trainer_admission_ms` from `/diagnostics`. The trainer takes
    /// frames and publishes weights by the node's rules; `train_share` is not modelled.
    #[arg(long, num_args = 2, value_names = ["STEP", "ADMISSION"], conflicts_with_all = ["realtime", "adapt_steps"])]
    trainer_ms: Option<Vec<f64>>,
}

pub fn run(args: Args) -> Result<()> {
    common::set_threads(args.threads);
    let mut params = ParamStore::new();
    let fqn = format!("{}/sssmnet", args.namespace.trim_end_matches('/'));
    for file in &args.params {
        let f = ParamFile::load(file).with_context(|| format!("reading {}", file.display()))?;
        params.apply_overrides(&f.overrides_for(&fqn)).with_context(|| format!("applying {}", file.display()))?;
    }
    let mut sets = args.set.iter().map(|s| parse_assignment(s)).collect::<Result<Vec<_>, _>>()?;
    // `--approximate-sync T` is the two parameters, checked by their declarations like any other.
    if let Some(t) = args.approximate_sync {
        sets.push(("approximate_sync".into(), ParamValue::Bool(true)));
        sets.push(("approximate_sync_tolerance_seconds".into(), ParamValue::Double(t)));
    }
    params.apply_overrides(&sets)?;
    let settings = PipelineSettings::from_params(&params)?;
    let sync = settings.sync_policy();
    let queue_size = settings.queue_size;
    let model = common::load_pipeline_model(&settings)?;
    let opts = ReplayOptions {
        bag: args.bag,
        out: args.out,
        topics: transport_topics(Topics::under(&args.namespace), &settings.image_transport),
        settings,
        sync,
        queue_size,
        adapt_steps: args.adapt_steps,
        allow_truncated: args.allow_truncated,
        report_dir: args.report,
        summary: args.summary,
        report_images: args.report_images,
        realtime: args.realtime.then(|| args.rate.unwrap_or(1.0)),
        trainer_costs: args.trainer_ms.map(|v| replay::TrainerCosts { step_ms: v[0], admission_ms: v[1] }),
    };
    let outcome = replay::run(&opts, model)?;
    println!("frames in {}, frames out {}", outcome.frames_in, outcome.frames_out);
    if let Some(rt) = &outcome.realtime {
        println!(
            "realtime x{}: {:.1} s, {} pairs, {} superseded, {:.2} inferred/s, {} trainer steps ({:.2}/s), {} rollbacks",
            rt.rate,
            rt.wall_s,
            rt.pairs_submitted,
            rt.pairs_superseded,
            rt.inferred_per_s,
            rt.trainer_steps,
            rt.trainer_steps_per_s,
            rt.trainer_rollbacks
        );
        if !rt.cpu_cores.is_empty() {
            let cores: Vec<String> = (sssmnet_node::pipeline::thread_cpu::ROLES.iter())
                .filter_map(|role| rt.cpu_cores.get(*role).map(|c| format!("{role} {c:.2}")))
                .collect();
            println!("cores used: {}", cores.join(", "));
        }
    }
    for (reason, n) in outcome.drops.iter().filter(|(_, n)| *n > 0) {
        println!("dropped {n} image(s): {}", reason.as_str());
    }
    if let Some(m) = replay::report::mean(&outcome.frames) {
        let (n, a) = (m.noc, m.all);
        println!(
            "MEAN over {} frames with ground truth (non-occluded): bad-0.5 {:.2}%  bad-1 {:.2}%  bad-2 {:.2}%  bad-3 {:.2}%  EPE {:.3} px  D1 {:.2}%",
            outcome.frames.iter().filter(|f| f.metrics.is_some()).count(),
            n.bad_0_5, n.bad_1, n.bad_2, n.bad_3, n.epe, n.d1
        );
        println!(
            "MEAN (all pixels with ground truth): bad-0.5 {:.2}%  bad-1 {:.2}%  bad-2 {:.2}%  bad-3 {:.2}%  EPE {:.3} px  D1 {:.2}%",
            a.bad_0_5, a.bad_1, a.bad_2, a.bad_3, a.epe, a.d1
        );
    }
    if let Some(d) = &outcome.damage {
        if args.allow_truncated {
            eprintln!("warning: the bag ended early: {d}");
        } else {
            anyhow::bail!("the bag ended early: {d} (the {} frames before it were processed and written; --allow-truncated to accept)", outcome.frames_out);
        }
    }
    Ok(())
}

/// With `image_transport: compressed`, the images are read from `<image topic>/compressed`
/// (image_transport's naming); the camera_info topics stay.
fn transport_topics(mut topics: Topics, image_transport: &str) -> Topics {
    if image_transport == "compressed" {
        topics.left_image.push_str("/compressed");
        topics.right_image.push_str("/compressed");
    }
    topics
}
