//! Offered QoS profiles as rosbag2 stores them.
//!
//! rosbag2 writes a topic's `offered_qos_profiles` in two forms: up to metadata version 8 a YAML
//! *string* with the rmw enums as integers, from version 9 a YAML *list* with the enums as
//! lower-case names (the MCAP channel metadata key of the same name always holds a string). The
//! parser accepts either form and either enum spelling, whatever version the file claims, since
//! tools disagree (rosbags writes v8 channel metadata with integers, rosbag2 with names).

use serde::Serialize;
use serde_yaml::Value;

/// Declares one rmw QoS policy enum with its integer code and rosbag2 name.
macro_rules! qos_policy {
    ($(#[$doc:meta])* $name:ident { $($variant:ident = $code:literal, $text:literal;)+ }) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum $name {
            $($variant,)+
        }

        impl $name {
            /// The rmw integer code (metadata version <= 8).
            pub fn code(self) -> i64 {
                match self {
                    $($name::$variant => $code,)+
                }
            }

            /// The name rosbag2 writes from metadata version 9 on.
            pub fn name(self) -> &'static str {
                match self {
                    $($name::$variant => $text,)+
                }
            }

            /// Like rosbag2 and rosbags, an out-of-range code reads as `Unknown`.
            pub fn from_code(code: i64) -> Self {
                match code {
                    $($code => $name::$variant,)+
                    _ => $name::Unknown,
                }
            }

            /// Case-insensitive; an unrecognised name reads as `Unknown`.
            pub fn from_name(text: &str) -> Self {
                let lower = text.to_ascii_lowercase();
                match lower.as_str() {
                    $($text => $name::$variant,)+
                    _ => $name::Unknown,
                }
            }

            fn from_yaml(value: Option<&Value>, field: &str) -> Result<Self, String> {
                match value {
                    None | Some(Value::Null) => Ok($name::SystemDefault),
                    Some(Value::Number(n)) => n
                        .as_i64()
                        .map(Self::from_code)
                        .ok_or_else(|| format!("{field}: {n} is not an integer")),
                    Some(Value::String(s)) => Ok(Self::from_name(s)),
                    Some(other) => Err(format!("{field}: expected a name or integer, got {other:?}")),
                }
            }
        }
    };
}

qos_policy! {
    /// `history` policy.
    History {
        SystemDefault = 0, "system_default";
        KeepLast = 1, "keep_last";
        KeepAll = 2, "keep_all";
        Unknown = 3, "unknown";
    }
}

qos_policy! {
    /// `reliability` policy.
    Reliability {
        SystemDefault = 0, "system_default";
        Reliable = 1, "reliable";
        BestEffort = 2, "best_effort";
        Unknown = 3, "unknown";
        BestAvailable = 4, "best_available";
    }
}

qos_policy! {
    /// `durability` policy.
    Durability {
        SystemDefault = 0, "system_default";
        TransientLocal = 1, "transient_local";
        Volatile = 2, "volatile";
        Unknown = 3, "unknown";
        BestAvailable = 4, "best_available";
    }
}

qos_policy! {
    /// `liveliness` policy (`ManualByNode` is deprecated in rmw but still appears in old bags).
    Liveliness {
        SystemDefault = 0, "system_default";
        Automatic = 1, "automatic";
        ManualByNode = 2, "manual_by_node";
        ManualByTopic = 3, "manual_by_topic";
        Unknown = 4, "unknown";
        BestAvailable = 5, "best_available";
    }
}

/// An `rmw_time_t`: seconds plus nanoseconds, both unsigned as in rmw.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize)]
pub struct QosDuration {
    pub sec: u64,
    pub nsec: u64,
}

impl QosDuration {
    /// `RMW_DURATION_UNSPECIFIED`: use the middleware default.
    pub const UNSPECIFIED: QosDuration = QosDuration { sec: 0, nsec: 0 };
    /// `RMW_DURATION_INFINITE` (`i64::MAX` nanoseconds), what `ros2 bag record` stores for
    /// "no deadline / lifespan / lease".
    pub const INFINITE: QosDuration = QosDuration { sec: 9_223_372_036, nsec: 854_775_807 };

    fn from_yaml(value: Option<&Value>, field: &str) -> Result<Self, String> {
        let map = match value {
            None | Some(Value::Null) => return Ok(QosDuration::UNSPECIFIED),
            Some(Value::Mapping(map)) => map,
            Some(other) => return Err(format!("{field}: expected {{sec, nsec}}, got {other:?}")),
        };
        let part = |key: &str| -> Result<u64, String> {
            match map.get(key) {
                None | Some(Value::Null) => Ok(0),
                Some(Value::Number(n)) => {
                    n.as_u64().ok_or_else(|| format!("{field}.{key}: {n} is not an unsigned integer"))
                }
                Some(other) => Err(format!("{field}.{key}: expected an integer, got {other:?}")),
            }
        };
        let parsed = QosDuration { sec: part("sec")?, nsec: part("nsec")? };
        // Foxy-era middlewares spelled "infinite" differently; rosbag2 maps these on read so
        // that a replayed publisher gets a valid profile, and so do we.
        let foxy_infinite =
            [QosDuration { sec: 0x7FFF_FFFF, nsec: 0xFFFF_FFFF }, QosDuration { sec: 0x7FFF_FFFF, nsec: 0x7FFF_FFFF }];
        Ok(if foxy_infinite.contains(&parsed) { QosDuration::INFINITE } else { parsed })
    }
}

