//! `sssmnet train`: self-supervised training from stereo pairs. Ground truth, where a dataset has it,
//! is only used to print progress (`--eval`); it never reaches the loss.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use sssmnet::dataset::{self, StereoSample};
use sssmnet::matcher::SgmConfig;
use sssmnet::metrics;
use sssmnet::proxy::{labeller_for, ProxyLabels};
use sssmnet::trainer::{random_crop, Rng};
use sssmnet::{checkpoint, LossConfig, Model, OptimConfig, Trainer};
use tch::Tensor;

use sssmnet_node::pipeline::settings::DEFAULT_PRESET;
use sssmnet_node::replay::report;

use super::common;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Training pairs: scene folders, folders of scenes, or manifests (every view pair is used).
    #[arg(long, required = true)]
    data: Vec<PathBuf>,
    #[arg(long, default_value = DEFAULT_PRESET)]
    preset: String,
    /// A network configuration file (YAML) instead of a preset.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Start from these weights instead of a random initialisation.
    #[arg(long, conflicts_with = "from_scratch")]
    weights: Option<PathBuf>,
    /// Build the network from --preset/--config and copy in the weights of this checkpoint that it
    /// shares (a warm start of a grown network: new modules keep their initialisation).
    #[arg(long, conflicts_with = "weights")]
    init: Option<PathBuf>,
    /// Start from a random initialisation (the default when no --weights).
    #[arg(long)]
    from_scratch: bool,
    /// Continue from the last complete save in OUT (state.json and the files it names).
    #[arg(long)]
    resume: bool,
    #[arg(long, default_value = "runs/train")]
    out: PathBuf,
    #[arg(long, default_value_t = 2000)]
    steps: u64,
    #[arg(long, default_value_t = 1)]
    batch: usize,
    /// Crop height and width (the paper trains on 256x512).
    #[arg(long, default_value_t = 256)]
    crop_height: usize,
    #[arg(long, default_value_t = 512)]
    crop_width: usize,
    /// Resize factors the training images are loaded at (several: multi-scale training).
    #[arg(long, default_values_t = vec![0.6667])]
    scale: Vec<f64>,
    /// Randomly flip pairs upside down (rows stay rectified).
    #[arg(long)]
    vflip: bool,
    #[arg(long, default_value_t = 500)]
    checkpoint_every: u64,
    /// Pairs with ground truth to report accuracy on while training (never used for the loss).
    #[arg(long)]
    eval: Vec<PathBuf>,
    #[arg(long, default_value_t = 1.0)]
    eval_scale: f64,
    #[arg(long, default_value_t = 250)]
    eval_every: u64,
    #[arg(long, default_value_t = OptimConfig::default().learning_rate)]
    lr: f64,
    /// `rmsprop` (the paper's) or `adam`.
    #[arg(long, default_value_t = OptimConfig::default().optimizer)]
    optimizer: sssmnet::config::Optimizer,
    #[arg(long, default_value_t = OptimConfig::default().learning_rate_after)]
    lr_after: f64,
    #[arg(long, default_value_t = OptimConfig::default().decay_step)]
    decay_step: u64,
    #[arg(long, default_value_t = LossConfig::default().w_s_start)]
    ws_start: f64,
    #[arg(long, default_value_t = LossConfig::default().w_s_end)]
    ws_end: f64,
    #[arg(long, default_value_t = LossConfig::default().w_s_hold)]
    ws_hold: u64,
    #[arg(long, default_value_t = LossConfig::default().w_s_ramp_steps)]
    ws_ramp: u64,
    #[arg(long, default_value_t = LossConfig::default().w_m)]
    w_m: f64,
    #[arg(long, default_value_t = LossConfig::default().w_c)]
    w_c: f64,
    /// Steps at the start on the hypothesis-level term alone (omega_p = omega_c = 0).
    #[arg(long, default_value_t = LossConfig::default().photometric_hold)]
    photometric_hold: u64,
    /// omega_p, the unary (photometric) weight.
    #[arg(long, default_value_t = LossConfig::default().w_p)]
    w_p: f64,
    /// Steps with omega_m = 0 at the start.
    #[arg(long, default_value_t = LossConfig::default().w_m_hold)]
    w_m_hold: u64,
    /// Weight of the hypothesis-level unary term (0: the paper's loss alone).
    #[arg(long, default_value_t = LossConfig::default().w_volume)]
    w_volume: f64,
    /// Weight of the proxy term: L1 to the semi-global matcher's confident disparities, computed
    /// once per training pair at load (0: no labels, the photometric loss alone).
    #[arg(long, default_value_t = 0.0)]
    w_proxy: f64,
    /// Pyramid factors of the photometric terms (e.g. 1 2 4 8); the paper uses 1.
    #[arg(long, num_args = 1.., default_values_t = LossConfig::default().scales)]
    loss_scales: Vec<i64>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long, default_value = "auto")]
    device: String,
    #[arg(long)]
    threads: Option<usize>,
    /// Print a progress line every N steps.
    #[arg(long, default_value_t = 10)]
    log_every: u64,
}

