//! The frame pipeline shared by `replay` and `node`: decode and check a synchronized pair, run the
//! network, build the output messages, and learn online from a replay buffer.

pub mod budget;
pub mod checkpoints;
pub mod convert;
pub mod frame;
pub mod health;
pub mod live;
pub mod processor;
pub(crate) mod scene_weights;
pub mod settings;
pub mod thread_cpu;
pub(crate) mod trainer_thread;
