//! Helpers shared by the subcommands: devices, weights, threads, the bits of scored pairs.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use sssmnet::dataset::StereoSample;
use sssmnet::{checkpoint, Model, NetConfig};

use sssmnet_node::pipeline::settings::{PipelineSettings, DEFAULT_PRESET};
use tch::Device;

/// The weights shipped in the repository for a preset.
pub fn shipped_weights(preset: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join("weights").join(format!("{preset}.safetensors"))
}

pub fn device(name: &str) -> Result<Device> {
    Ok(sssmnet::trainer::parse_device(name)?)
}

/// Loads `weights` (which carry their configuration); when a preset is also named, the two must
/// agree. Without weights, the shipped ones of the preset.
pub fn load_model(weights: Option<&Path>, preset: Option<&str>, device: Device) -> Result<Model> {
    let path = match weights {
        Some(p) => p.to_path_buf(),
        None => shipped_weights(preset.unwrap_or(DEFAULT_PRESET)),
    };
    let model = checkpoint::load(&path, device).with_context(|| format!("loading weights {}", path.display()))?;
    if let Some(p) = preset {
        let expected = NetConfig::preset(p)?;
        anyhow::ensure!(
            model.config() == &expected,
            "weights {} are not of preset `{p}`: {}",
            path.display(),
            checkpoint::describe_mismatch(model.config(), &expected)
        );
    }
    Ok(model)
}

/// The pipeline's network as its settings describe it (`model.*`, `device`).
pub fn load_pipeline_model(settings: &PipelineSettings) -> Result<Model> {
    let device = device(&settings.device)?;
    let weights = (!settings.weights.is_empty()).then(|| PathBuf::from(&settings.weights));
    let mut model = load_model(weights.as_deref(), Some(&settings.preset), device)?;
    settings.configure_inference(&mut model);
    Ok(model)
}

/// How `eval` and `label` take a resized pair: rounded to 8 bits a channel, as the node's frames
/// are ([`StereoSample::quantised`]), unless `--float`.
#[derive(clap::Args, Debug, Clone, Copy)]
pub struct Bits {
    /// Score the resized pair as it is, between the 8-bit levels, instead of rounded to them as the
    /// node's frames are (`StereoSample::quantised`; the figures before 2026-12-25).
    #[arg(long)]
    pub float: bool,
}

impl Bits {
    /// The pair as it is scored.
    pub fn apply(self, sample: StereoSample) -> StereoSample {
        if self.float {
            sample
        } else {
            sample.quantised()
        }
    }

    /// The JSON reports' `bits`.
    pub fn name(self) -> &'static str {
        if self.float {
            "float"
        } else {
            "8"
        }
    }
}

/// Uses every core for intra-op parallelism unless told otherwise.
pub fn set_threads(threads: Option<usize>) {
    if let Some(n) = threads {
        tch::set_num_threads(n as i32);
    }
}

/// Peak resident memory of this process in MiB (Linux VmHWM).
pub fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

pub fn median(values: &mut [f64]) -> f64 {
    values.sort_by(|a, b| a.total_cmp(b));
    let n = values.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        values[n / 2]
    } else {
        (values[n / 2 - 1] + values[n / 2]) / 2.0
    }
}

/// A preset, or a network configuration from a YAML/JSON file (same fields as `summary` prints).
pub fn net_config(preset: &str, file: Option<&Path>) -> Result<NetConfig> {
    let config: NetConfig = match file {
        Some(f) => {
            let text = std::fs::read_to_string(f).with_context(|| format!("reading {}", f.display()))?;
            serde_yaml::from_str(&text).with_context(|| format!("parsing {}", f.display()))?
        }
        None => NetConfig::preset(preset)?,
    };
    config.validate()?;
    Ok(config)
}
