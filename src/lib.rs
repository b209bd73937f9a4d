//! The SsSMnet learning core: the network of Zhong, Dai and Li, "Self-Supervised Learning for
//! Stereo Matching with Self-Improving Ability" (section 3), its self-supervised loss, training and
//! evaluation. Knows nothing of ROS.

pub mod anchor;
pub mod checkpoint;
pub mod components;
pub mod config;
pub mod cost_volume;
pub mod dataset;
pub mod dilated;
pub mod error;
pub mod features;
pub mod guidance;
pub mod image_io;
pub mod losses;
pub mod matcher;
pub mod metrics;
pub mod model;
pub mod modular;
pub mod online;
pub mod optimizer;
pub mod plane_fill;
pub mod profile;
pub mod proxy;
pub mod refinement;
pub mod regularizer;
pub mod replay_buffer;
pub mod scene_checkpoint;
pub mod scene_memory;
pub mod soft_argmin;
pub mod stage;
pub mod trainer;
pub mod unary_kernel;
pub mod validation;
pub mod visibility;
pub mod warp;
pub mod weight_average;

pub use config::{LossConfig, NetConfig, OptimConfig};
pub use error::{Error, Result};
pub use model::{Model, Prediction, SsSMnet};
pub use trainer::Trainer;
