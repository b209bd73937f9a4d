//! The sssmnet ROS 2 node: parameters, stereo synchronization, the frame pipeline shared by the
//! live node and the offline replay, and the DDS side.

// The command line lives in the library so that the ROS 2 package (`ros/`, colcon) builds the very
// same program; its modules name the library `sssmnet_node` as the binary once did.
extern crate self as sssmnet_node;

pub mod cli;
pub mod drops;
pub mod params;
pub mod pipeline;
pub mod replay;
pub mod ros;
pub mod sync;