/// One offered QoS profile of a topic, as `ros2 bag record` stores it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct QosProfile {
    pub history: History,
    pub depth: u64,
    pub reliability: Reliability,
    pub durability: Durability,
    pub deadline: QosDuration,
    pub lifespan: QosDuration,
    pub liveliness: Liveliness,
    pub liveliness_lease_duration: QosDuration,
    pub avoid_ros_namespace_conventions: bool,
}

impl Default for QosProfile {
    /// rclcpp's default publisher profile: keep last 10, reliable, volatile.
    fn default() -> Self {
        QosProfile::reliable(10)
    }
}

/// The v9 serialization of one profile; field order as rosbag2 writes it.
#[derive(Serialize)]
struct QosYaml {
    history: &'static str,
    depth: u64,
    reliability: &'static str,
    durability: &'static str,
    deadline: QosDuration,
    lifespan: QosDuration,
    liveliness: &'static str,
    liveliness_lease_duration: QosDuration,
    avoid_ros_namespace_conventions: bool,
}

impl QosProfile {
    /// rclcpp's `SensorDataQoS`: keep last 5, best effort, volatile. Durations are stored as
    /// infinite, which is what the recorder reports for a publisher that set none.
    pub fn sensor_data() -> Self {
        QosProfile {
            history: History::KeepLast,
            depth: 5,
            reliability: Reliability::BestEffort,
            durability: Durability::Volatile,
            deadline: QosDuration::INFINITE,
            lifespan: QosDuration::INFINITE,
            liveliness: Liveliness::Automatic,
            liveliness_lease_duration: QosDuration::INFINITE,
            avoid_ros_namespace_conventions: false,
        }
    }

    /// Keep last `depth`, reliable, volatile.
    pub fn reliable(depth: u64) -> Self {
        QosProfile { depth, reliability: Reliability::Reliable, ..QosProfile::sensor_data() }
    }

    /// Parses the string form (channel metadata, metadata.yaml <= v8). An empty string is an
    /// empty list, as rosbag2 and rosbags write it for topics without offers.
    pub fn parse_list(yaml: &str) -> Result<Vec<QosProfile>, String> {
        if yaml.trim().is_empty() {
            return Ok(Vec::new());
        }
        let value: Value = serde_yaml::from_str(yaml).map_err(|e| format!("offered_qos_profiles is not YAML: {e}"))?;
        Self::list_from_value(&value)
    }

    /// Parses either form: a list of profiles, or a string holding one (null is empty).
    pub(crate) fn list_from_value(value: &Value) -> Result<Vec<QosProfile>, String> {
        match value {
            Value::Null => Ok(Vec::new()),
            Value::String(text) => Self::parse_list(text),
            Value::Sequence(items) => items
                .iter()
                .enumerate()
                .map(|(i, item)| Self::from_value(item).map_err(|e| format!("offered_qos_profiles[{i}]: {e}")))
                .collect(),
            other => Err(format!("offered_qos_profiles: expected a list of profiles, got {other:?}")),
        }
    }

    fn from_value(value: &Value) -> Result<QosProfile, String> {
        let Value::Mapping(map) = value else {
            return Err(format!("expected a mapping, got {value:?}"));
        };
        let get = |key: &str| map.get(key);
        let depth = match get("depth") {
            None | Some(Value::Null) => 0,
            Some(Value::Number(n)) => n.as_u64().ok_or_else(|| format!("depth: {n} is not an unsigned integer"))?,
            Some(other) => return Err(format!("depth: expected an integer, got {other:?}")),
        };
        let avoid = match get("avoid_ros_namespace_conventions") {
            None | Some(Value::Null) => false,
            Some(Value::Bool(b)) => *b,
            Some(other) => return Err(format!("avoid_ros_namespace_conventions: expected a bool, got {other:?}")),
        };
        Ok(QosProfile {
            history: History::from_yaml(get("history"), "history")?,
            depth,
            reliability: Reliability::from_yaml(get("reliability"), "reliability")?,
            durability: Durability::from_yaml(get("durability"), "durability")?,
            deadline: QosDuration::from_yaml(get("deadline"), "deadline")?,
            lifespan: QosDuration::from_yaml(get("lifespan"), "lifespan")?,
            liveliness: Liveliness::from_yaml(get("liveliness"), "liveliness")?,
            liveliness_lease_duration: QosDuration::from_yaml(
                get("liveliness_lease_duration"),
                "liveliness_lease_duration",
            )?,
            avoid_ros_namespace_conventions: avoid,
        })
    }

    fn to_yaml_struct(self) -> QosYaml {
        QosYaml {
            history: self.history.name(),
            depth: self.depth,
            reliability: self.reliability.name(),
            durability: self.durability.name(),
            deadline: self.deadline,
            lifespan: self.lifespan,
            liveliness: self.liveliness.name(),
            liveliness_lease_duration: self.liveliness_lease_duration,
            avoid_ros_namespace_conventions: self.avoid_ros_namespace_conventions,
        }
    }

    /// The v9 list form, for metadata.yaml.
    pub(crate) fn list_to_value(profiles: &[QosProfile]) -> Value {
        Value::Sequence(
            profiles
                .iter()
                .map(|p| {
                    serde_yaml::to_value(p.to_yaml_struct())
                        .expect("a struct of strings, integers and bools always serializes")
                })
                .collect(),
        )
    }

    /// The v9 string form, for the MCAP channel metadata key `offered_qos_profiles`.
    pub fn list_to_yaml(profiles: &[QosProfile]) -> String {
        let text = serde_yaml::to_string(&Self::list_to_value(profiles)).expect("a YAML value always serializes");
        text.trim_end().to_string()
    }
}
