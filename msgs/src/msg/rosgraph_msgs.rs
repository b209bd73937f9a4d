//! `rosgraph_msgs`: the `/clock` message that drives ROS time under `use_sim_time`.

use serde::{Deserialize, Serialize};

use super::builtin_interfaces::Time;
use super::RosMessage;
use crate::cdr::{CdrCodec, CdrError, CdrReader, CdrWriter};
use crate::definitions;

/// `rosgraph_msgs/msg/Clock`: current simulated (or bag-replay) time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Clock {
    pub clock: Time,
}

impl CdrCodec for Clock {
    fn write_cdr(&self, w: &mut CdrWriter) {
        self.clock.write_cdr(w);
    }

    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Self { clock: Time::read_cdr(r)? })
    }
}

impl RosMessage for Clock {
    const TYPE_NAME: &'static str = "rosgraph_msgs/msg/Clock";
    const DDS_TYPE_NAME: &'static str = "rosgraph_msgs::msg::dds_::Clock_";
    const TYPE_HASH: Option<&'static str> =
        Some("RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564");

    fn definition() -> String {
        definitions::CLOCK.full_text()
    }
}