/// A training pair and, when the loss has a proxy term, the matcher's labels of it.
struct TrainingPair {
    sample: StereoSample,
    proxy: Option<ProxyLabels>,
}

fn load_all(paths: &[PathBuf], scales: &[f64], matcher: Option<&SgmConfig>) -> Result<Vec<TrainingPair>> {
    let mut out = Vec::new();
    for p in paths {
        for spec in dataset::discover(p)? {
            for &s in scales {
                let mut sample = spec.load(s).with_context(|| format!("loading {}", spec.name))?;
                // Training never sees ground truth.
                sample.gt_left = None;
                sample.gt_right = None;
                let proxy = match matcher {
                    Some(m) => Some(
                        ProxyLabels::from_images(&sample.left, &sample.right, m)
                            .with_context(|| format!("labelling {}", spec.name))?,
                    ),
                    None => None,
                };
                out.push(TrainingPair { sample, proxy });
            }
        }
    }
    Ok(out)
}

fn load_eval(paths: &[PathBuf], scale: f64) -> Result<Vec<StereoSample>> {
    let mut out = Vec::new();
    for p in paths {
        for spec in dataset::with_ground_truth(dataset::discover(p)?) {
            out.push(spec.load(scale)?);
        }
    }
    Ok(out)
}

/// Mean bad-1 / bad-3 / EPE (non-occluded) over the evaluation pairs.
fn evaluate(model: &Model, samples: &[StereoSample]) -> Result<(f64, f64, f64)> {
    let mut ms = Vec::new();
    for s in samples {
        let (d, _) = model.predict_images(&s.left, &s.right)?;
        if let Some(gt) = &s.gt_left {
            ms.push(metrics::evaluate_pair(&d, gt, s.gt_right.as_ref()).noc);
        }
    }
    let m = metrics::mean(&ms);
    Ok((m.bad_1, m.bad_3, m.epe))
}

fn batch(pairs: &[TrainingPair], args: &Args, rng: &mut Rng) -> (Tensor, Tensor, Option<ProxyLabels>) {
    let mut ls = Vec::new();
    let mut rs = Vec::new();
    let mut ps = Vec::new();
    // Crops of one batch must share a size: use the smallest sample's extent when it is smaller.
    let picks: Vec<&TrainingPair> = (0..args.batch).map(|_| &pairs[rng.below(pairs.len())]).collect();
    let h = picks.iter().map(|p| p.sample.left.height).min().unwrap_or(0).min(args.crop_height);
    let w = picks.iter().map(|p| p.sample.left.width).min().unwrap_or(0).min(args.crop_width);
    for pick in picks {
        let s = &pick.sample;
        let (mut l, mut r, mut p) = random_crop(&s.left, &s.right, pick.proxy.as_ref(), h, w, rng);
        if args.vflip && rng.coin() {
            l = l.flip([2]);
            r = r.flip([2]);
            p = p.map(|p| ProxyLabels { left: p.left.flip([2]), right: p.right.flip([2]) });
        }
        ls.push(l);
        rs.push(r);
        ps.extend(p);
    }
    let proxy = (!ps.is_empty()).then(|| ProxyLabels::cat(&ps));
    (Tensor::cat(&ls, 0), Tensor::cat(&rs, 0), proxy)
}

