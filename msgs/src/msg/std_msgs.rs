//! `std_msgs`: the stamped, framed header every sensor message starts with.

use serde::{Deserialize, Serialize};

use super::builtin_interfaces::Time;
use super::RosMessage;
use crate::cdr::{CdrCodec, CdrError, CdrReader, CdrWriter};
use crate::definitions;

/// `std_msgs/msg/Header`: acquisition time and the TF frame the data is expressed in.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

impl Header {
    pub fn new(stamp: Time, frame_id: impl Into<String>) -> Self {
        Self { stamp, frame_id: frame_id.into() }
    }
}

impl CdrCodec for Header {
    fn write_cdr(&self, w: &mut CdrWriter) {
        self.stamp.write_cdr(w);
        w.write_string(&self.frame_id);
    }

    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Self { stamp: Time::read_cdr(r)?, frame_id: r.read_string("Header.frame_id")? })
    }
}

impl RosMessage for Header {
    const TYPE_NAME: &'static str = "std_msgs/msg/Header";
    const DDS_TYPE_NAME: &'static str = "std_msgs::msg::dds_::Header_";
    const TYPE_HASH: Option<&'static str> =
        Some("RIHS01_f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01");

    fn definition() -> String {
        definitions::HEADER.full_text()
    }
}
