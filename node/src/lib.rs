//! The sssmnet ROS 2 node: parameters, stereo synchronization, the frame pipeline shared by the
//! live node and the offline replay, and the DDS side.

pub mod drops;
pub mod params;
pub mod pipeline;
pub mod replay;
pub mod ros;
pub mod sync;