pub fn run(args: Args) -> Result<()> {
    common::set_threads(args.threads);
    let device = common::device(&args.device)?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let files = RunFiles::in_dir(&args.out);
    // What a save killed midway left behind (a file under its final name is always complete).
    checkpoint::remove_stale_temp_files(&args.out, RunFiles::is_saved, None);
    let resumed = if args.resume && files.state.exists() { Some(SavedState::read(&args.out, &files)?) } else { None };
    let (model, start_step) = if let Some(saved) = &resumed {
        println!("resuming from {} at step {}", saved.weights.display(), saved.step);
        (checkpoint::load(&saved.weights, device)?, saved.step)
    } else if let Some(w) = &args.weights {
        (common::load_model(Some(w), None, device)?, 0)
    } else {
        let mut model =
            Model::new(&common::net_config(&args.preset, args.config.as_deref())?, device, args.seed as i64)?;
        if let Some(init) = &args.init {
            let fresh = checkpoint::load_matching(&mut model, init)
                .with_context(|| format!("warm start from {}", init.display()))?;
            println!("warm start from {}: {} new variables ({})", init.display(), fresh.len(), fresh.join(" "));
        }
        (model, 0)
    };
    let loss = LossConfig {
        w_s_start: args.ws_start,
        w_s_end: args.ws_end,
        w_s_hold: args.ws_hold,
        w_s_ramp_steps: args.ws_ramp,
        w_m: args.w_m,
        w_c: args.w_c,
        w_p: args.w_p,
        photometric_hold: args.photometric_hold,
        w_m_hold: args.w_m_hold,
        w_volume: args.w_volume,
        w_proxy: args.w_proxy,
        scales: args.loss_scales.clone(),
        ..Default::default()
    };
    let optim = OptimConfig {
        learning_rate: args.lr,
        learning_rate_after: args.lr_after,
        decay_step: args.decay_step,
        optimizer: args.optimizer,
        ..Default::default()
    };
    let mut trainer = Trainer::new(model, loss, optim)?;
    trainer.step = start_step;
    // Older runs saved no optimiser state and derived the generator from the step.
    let mut rng = match &resumed {
        Some(SavedState { rng: Some(state), optimizer, .. }) => {
            trainer.load_optimizer_state(&checkpoint::load_tensors(optimizer)?)?;
            Rng::new(*state)
        }
        _ => Rng::new(args.seed.wrapping_add(start_step.wrapping_mul(7919))),
    };
    // A kill after state.json and before the copies under the fixed names: finish that save.
    if let Some(saved) = resumed.as_ref().filter(|s| s.weights != files.latest) {
        write_fixed_names(&trainer, &args.out, &files, &saved.optimizer)?;
    }

    let matcher = labeller_for(&SgmConfig::default(), trainer.model.config());
    let samples = load_all(&args.data, &args.scale, (args.w_proxy > 0.0).then_some(&matcher))?;
    let eval = load_eval(&args.eval, args.eval_scale)?;
    println!(
        "training {} ({} parameters) on {} pairs, crop {}x{}, batch {}, {} steps, device {device:?}",
        trainer.model.config().preset,
        trainer.model.parameter_count(),
        samples.len(),
        args.crop_height,
        args.crop_width,
        args.batch,
        args.steps
    );
    let log_path = args.out.join("log.csv");
    let new_log = !log_path.exists() || !args.resume;
    if !new_log {
        // Rows logged after the checkpoint resumed from were not kept: they are logged again.
        let text = std::fs::read_to_string(&log_path)?;
        let kept: Vec<&str> = text
            .lines()
            .enumerate()
            .filter(|(i, l)| {
                *i == 0 || l.split(',').next().and_then(|v| v.parse::<u64>().ok()).is_some_and(|k| k <= start_step)
            })
            .map(|(_, l)| l)
            .collect();
        std::fs::write(&log_path, kept.join("\n") + "\n")?;
    }
    let mut log =
        std::fs::OpenOptions::new().create(true).append(!new_log).write(true).truncate(new_log).open(&log_path)?;
    if new_log {
        writeln!(
            log,
            "step,total,unary,smoothness,consistency,max_depth,lr,w_s,seconds,eval_bad1,eval_bad3,eval_epe,proxy"
        )?;
    }
    let t0 = Instant::now();
    let mut window = Vec::new();
    while trainer.step < args.steps {
        let (l, r, p) = batch(&samples, &args, &mut rng);
        let report = match trainer.train_step(&l, &r, p.as_ref(), None) {
            Ok(r) => r,
            Err(e) => {
                eprintln!("step {}: {e}; skipped", trainer.step);
                continue;
            }
        };
        let step = trainer.step;
        window.push(report.terms.total);
        let evaluation = if !eval.is_empty() && (step % args.eval_every == 0 || step == args.steps) {
            Some(evaluate(&trainer.model, &eval)?)
        } else {
            None
        };
        let t = report.terms;
        let (b1, b3, epe) = evaluation.map_or((String::new(), String::new(), String::new()), |(a, b, c)| {
            (format!("{a:.3}"), format!("{b:.3}"), format!("{c:.4}"))
        });
        writeln!(
            log,
            "{step},{:.6},{:.6},{:.6},{:.6},{:.4},{:.2e},{:.2e},{:.1},{b1},{b3},{epe},{:.4}",
            t.total,
            t.unary,
            t.smoothness,
            t.consistency,
            t.max_depth,
            report.learning_rate,
            report.smoothness_weight,
            t0.elapsed().as_secs_f64(),
            t.proxy
        )?;
        if step % args.log_every == 0 || evaluation.is_some() {
            let done = (step - start_step) as f64;
            let rate = t0.elapsed().as_secs_f64() / done.max(1.0);
            let eta = rate * (args.steps - step) as f64;
            let mean = window.iter().sum::<f64>() / window.len().max(1) as f64;
            window.clear();
            let ev =
                evaluation.map_or(String::new(), |(a, b, c)| format!("  eval bad1 {a:.2}% bad3 {b:.2}% epe {c:.3}"));
            println!(
                "[{step}/{}] loss {mean:.4} (unary {:.4} smooth {:.3} loop {:.4} mdh {:.2} hyp {:.4} proxy {:.3}) lr {:.1e} w_s {:.1e}  {rate:.2}s/step eta {}{ev}",
                args.steps,
                t.unary,
                t.smoothness,
                t.consistency,
                t.max_depth,
                t.hypothesis,
                t.proxy,
                report.learning_rate,
                report.smoothness_weight,
                fmt_duration(eta)
            );
            log.flush()?;
        }
        if step % args.checkpoint_every == 0 || step == args.steps {
            save(&trainer, &rng, &args.out, step, &files)?;
        }
    }
    Ok(())
}

