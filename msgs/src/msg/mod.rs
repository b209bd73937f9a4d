//! The ROS 2 message types the node publishes, subscribes to and records, one module per ROS
//! package, plus [`RosMessage`], which ties each to its wire names, definition and CDR codec.
//!
//! Every struct lists its fields in `.msg` order and derives serde in that order too, so the
//! serde-based CDR serializer of RustDDS / ros2-client emits exactly the bytes
//! [`RosMessage::encode`] does: `Vec<T>` becomes a sequence (count first), `[f64; N]` a serde
//! tuple (no count), `String` a CDR string.

pub mod builtin_interfaces;
pub mod diagnostic_msgs;
pub(crate) mod octets;
pub mod rosgraph_msgs;
pub mod sensor_msgs;
pub mod std_msgs;
pub mod stereo_msgs;

use crate::cdr::{CdrCodec, CdrError, CdrReader, CdrWriter};

/// A ROS 2 message type: its names on the ROS graph and in DDS, its `ros2msg` definition, and its
/// CDR encoding with encapsulation header (what DDS samples and rosbag2 records hold).
pub trait RosMessage: CdrCodec {
    /// ROS type name, e.g. `sensor_msgs/msg/Image` (rosbag2 topic type, MCAP schema name).
    const TYPE_NAME: &'static str;
    /// DDS type name, e.g. `sensor_msgs::msg::dds_::Image_` (what rmw registers with DDS).
    const DDS_TYPE_NAME: &'static str;
    /// `RIHS01_…` type-description hash as Iron/Jazzy compute it (REP 2011), where known.
    /// Humble has no type hashes; rosbag2 there leaves the field empty.
    const TYPE_HASH: Option<&'static str> = None;

    /// Complete `ros2msg` definition (this type, then its dependencies), as `ros2 bag record`
    /// writes into the MCAP schema.
    fn definition() -> String;

    /// CDR_LE encapsulation header followed by the CDR body.
    fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        self.write_cdr(&mut w);
        w.into_bytes()
    }

    /// Decodes a CDR message (either endianness). Bytes after the last field are ignored: rmw
    /// implementations may pad the payload to a multiple of 4.
    fn decode(bytes: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(bytes)?;
        Self::read_cdr(&mut r)
    }
}
