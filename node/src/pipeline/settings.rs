//! The node's parameters read into the pipeline's configuration structs.

use sssmnet::online::OnlineConfig;
use sssmnet::LossConfig;

use super::convert::OutputOptions;
use crate::params::{ParamError, ParamStore};

/// Everything the pipeline reads from the parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct PipelineSettings {
    pub online_enabled: bool,
    pub online: OnlineConfig,
    pub output: OutputOptions,
    pub preset: String,
    /// Empty: the shipped weights of the preset.
    pub weights: String,
    /// Run the refinement at inference (`model.refinement`).
    pub refinement: bool,
    pub device: String,
    pub checkpoint_dir: String,
    pub checkpoint_interval_s: f64,
}

impl PipelineSettings {
    pub fn from_params(p: &ParamStore) -> Result<Self, ParamError> {
        let mb = p.get_i64("online_learning.replay_capacity_mb")?.max(1) as usize;
        let online = OnlineConfig {
            learning_rate: p.get_f64("online_learning.learning_rate")?,
            smoothness_weight: p.get_f64("online_learning.smoothness_weight")?,
            steps_per_swap: p.get_i64("online_learning.steps_per_swap")?.max(1) as u64,
            batch_size: p.get_i64("online_learning.batch_size")?.max(1) as usize,
            rollback_factor: p.get_f64("online_learning.rollback_factor")?,
            replay_capacity: p.get_i64("online_learning.replay_capacity")?.max(1) as usize,
            replay_capacity_bytes: mb << 20,
            novelty_gate: p.get_bool("online_learning.novelty_gate")?,
            loss: LossConfig {
                w_volume: p.get_f64("online_learning.hypothesis_weight")?,
                w_m: p.get_f64("online_learning.max_depth_weight")?,
                ..OnlineConfig::default().loss
            },
            ..OnlineConfig::default()
        };
        Ok(Self {
            online_enabled: p.get_bool("online_learning.enabled")?,
            online,
            output: OutputOptions {
                publish_depth: p.get_bool("publish_depth")?,
                publish_confidence: p.get_bool("publish_confidence")?,
                confidence_threshold: p.get_f64("confidence_threshold")?,
            },
            preset: p.get_str("model.preset")?.to_string(),
            weights: p.get_str("model.weights")?.to_string(),
            refinement: p.get_bool("model.refinement")?,
            device: p.get_str("device")?.to_string(),
            checkpoint_dir: p.get_str("checkpoint.dir")?.to_string(),
            checkpoint_interval_s: p.get_f64("checkpoint.interval_s")?,
        })
    }
}