/// The files a run resumes from, in its output folder.
struct RunFiles {
    latest: PathBuf,
    optimizer: PathBuf,
    state: PathBuf,
}

impl RunFiles {
    /// Whether `name` is a file that `save` writes.
    fn is_saved(name: &str) -> bool {
        name.ends_with(".safetensors") || name == "state.json"
    }

    fn in_dir(out: &Path) -> Self {
        Self {
            latest: out.join("latest.safetensors"),
            optimizer: out.join("optimizer.safetensors"),
            state: out.join("state.json"),
        }
    }
}

/// A save as state.json records it.
struct SavedState {
    step: u64,
    /// The generator's state (runs saved before it was recorded have none, nor optimiser state).
    rng: Option<u64>,
    weights: PathBuf,
    optimizer: PathBuf,
}

impl SavedState {
    fn read(out: &Path, files: &RunFiles) -> Result<Self> {
        let path = &files.state;
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let state: serde_json::Value =
            serde_json::from_str(&text).with_context(|| format!("{} is not JSON", path.display()))?;
        // Runs saved before state.json named its files kept them under the fixed names only, as
        // does a copy of latest, optimizer and state alone (scripts/pretrain_realtime.sh).
        let file = |key: &str, fixed: &Path| match state[key].as_str().map(|n| out.join(n)) {
            Some(named) if named.exists() => named,
            _ => fixed.to_path_buf(),
        };
        Ok(SavedState {
            step: state["step"].as_u64().with_context(|| format!("{} has no step", path.display()))?,
            rng: state["rng"].as_u64(),
            weights: file("weights", &files.latest),
            optimizer: file("optimizer", &files.optimizer),
        })
    }
}

