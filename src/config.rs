//! Network, loss and optimiser configuration, with the two presets of the same code: `paper` (the
//! sizes of section 3.1 / 5.1) and `fast` (real time on a few CPU cores).

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Feature extractor (section 3.1.1): 3x3 convolutions with a skip connection every 3 layers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FeatureConfig {
    /// Number of 3x3 convolutions, downsampling ones included (18 in the paper).
    pub conv_layers: usize,
    /// Output (and internal) channels (64 in the paper).
    pub channels: i64,
    /// Spatial factor of the features relative to the input: 1, 2, 4, 8 (GC-Net works at 1/2).
    pub downsample: i64,
}

/// How the cross feature volume is built.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VolumeMode {
    /// F_LR(u,v,d) = f_L(u,v) || f_R(u-d,v), the paper's construction.
    Concat,
    /// The same plus a normalised correlation channel (see `cost_volume`).
    ConcatCorr,
}

/// Cross feature volume (section 3.1.2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VolumeConfig {
    pub mode: VolumeMode,
    /// Disparity range D at input resolution: d = 0..D-1 (the paper uses 160).
    pub max_disparity: i64,
}

/// Res-TDM 3D regulariser (section 3.1.3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RegularizerConfig {
    /// Channels of the 3D convolutions (F in the paper's notation).
    pub channels: i64,
    /// Number of stride-2 levels C_i (4 in the paper: down to 1/16 of the volume).
    pub down_levels: usize,
}

/// Disparity refinement after the soft argmin (`refinement`; not in the paper).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct RefinementConfig {
    /// Channels of the 2D refinement network; 0 disables it (the paper's network).
    pub channels: i64,
    /// Dilation of each residual 3x3 convolution.
    pub dilations: Vec<i64>,
    /// Resolution it runs at, relative to the input: 1 (full) or 2 (half, 4x cheaper).
    pub downsample: i64,
}

/// A coarse-to-fine residual stage after the volume (`stage`; not in the paper).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageConfig {
    /// Resolution relative to the input: a power of two, finer than the volume's and than the
    /// previous stage's.
    pub downsample: i64,
    /// Channels of the stage's 2D convolutions.
    pub channels: i64,
    /// Dilation of each residual 3x3 convolution.
    pub dilations: Vec<i64>,
    /// The local cost volume spans offsets -radius..=radius pixels (at the stage's resolution).
    pub radius: i64,
}

/// The whole network as built.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NetConfig {
    pub preset: String,
    pub feature: FeatureConfig,
    pub volume: VolumeConfig,
    pub regularizer: RegularizerConfig,
    /// Absent in checkpoints written before refinement existed: they load without one.
    #[serde(default)]
    pub refinement: RefinementConfig,
    /// Coarse-to-fine stages between the volume and the refinement, coarsest first; empty in the
    /// paper's network (and in checkpoints written before stages existed).
    #[serde(default)]
    pub stages: Vec<StageConfig>,
}

/// Loss weights of equation (6) and the unary term's lambdas (section 3.1.5, 5.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LossConfig {
    /// lambda_1, lambda_2, lambda_3 of the unary term: SSIM, L1, gradient.
    pub lambda_ssim: f64,
    pub lambda_l1: f64,
    pub lambda_grad: f64,
    /// omega_p: unary (photometric) weight.
    pub w_p: f64,
    /// omega_c: loop consistency weight (1 in all the paper's experiments).
    pub w_c: f64,
    /// omega_m: maximum-depth heuristic weight (0.001 in the paper).
    pub w_m: f64,
    /// omega_s from scratch: <= 0.001 or training collapses to the maximum disparity (section 5.1).
    pub w_s_start: f64,
    /// omega_s once converged (up to 0.1).
    pub w_s_end: f64,
    /// Steps over which omega_s ramps (log-linearly) from `w_s_start` to `w_s_end`, after `w_s_hold`.
    pub w_s_ramp_steps: u64,
    /// Steps at `w_s_start` before the ramp begins.
    pub w_s_hold: u64,
    /// Exclude pixels whose correspondence falls outside the other image from the photometric terms.
    pub mask_out_of_view: bool,
    /// Image-pyramid factors at which the unary and loop terms are evaluated and averaged ([1]: the
    /// paper's single scale). Coarse scales widen the basin of the photometric loss, whose
    /// gradient at full resolution only sees a pixel or two around the current estimate.
    #[serde(default = "default_scales")]
    pub scales: Vec<i64>,
    /// Steps with omega_m = 0 first: from scratch, the constant pull of the maximum-depth heuristic
    /// otherwise wins over the still uninformative photometric gradient and collapses d to 0.
    #[serde(default)]
    pub w_m_hold: u64,
    /// Weight of the hypothesis-level unary term (`losses::hypothesis_term`, not in the paper);
    /// 0 gives exactly the paper's equation (6).
    #[serde(default)]
    pub w_volume: f64,
    /// Steps at the start with omega_p = omega_c = 0, training on the hypothesis-level term alone:
    /// it gets every pixel into the basin of the photometric terms, which on their own (from
    /// scratch) settle on a constant disparity.
    #[serde(default)]
    pub photometric_hold: u64,
    /// Weight of the proxy term (`losses::proxy_term`, not in the paper): L1 to the semi-global
    /// matcher's confident disparities. 0 gives the photometric loss alone.
    #[serde(default)]
    pub w_proxy: f64,
    /// Weight of the anchor term (not in the paper): L1 to the initial weights' own disparities at
    /// the pixels the matcher leaves unlabelled (occlusions, no texture). There neither the
    /// labels nor, reliably, the photometric terms say anything, and fitting the labelled pixels
    /// drags them away from what the initial weights got right; 0 leaves them free.
    #[serde(default)]
    pub w_anchor: f64,
}

