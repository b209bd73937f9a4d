//! The DDS side of the node (ros2-client / RustDDS): topics, QoS, parameter services,
//! diagnostics and the run loop.

pub mod args;
pub mod backend;
mod clock;
pub mod diagnostics;
pub mod node;
pub mod param_convert;
pub mod param_services;
mod participant;
pub mod qos;
pub mod ratelimit;
pub mod rpc;
mod runtime;

pub use args::RosArgs;
pub use backend::{FrameOutput, StereoBackend};
pub use node::{run_node, run_node_until, shutdown_signal};
