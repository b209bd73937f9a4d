//! ROS 2 data for the sssmnet node: message types with their CDR encoding and `.msg` definitions,
//! image <-> pixel conversion, stereo camera geometry from CameraInfo, and rosbag2 MCAP reading and
//! writing. Knows nothing of torch.

pub mod bag;
pub mod cdr;
pub mod compressed;
pub mod definitions;
pub mod geometry;
pub mod image;
mod msg;

pub use msg::{builtin_interfaces, diagnostic_msgs, rosgraph_msgs, sensor_msgs, std_msgs, stereo_msgs, RosMessage};
