//! `builtin_interfaces`: the ROS 2 time stamp.

use serde::{Deserialize, Serialize};

use super::RosMessage;
use crate::cdr::{CdrCodec, CdrError, CdrReader, CdrWriter};
use crate::definitions;

const NANOS_PER_SEC: i64 = 1_000_000_000;

/// `builtin_interfaces/msg/Time`: seconds and nanoseconds since the epoch of the clock in use
/// (Unix epoch for system time, bag/sim start for `/clock`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    /// In `0..1_000_000_000` for a well-formed stamp.
    pub nanosec: u32,
}

impl Time {
    /// Splits a nanosecond count the way rclcpp does: `nanosec` is always in `0..1e9`, so
    /// `-1` ns is `{ sec: -1, nanosec: 999_999_999 }`. Counts beyond the `i32` seconds range
    /// (before 1901 or after 2038 on the Unix epoch) saturate to the nearest representable stamp.
    pub fn from_nanos(nanos: i64) -> Self {
        let sec = nanos.div_euclid(NANOS_PER_SEC);
        let nanosec = nanos.rem_euclid(NANOS_PER_SEC) as u32;
        match i32::try_from(sec) {
            Ok(sec) => Self { sec, nanosec },
            Err(_) if sec > 0 => Self { sec: i32::MAX, nanosec: 999_999_999 },
            Err(_) => Self { sec: i32::MIN, nanosec: 0 },
        }
    }

    /// Total nanoseconds. Cannot overflow: even `nanosec` beyond 1e9 from a malformed message
    /// stays far inside `i64`.
    pub fn as_nanos(&self) -> i64 {
        i64::from(self.sec) * NANOS_PER_SEC + i64::from(self.nanosec)
    }
}

impl CdrCodec for Time {
    fn write_cdr(&self, w: &mut CdrWriter) {
        w.write_i32(self.sec);
        w.write_u32(self.nanosec);
    }

    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Self { sec: r.read_i32()?, nanosec: r.read_u32()? })
    }
}

impl RosMessage for Time {
    const TYPE_NAME: &'static str = "builtin_interfaces/msg/Time";
    const DDS_TYPE_NAME: &'static str = "builtin_interfaces::msg::dds_::Time_";
    const TYPE_HASH: Option<&'static str> =
        Some("RIHS01_b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197");

    fn definition() -> String {
        definitions::TIME.full_text()
    }
}
