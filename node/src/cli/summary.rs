//! `sssmnet summary`: the network as built, as JSON.

use std::path::PathBuf;

use anyhow::Result;
use serde_json::json;
use sssmnet::{checkpoint, Model, NetConfig};
use sssmnet_node::pipeline::settings::DEFAULT_PRESET;
use tch::Device;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// `realtime`, `fast` or `paper`.
    #[arg(long, default_value = DEFAULT_PRESET)]
    preset: String,
    /// Describe the network stored in these weights instead of a preset.
    #[arg(long)]
    weights: Option<PathBuf>,
}

pub fn run(args: Args) -> Result<()> {
    let config = match &args.weights {
        Some(w) => checkpoint::read_config(w)?,
        None => NetConfig::preset(&args.preset)?,
    };
    let model = Model::new(&config, Device::Cpu, 0)?;
    let c = model.config();
    let out = json!({
        "preset": c.preset,
        "feature": {"conv_layers": c.feature.conv_layers, "channels": c.feature.channels, "downsample": c.feature.downsample},
        "volume": {
            "mode": c.volume.mode,
            "max_disparity": c.volume.max_disparity,
            "levels_at_feature_resolution": c.volume_disparities(),
            "output_max_disparity": c.output_max_disparity(),
        },
        "regularizer": {"channels": c.regularizer.channels, "down_levels": c.regularizer.down_levels},
        "stages": c.stages,
        "refinement": c.refinement,
        "input_size_multiple": c.size_multiple(),
        "parameters": model.parameter_count(),
    });
    println!("{}", serde_json::to_string_pretty(&out)?);
    Ok(())
}