/// Everything a later session needs to continue the run exactly: weights, optimiser moments,
/// step and the generator's state. Each file is written atomically and the set is committed by
/// state.json, written after the files it names: a kill at any point leaves the previous set
/// for `--resume` (tests/checkpoint_kill.rs).
fn save(trainer: &Trainer, rng: &Rng, out: &Path, step: u64, files: &RunFiles) -> Result<()> {
    let weights = format!("step{step:06}.safetensors");
    let optimizer = format!("optimizer_step{step:06}.safetensors");
    checkpoint::save(&trainer.model, &out.join(&weights))?;
    checkpoint::save_tensors(&trainer.optimizer_state(), &out.join(&optimizer))?;
    let state = serde_json::json!({"step": step, "rng": rng.state(), "weights": weights, "optimizer": optimizer});
    checkpoint::write_atomic(&files.state, state.to_string().as_bytes())?;
    write_fixed_names(trainer, out, files, &out.join(&optimizer))?;
    plot_curves(out)
}

/// The committed save under the names that `--weights` users and scripts read
/// (latest.safetensors, optimizer.safetensors); the optimiser files of earlier saves are removed.
fn write_fixed_names(trainer: &Trainer, out: &Path, files: &RunFiles, committed: &Path) -> Result<()> {
    checkpoint::save(&trainer.model, &files.latest)?;
    checkpoint::save_tensors(&trainer.optimizer_state(), &files.optimizer)?;
    for entry in std::fs::read_dir(out)?.filter_map(|e| e.ok()) {
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if name.starts_with("optimizer_step") && name.ends_with(".safetensors") && entry.path() != committed {
            let _ = std::fs::remove_file(entry.path());
        }
    }
    Ok(())
}

/// `curves.png` from `log.csv`: the training loss (red, mean of 25-step windows) and the
/// evaluation bad-1 (blue) against steps.
fn plot_curves(out: &Path) -> Result<()> {
    let text = std::fs::read_to_string(out.join("log.csv"))?;
    let mut loss = Vec::new();
    let mut bad1 = Vec::new();
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        loss.push(f.get(1).and_then(|v| v.parse::<f64>().ok()).unwrap_or(f64::NAN));
        bad1.push(f.get(9).and_then(|v| v.parse::<f64>().ok()).unwrap_or(f64::NAN));
    }
    let smooth: Vec<f64> = loss.chunks(25).map(|c| c.iter().sum::<f64>() / c.len() as f64).collect();
    let bad1: Vec<f64> =
        bad1.chunks(25).map(|c| c.iter().copied().find(|v| v.is_finite()).unwrap_or(f64::NAN)).collect();
    report::plot_png(&[("loss", smooth), ("bad-1", bad1)], &out.join("curves.png"))
}

fn fmt_duration(s: f64) -> String {
    let s = s.max(0.0) as u64;
    format!("{}:{:02}:{:02}", s / 3600, s / 60 % 60, s % 60)
}