fn default_scales() -> Vec<i64> {
    vec![1]
}

impl Default for LossConfig {
    fn default() -> Self {
        Self {
            lambda_ssim: 0.80,
            lambda_l1: 0.15,
            lambda_grad: 0.15,
            w_p: 1.0,
            w_c: 1.0,
            w_m: 0.001,
            w_s_start: 0.001,
            w_s_end: 0.1,
            w_s_ramp_steps: 4000,
            w_s_hold: 1000,
            mask_out_of_view: true,
            scales: default_scales(),
            w_m_hold: 0,
            w_volume: 0.0,
            photometric_hold: 0,
            w_proxy: 0.0,
            w_anchor: 0.0,
        }
    }
}

impl LossConfig {
    /// omega_m at a training step.
    pub fn max_depth_weight(&self, step: u64) -> f64 {
        if step < self.w_m_hold {
            0.0
        } else {
            self.w_m
        }
    }

    /// omega_s at a training step: held at the from-scratch value, then a log-linear ramp.
    pub fn smoothness_weight(&self, step: u64) -> f64 {
        if step <= self.w_s_hold || self.w_s_ramp_steps == 0 || self.w_s_end <= self.w_s_start {
            return if step > self.w_s_hold && self.w_s_ramp_steps == 0 { self.w_s_end } else { self.w_s_start };
        }
        let t = ((step - self.w_s_hold) as f64 / self.w_s_ramp_steps as f64).min(1.0);
        let (a, b) = (self.w_s_start.max(1e-12).ln(), self.w_s_end.ln());
        (a + t * (b - a)).exp()
    }
}

/// RMSProp with the paper's step schedule (1e-3, then 1e-4 after 5000 iterations).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OptimConfig {
    pub learning_rate: f64,
    pub decay_step: u64,
    pub learning_rate_after: f64,
    /// Gradient norm clip; 0 disables. Guards the first steps from scratch.
    pub clip_grad_norm: f64,
    #[serde(default)]
    pub optimizer: Optimizer,
}

/// The optimiser of training (`optimizer`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Optimizer {
    /// The paper's (section 5.1).
    #[default]
    Rmsprop,
    Adam,
}

impl std::fmt::Display for Optimizer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Rmsprop => "rmsprop",
            Self::Adam => "adam",
        })
    }
}

impl std::str::FromStr for Optimizer {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        match s {
            "rmsprop" => Ok(Self::Rmsprop),
            "adam" => Ok(Self::Adam),
            other => Err(Error::Config(format!("unknown optimizer `{other}` (rmsprop or adam)"))),
        }
    }
}

impl Default for OptimConfig {
    fn default() -> Self {
        Self {
            learning_rate: 1e-3,
            decay_step: 5000,
            learning_rate_after: 1e-4,
            clip_grad_norm: 10.0,
            optimizer: Optimizer::default(),
        }
    }
}

impl OptimConfig {
    pub fn learning_rate_at(&self, step: u64) -> f64 {
        if step < self.decay_step {
            self.learning_rate
        } else {
            self.learning_rate_after
        }
    }
}

impl NetConfig {
    /// The paper's network: 18 layers of 64 channels at 1/2 resolution (GC-Net), D = 160,
    /// four stride-2 levels.
    pub fn paper() -> Self {
        Self {
            preset: "paper".into(),
            feature: FeatureConfig { conv_layers: 18, channels: 64, downsample: 2 },
            volume: VolumeConfig { mode: VolumeMode::Concat, max_disparity: 160 },
            regularizer: RegularizerConfig { channels: 32, down_levels: 4 },
            refinement: RefinementConfig::default(),
            stages: Vec::new(),
        }
    }

    /// A small network of the same structure for real time on 2 CPU cores.
    pub fn fast() -> Self {
        Self {
            preset: "fast".into(),
            feature: FeatureConfig { conv_layers: 9, channels: 16, downsample: 8 },
            volume: VolumeConfig { mode: VolumeMode::ConcatCorr, max_disparity: 128 },
            regularizer: RegularizerConfig { channels: 8, down_levels: 2 },
            refinement: RefinementConfig { channels: 16, dilations: vec![1, 2, 4, 8, 1], downsample: 1 },
            stages: Vec::new(),
        }
    }

