//! `diagnostic_msgs`: health reports for `/diagnostics`.

use serde::{Deserialize, Serialize};

use super::std_msgs::Header;
use super::RosMessage;
use crate::cdr::{CdrCodec, CdrError, CdrReader, CdrWriter};
use crate::definitions;

/// `diagnostic_msgs/msg/KeyValue`: one named measurement of a status.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct KeyValue {
    pub key: String,
    pub value: String,
}

impl KeyValue {
    pub fn new(key: impl Into<String>, value: impl Into<String>) -> Self {
        Self { key: key.into(), value: value.into() }
    }
}

/// Smallest CDR body of a [`KeyValue`] at any alignment: two empty strings (count + NUL each,
/// 3 bytes of padding between). Bounds sequence counts before allocation.
const KEY_VALUE_MIN_SIZE: usize = 13;
/// Smallest CDR body of a [`DiagnosticStatus`] at any alignment: level, three empty strings and
/// an empty `values`, with the least padding (start at offset 3 mod 4).
const DIAGNOSTIC_STATUS_MIN_SIZE: usize = 29;

impl CdrCodec for KeyValue {
    fn write_cdr(&self, w: &mut CdrWriter) {
        w.write_string(&self.key);
        w.write_string(&self.value);
    }

    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Self { key: r.read_string("KeyValue.key")?, value: r.read_string("KeyValue.value")? })
    }
}

impl RosMessage for KeyValue {
    const TYPE_NAME: &'static str = "diagnostic_msgs/msg/KeyValue";
    const DDS_TYPE_NAME: &'static str = "diagnostic_msgs::msg::dds_::KeyValue_";
    const TYPE_HASH: Option<&'static str> =
        Some("RIHS01_d68081eaa540288c5440753baecef0c4e16e81a5f78ad68902ded5100413bb42");

    fn definition() -> String {
        definitions::KEY_VALUE.full_text()
    }
}

/// `diagnostic_msgs/msg/DiagnosticStatus`: the state of one component.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct DiagnosticStatus {
    /// One of [`Self::OK`], [`Self::WARN`], [`Self::ERROR`], [`Self::STALE`].
    pub level: u8,
    /// Name of the test or component reporting.
    pub name: String,
    /// Human-readable summary of the status.
    pub message: String,
    /// Identifies the hardware the status is about (may be empty).
    pub hardware_id: String,
    pub values: Vec<KeyValue>,
}

impl DiagnosticStatus {
    pub const OK: u8 = 0;
    pub const WARN: u8 = 1;
    pub const ERROR: u8 = 2;
    pub const STALE: u8 = 3;
}

impl CdrCodec for DiagnosticStatus {
    fn write_cdr(&self, w: &mut CdrWriter) {
        w.write_u8(self.level);
        w.write_string(&self.name);
        w.write_string(&self.message);
        w.write_string(&self.hardware_id);
        w.write_seq(&self.values);
    }

    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Self {
            level: r.read_u8()?,
            name: r.read_string("DiagnosticStatus.name")?,
            message: r.read_string("DiagnosticStatus.message")?,
            hardware_id: r.read_string("DiagnosticStatus.hardware_id")?,
            values: r.read_seq("DiagnosticStatus.values", KEY_VALUE_MIN_SIZE)?,
        })
    }
}

impl RosMessage for DiagnosticStatus {
    const TYPE_NAME: &'static str = "diagnostic_msgs/msg/DiagnosticStatus";
    const DDS_TYPE_NAME: &'static str = "diagnostic_msgs::msg::dds_::DiagnosticStatus_";
    const TYPE_HASH: Option<&'static str> =
        Some("RIHS01_b0e3e692ea2d54a8af2f4ef1930e81556a2db55216b771f8a7d2724ed47bf0e4");

    fn definition() -> String {
        definitions::DIAGNOSTIC_STATUS.full_text()
    }
}

/// `diagnostic_msgs/msg/DiagnosticArray`: what `/diagnostics` carries.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct DiagnosticArray {
    pub header: Header,
    pub status: Vec<DiagnosticStatus>,
}

impl CdrCodec for DiagnosticArray {
    fn write_cdr(&self, w: &mut CdrWriter) {
        self.header.write_cdr(w);
        w.write_seq(&self.status);
    }

    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Self {
            header: Header::read_cdr(r)?,
            status: r.read_seq("DiagnosticArray.status", DIAGNOSTIC_STATUS_MIN_SIZE)?,
        })
    }
}

impl RosMessage for DiagnosticArray {
    const TYPE_NAME: &'static str = "diagnostic_msgs/msg/DiagnosticArray";
    const DDS_TYPE_NAME: &'static str = "diagnostic_msgs::msg::dds_::DiagnosticArray_";
    const TYPE_HASH: Option<&'static str> =
        Some("RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e");

    fn definition() -> String {
        definitions::DIAGNOSTIC_ARRAY.full_text()
    }
}