    /// Coarse-to-fine for two CPU cores: 3D convolutions only on a 1/16 volume, then residual
    /// stages at 1/8, 1/4 and 1/2 from local cost volumes (2D convolutions), upsampled to the
    /// input. Its time and accuracy: BENCHMARKS.md.
    pub fn realtime() -> Self {
        let stage = |downsample, channels, dilations: &[i64]| StageConfig {
            downsample,
            channels,
            dilations: dilations.to_vec(),
            radius: 2,
        };
        Self {
            preset: "realtime".into(),
            feature: FeatureConfig { conv_layers: 8, channels: 16, downsample: 16 },
            volume: VolumeConfig { mode: VolumeMode::ConcatCorr, max_disparity: 128 },
            regularizer: RegularizerConfig { channels: 16, down_levels: 1 },
            refinement: RefinementConfig::default(),
            stages: vec![stage(8, 16, &[1, 2]), stage(4, 16, &[1, 2, 4]), stage(2, 8, &[1, 2, 1])],
        }
    }

    pub fn preset(name: &str) -> Result<Self> {
        match name {
            "paper" => Ok(Self::paper()),
            "fast" => Ok(Self::fast()),
            "realtime" => Ok(Self::realtime()),
            other => Err(Error::Config(format!("unknown preset `{other}` (expected `paper`, `fast` or `realtime`)"))),
        }
    }

    /// Checks the constraints the modules rely on.
    pub fn validate(&self) -> Result<()> {
        let f = &self.feature;
        if ![1, 2, 4, 8, 16].contains(&f.downsample) {
            return Err(Error::Config(format!("feature.downsample must be 1, 2, 4, 8 or 16, got {}", f.downsample)));
        }
        let down_convs = f.downsample.trailing_zeros() as usize;
        if f.conv_layers < down_convs + 1 {
            return Err(Error::Config(format!(
                "feature.conv_layers = {} is too few for downsample {} (needs at least {})",
                f.conv_layers,
                f.downsample,
                down_convs + 1
            )));
        }
        if f.channels < 1 || self.regularizer.channels < 1 {
            return Err(Error::Config("channel counts must be positive".into()));
        }
        if self.volume.max_disparity < f.downsample * 2 {
            return Err(Error::Config(format!(
                "volume.max_disparity {} is below twice the downsample factor {}",
                self.volume.max_disparity, f.downsample
            )));
        }
        let r = &self.refinement;
        if r.channels < 0 || (r.channels > 0 && ![1, 2].contains(&r.downsample)) {
            return Err(Error::Config(format!(
                "refinement needs channels >= 0 and downsample 1 or 2, got {} and {}",
                r.channels, r.downsample
            )));
        }
        if let Some(d) = r.dilations.iter().find(|&&d| d < 1) {
            return Err(Error::Config(format!("refinement dilations must be >= 1, got {d}")));
        }
        let mut coarser = f.downsample;
        for (i, st) in self.stages.iter().enumerate() {
            let finer = st.downsample >= 1 && st.downsample < coarser && (st.downsample as u64).is_power_of_two();
            if !finer || st.channels < 1 || st.radius < 0 || st.dilations.iter().any(|&d| d < 1) {
                return Err(Error::Config(format!(
                    "stage {i}: downsample must be a power of two below {coarser}, channels >= 1, radius >= 0 and \
                     dilations >= 1; got {st:?}"
                )));
            }
            coarser = st.downsample;
        }
        Ok(())
    }

    /// Channels of the volume fed to the regulariser.
    pub fn volume_channels(&self) -> i64 {
        2 * self.feature.channels + i64::from(self.volume.mode == VolumeMode::ConcatCorr)
    }

    /// Disparity levels of the volume at feature resolution.
    pub fn volume_disparities(&self) -> i64 {
        let d = self.volume.max_disparity / self.feature.downsample;
        let m = 1i64 << self.regularizer.down_levels;
        (d + m - 1) / m * m
    }

    /// The largest disparity the network can output, at input resolution.
    pub fn output_max_disparity(&self) -> f64 {
        ((self.volume_disparities() - 1) * self.feature.downsample) as f64
    }

    /// Inputs are padded to a multiple of this so that every level divides evenly.
    pub fn size_multiple(&self) -> i64 {
        self.feature.downsample << self.regularizer.down_levels
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smoothness_schedule_holds_then_ramps() {
        let l = LossConfig::default();
        assert_eq!(l.smoothness_weight(0), 0.001);
        assert_eq!(l.smoothness_weight(l.w_s_hold), 0.001);
        let mid = l.smoothness_weight(l.w_s_hold + l.w_s_ramp_steps / 2);
        assert!((mid - 0.01).abs() < 1e-9, "log-midpoint of 1e-3..1e-1 is 1e-2, got {mid}");
        assert!((l.smoothness_weight(u64::MAX / 2) - 0.1).abs() < 1e-12);
    }

    #[test]
    fn presets_validate() {
        for p in ["paper", "fast", "realtime"] {
            NetConfig::preset(p).unwrap().validate().unwrap();
        }
        assert!(NetConfig::preset("huge").is_err());
        let mut c = NetConfig::fast();
        c.feature.downsample = 3;
        assert!(c.validate().is_err());
    }
}
