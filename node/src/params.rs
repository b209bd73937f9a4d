//! The node's parameters: declarations (type, default, description, read-only, range) and a store
//! that validates changes with the rules of rclcpp's `ParameterDescriptor` handling. Pure: the
//! DDS parameter services (`ros::param_services`) and the offline replay (`--set`, `--params`)
//! both go through [`ParamStore`].
//!
//! Rules (rclcpp `node_parameters.cpp`):
//! * undeclared names are refused (no `allow_undeclared_parameters`);
//! * the type is static: setting another type is refused, with one exception — a YAML/CLI
//!   integer given at start-up (`--params-file`, `-p`, `--set`) for a double parameter is taken as
//!   that double (rclcpp would refuse `1` for a double, a common trap when writing parameter
//!   files). At run time (`ros2 param set`) no conversion is made, as in rclcpp;
//! * integer / floating-point ranges as in rclcpp (ends inclusive, `step` 0 = continuous, doubles
//!   compared with a 100-ulp tolerance);
//! * string parameters with a fixed set of choices refuse anything else;
//! * read-only parameters can be set only before [`ParamStore::start`] (from files / CLI).
//!
//! Validation ([`ParamStore::check`]) has no side effects (ANCHORS §5 "on-set"); callers react
//! to accepted changes afterwards ("post-set").

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use serde_yaml::Value as Yaml;

/// A parameter value (rcl_interfaces/ParameterValue without NOT_SET).
#[derive(Debug, Clone, PartialEq)]
pub enum ParamValue {
    Bool(bool),
    Integer(i64),
    Double(f64),
    String(String),
    ByteArray(Vec<u8>),
    BoolArray(Vec<bool>),
    IntegerArray(Vec<i64>),
    DoubleArray(Vec<f64>),
    StringArray(Vec<String>),
}

/// rcl_interfaces/ParameterType values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum ParamType {
    NotSet = 0,
    Bool = 1,
    Integer = 2,
    Double = 3,
    String = 4,
    ByteArray = 5,
    BoolArray = 6,
    IntegerArray = 7,
    DoubleArray = 8,
    StringArray = 9,
}

impl ParamType {
    /// rclcpp's names, used in refusal reasons.
    pub fn as_str(self) -> &'static str {
        match self {
            ParamType::NotSet => "not set",
            ParamType::Bool => "bool",
            ParamType::Integer => "integer",
            ParamType::Double => "double",
            ParamType::String => "string",
            ParamType::ByteArray => "byte_array",
            ParamType::BoolArray => "bool_array",
            ParamType::IntegerArray => "integer_array",
            ParamType::DoubleArray => "double_array",
            ParamType::StringArray => "string_array",
        }
    }
}

impl fmt::Display for ParamType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl ParamValue {
    pub fn param_type(&self) -> ParamType {
        match self {
            ParamValue::Bool(_) => ParamType::Bool,
            ParamValue::Integer(_) => ParamType::Integer,
            ParamValue::Double(_) => ParamType::Double,
            ParamValue::String(_) => ParamType::String,
            ParamValue::ByteArray(_) => ParamType::ByteArray,
            ParamValue::BoolArray(_) => ParamType::BoolArray,
            ParamValue::IntegerArray(_) => ParamType::IntegerArray,
            ParamValue::DoubleArray(_) => ParamType::DoubleArray,
            ParamValue::StringArray(_) => ParamType::StringArray,
        }
    }

    /// Parses a command-line value (`-p name:=VALUE`, `--set name=VALUE`) as YAML, like the ros2
    /// CLI and rcl do: `true`, `3`, `3.0`, `[1, 2]`, anything else is a string.
    pub fn parse_cli(text: &str) -> Result<ParamValue, ParamError> {
        let yaml: Yaml = serde_yaml::from_str(text)
            .map_err(|e| ParamError::Syntax { what: format!("value `{text}`"), detail: e.to_string() })?;
        match yaml {
            // An empty value (`name:=`) is the empty string, as in rcl.
            Yaml::Null if text.trim().is_empty() => Ok(ParamValue::String(String::new())),
            other => ParamValue::from_yaml(&other)
                .map_err(|detail| ParamError::Syntax { what: format!("value `{text}`"), detail }),
        }
    }

    /// Converts a YAML node to a value with rcl_yaml_param_parser's typing (which also takes the
    /// YAML 1.1 booleans `yes`/`no`/`on`/`off`).
    pub fn from_yaml(yaml: &Yaml) -> Result<ParamValue, String> {
        match yaml {
            Yaml::Bool(b) => Ok(ParamValue::Bool(*b)),
            Yaml::Number(n) => scalar_number(n),
            Yaml::String(s) => {
                Ok(yaml11_bool(s).map(ParamValue::Bool).unwrap_or_else(|| ParamValue::String(s.clone())))
            }
            Yaml::Sequence(items) => array_from_yaml(items),
            Yaml::Null => Err("a null value has no parameter type".into()),
            Yaml::Mapping(_) => Err("a mapping is not a parameter value".into()),
            Yaml::Tagged(t) => ParamValue::from_yaml(&t.value),
        }
    }
}

fn scalar_number(n: &serde_yaml::Number) -> Result<ParamValue, String> {
    if let Some(i) = n.as_i64() {
        Ok(ParamValue::Integer(i))
    } else if n.is_f64() {
        Ok(ParamValue::Double(n.as_f64().unwrap_or(f64::NAN)))
    } else {
        Err(format!("integer {n} does not fit in 64 bits"))
    }
}

fn yaml11_bool(s: &str) -> Option<bool> {
    match s {
        "yes" | "Yes" | "YES" | "on" | "On" | "ON" | "true" | "True" | "TRUE" => Some(true),
        "no" | "No" | "NO" | "off" | "Off" | "OFF" | "false" | "False" | "FALSE" => Some(false),
        _ => None,
    }
}

fn array_from_yaml(items: &[Yaml]) -> Result<ParamValue, String> {
    let scalars = items.iter().map(ParamValue::from_yaml).collect::<Result<Vec<_>, _>>()?;
    let Some(first) = scalars.first() else {
        return Err("an empty array has no parameter type".into());
    };
    let mismatch = |t: ParamType| format!("array elements must all be of one type; found {t}");
    match first.param_type() {
        ParamType::Bool => scalars
            .iter()
            .map(|v| match v {
                ParamValue::Bool(b) => Ok(*b),
                o => Err(mismatch(o.param_type())),
            })
            .collect::<Result<_, _>>()
            .map(ParamValue::BoolArray),
        // Like rcl, an array that mixes integers and doubles is a double array only if it starts
        // with a double; we accept integers anywhere in a double array for convenience.
        ParamType::Integer if scalars.iter().all(|v| matches!(v, ParamValue::Integer(_))) => {
            Ok(ParamValue::IntegerArray(
                scalars
                    .iter()
                    .filter_map(|v| match v {
                        ParamValue::Integer(i) => Some(*i),
                        _ => None,
                    })
                    .collect(),
            ))
        }
        ParamType::Integer | ParamType::Double => scalars
            .iter()
            .map(|v| match v {
                ParamValue::Double(d) => Ok(*d),
                ParamValue::Integer(i) => Ok(*i as f64),
                o => Err(mismatch(o.param_type())),
            })
            .collect::<Result<_, _>>()
            .map(ParamValue::DoubleArray),
        ParamType::String => scalars
            .iter()
            .map(|v| match v {
                ParamValue::String(s) => Ok(s.clone()),
                o => Err(mismatch(o.param_type())),
            })
            .collect::<Result<_, _>>()
            .map(ParamValue::StringArray),
        t => Err(format!("nested arrays are not parameter values ({t})")),
    }
}

impl fmt::Display for ParamValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fn list<T: fmt::Display>(f: &mut fmt::Formatter<'_>, v: &[T]) -> fmt::Result {
            f.write_str("[")?;
            for (i, x) in v.iter().enumerate() {
                if i > 0 {
                    f.write_str(", ")?;
                }
                write!(f, "{x}")?;
            }
            f.write_str("]")
        }
        match self {
            ParamValue::Bool(b) => write!(f, "{b}"),
            ParamValue::Integer(i) => write!(f, "{i}"),
            ParamValue::Double(d) => write!(f, "{d:?}"),
            ParamValue::String(s) => write!(f, "'{s}'"),
            ParamValue::ByteArray(v) => list(f, v),
            ParamValue::BoolArray(v) => list(f, v),
            ParamValue::IntegerArray(v) => list(f, v),
            ParamValue::DoubleArray(v) => list(f, v),
            ParamValue::StringArray(v) => list(f, v),
        }
    }
}

/// rcl_interfaces IntegerRange / FloatingPointRange (at most one, as in the .msg).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NumericRange {
    None,
    Integer { from: i64, to: i64, step: u64 },
    Floating { from: f64, to: f64, step: f64 },
}

/// rcl_interfaces/ParameterDescriptor, plus the fixed choices of a string parameter (published
/// in `additional_constraints`).
#[derive(Debug, Clone, PartialEq)]
pub struct ParamDescriptor {
    pub name: String,
    pub param_type: ParamType,
    pub description: String,
    pub additional_constraints: String,
    pub read_only: bool,
    pub range: NumericRange,
    pub choices: Vec<String>,
}

/// Reply for one parameter of a set request (rcl_interfaces/SetParametersResult).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SetResult {
    pub successful: bool,
    pub reason: String,
}

impl SetResult {
    pub fn ok() -> Self {
        SetResult { successful: true, reason: String::new() }
    }
    pub fn refused(reason: impl Into<String>) -> Self {
        SetResult { successful: false, reason: reason.into() }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    #[error("parameter '{0}' cannot be set because it was not declared")]
    Undeclared(String),
    #[error(
        "Wrong parameter type, parameter {{{name}}} is of type {{{expected}}}, setting it to \
         {{{got}}} is not allowed."
    )]
    WrongType { name: String, expected: ParamType, got: ParamType },
    #[error("parameter '{name}' is {value}, outside its range {range}")]
    OutOfRange { name: String, value: String, range: String },
    #[error("parameter '{name}' must be one of {choices:?}, got '{value}'")]
    NotAChoice { name: String, value: String, choices: Vec<String> },
    #[error("parameter '{0}' cannot be set because it is read-only")]
    ReadOnly(String),
    #[error("parameter '{0}' cannot be undeclared (set to not set): its type is static")]
    Undeclare(String),
    #[error("invalid {what}: {detail}")]
    Syntax { what: String, detail: String },
    #[error("cannot read parameter file {path}: {detail}")]
    File { path: String, detail: String },
}

/// Where a change comes from: start-up overrides may set read-only parameters and give an
/// integer for a double; run-time changes may not.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Origin {
    Startup,
    Runtime,
}

struct Decl {
    name: &'static str,
    default: ParamValue,
    description: &'static str,
    read_only: bool,
    range: NumericRange,
    choices: &'static [&'static str],
}

fn decl(name: &'static str, default: ParamValue, description: &'static str) -> Decl {
    Decl { name, default, description, read_only: false, range: NumericRange::None, choices: &[] }
}

impl Decl {
    fn read_only(mut self) -> Self {
        self.read_only = true;
        self
    }
    fn int_range(mut self, from: i64, to: i64) -> Self {
        self.range = NumericRange::Integer { from, to, step: 0 };
        self
    }
    fn float_range(mut self, from: f64, to: f64) -> Self {
        self.range = NumericRange::Floating { from, to, step: 0.0 };
        self
    }
    fn choices(mut self, choices: &'static [&'static str]) -> Self {
        self.choices = choices;
        self
    }
}

/// Every parameter the node declares.
fn declarations() -> Vec<Decl> {
    use ParamValue::{Bool, Double, Integer, String as Str};
    let s = |v: &str| Str(v.to_string());
    vec![
        decl("online_learning.enabled", Bool(true),
            "Keep adapting the network to the incoming images (self-supervised); false = inference only."),
        decl("online_learning.learning_rate", Double(1e-4),
            "Optimiser learning rate for online adaptation.").float_range(0.0, 1e-2),
        decl("online_learning.steps_per_swap", Integer(10),
            "Training steps between publishing updated weights to the inference model.").int_range(1, 10_000),
        decl("online_learning.replay_capacity", Integer(32),
            "Replay buffer size in frames.").int_range(1, 10_000),
        decl("online_learning.replay_capacity_mb", Integer(512),
            "Replay buffer memory bound in MiB (whichever of frames / MiB is reached first).").int_range(1, 1_048_576),
        decl("online_learning.smoothness_weight", Double(0.001),
            "Weight of the edge-aware disparity smoothness loss.").float_range(0.0, 1.0),
        decl("online_learning.hypothesis_weight", Double(1.0),
            "Weight of the hypothesis-level matching term added to the paper's loss (0 = the paper's loss alone); it keeps adaptation from collapsing on weakly textured scenes.").float_range(0.0, 10.0),
        decl("online_learning.max_depth_weight", Double(0.0),
            "Weight of the paper's maximum-depth heuristic (mean disparity in pixels) during online learning; 0 by default: it drags regions that are ambiguous along the epipolar line to zero disparity.").float_range(0.0, 0.01),
        decl("online_learning.batch_size", Integer(1),
            "Frames per training step (the newest frame plus replayed ones).").int_range(1, 16),
        decl("online_learning.novelty_gate", Bool(true),
            "Store a frame in the replay buffer only if its loss is unusual versus the running statistics."),
        decl("online_learning.rollback_factor", Double(3.0),
            "Restore the last good weights when the loss exceeds this multiple of its running mean.").float_range(1.0, 100.0),
        decl("model.preset", s("fast"), "Network preset.").read_only().choices(&["fast", "paper"]),
        decl("model.weights", s(""),
            "Path of the initial weights; empty = the weights shipped with the package.").read_only(),
        decl("model.refinement", Bool(true),
            "Run the full-resolution refinement at inference (more accurate; fast preset: about 2.5x the CPU time at 1242x375); false = the cost volume's estimate upsampled.").read_only(),
        decl("model.max_disparity", Integer(0),
            "Maximum disparity of the cost volume in pixels; 0 = the preset's value.").read_only().int_range(0, 1024),
        decl("device", s("auto"), "Compute device; auto = CUDA if available, else CPU.")
            .read_only().choices(&["auto", "cpu", "cuda"]),
        decl("approximate_sync", Bool(false),
            "Pair left/right images whose stamps differ (see approximate_sync_tolerance_seconds); false = equal stamps only.").read_only(),
        decl("approximate_sync_tolerance_seconds", Double(0.0),
            "With approximate_sync: maximum stamp difference; 0 = pair nearest stamps (like ApproximateTime).").read_only().float_range(0.0, 10.0),
        decl("queue_size", Integer(5),
            "Per-input synchronizer queue length.").read_only().int_range(1, 1000),
        decl("image_transport", s("raw"),
            "Image transport of the input images (stereo_image_proc compatible); only raw is supported.").read_only().choices(&["raw"]),
        decl("publish_depth", Bool(true), "Publish a REP-118 depth image (32FC1, metres) on `depth`."),
        decl("publish_confidence", Bool(false), "Publish a per-pixel confidence image (32FC1, [0,1]) on `confidence`."),
        decl("confidence_threshold", Double(0.0),
            "Set disparity to invalid where confidence is below this; 0 = dense output.").float_range(0.0, 1.0),
        decl("checkpoint.dir", s(""),
            "Directory for adapted-weight checkpoints; empty disables checkpointing."),
        decl("checkpoint.interval_s", Double(300.0),
            "Seconds between checkpoints; 0 = only at shutdown.").float_range(0.0, 86_400.0),
        decl("use_sim_time", Bool(false), "Use /clock as the node clock (bag replay with --clock)."),
        decl("qos.subscription.reliability", s("best_effort"),
            "Reliability of the image and camera_info subscriptions (SensorDataQoS default).")
            .read_only().choices(&["best_effort", "reliable"]),
        decl("qos.subscription.depth", Integer(5), "History depth of the subscriptions.").read_only().int_range(1, 1000),
        decl("qos.publisher.reliability", s("reliable"), "Reliability of the output publishers.")
            .read_only().choices(&["best_effort", "reliable"]),
        decl("qos.publisher.depth", Integer(1), "History depth of the output publishers.").read_only().int_range(1, 1000),
        decl("qos.publisher.durability", s("volatile"), "Durability of the output publishers.")
            .read_only().choices(&["volatile", "transient_local"]),
    ]
}

fn descriptor_of(d: &Decl) -> ParamDescriptor {
    let mut constraints = Vec::new();
    if !d.choices.is_empty() {
        constraints.push(format!("one of: {}", d.choices.join(", ")));
    }
    if d.read_only {
        constraints.push("read-only: set at start-up only (--params-file / -p)".to_string());
    }
    ParamDescriptor {
        name: d.name.to_string(),
        param_type: d.default.param_type(),
        description: d.description.to_string(),
        additional_constraints: constraints.join("; "),
        read_only: d.read_only,
        range: d.range,
        choices: d.choices.iter().map(|c| c.to_string()).collect(),
    }
}

/// rclcpp's `__are_doubles_equal` (ulp = 100).
fn doubles_equal(x: f64, y: f64) -> bool {
    (x - y).abs() <= f64::EPSILON * (x + y).abs() * 100.0
}

fn range_text(r: &NumericRange) -> String {
    match r {
        NumericRange::None => String::new(),
        NumericRange::Integer { from, to, step } if *step > 1 => format!("[{from}, {to}] step {step}"),
        NumericRange::Integer { from, to, .. } => format!("[{from}, {to}]"),
        NumericRange::Floating { from, to, step } if *step > 0.0 => format!("[{from:?}, {to:?}] step {step:?}"),
        NumericRange::Floating { from, to, .. } => format!("[{from:?}, {to:?}]"),
    }
}

fn in_range(range: &NumericRange, value: &ParamValue) -> bool {
    match (range, value) {
        (NumericRange::Integer { from, to, step }, ParamValue::Integer(v)) => {
            if v == from || v == to {
                return true;
            }
            if v < from || v > to {
                return false;
            }
            *step == 0 || (v - from).unsigned_abs() % step == 0
        }
        (NumericRange::Floating { from, to, step }, ParamValue::Double(v)) => {
            if doubles_equal(*v, *from) || doubles_equal(*v, *to) {
                return true;
            }
            if v.is_nan() || v < from || v > to {
                return false;
            }
            if *step == 0.0 {
                return true;
            }
            let k = ((v - from) / step).round();
            doubles_equal(*v, from + k * step)
        }
        _ => true,
    }
}

/// The node's parameter values with their descriptors.
#[derive(Debug, Clone)]
pub struct ParamStore {
    descriptors: BTreeMap<String, ParamDescriptor>,
    values: BTreeMap<String, ParamValue>,
    started: bool,
}

impl Default for ParamStore {
    fn default() -> Self {
        Self::new()
    }
}

impl ParamStore {
    /// All parameters at their defaults, not started.
    pub fn new() -> Self {
        let mut descriptors = BTreeMap::new();
        let mut values = BTreeMap::new();
        for d in declarations() {
            descriptors.insert(d.name.to_string(), descriptor_of(&d));
            values.insert(d.name.to_string(), d.default);
        }
        ParamStore { descriptors, values, started: false }
    }

    /// After this, read-only parameters refuse changes.
    pub fn start(&mut self) {
        self.started = true;
    }

    pub fn is_started(&self) -> bool {
        self.started
    }

    /// Declared names, sorted.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.descriptors.keys().map(String::as_str)
    }

    pub fn descriptor(&self, name: &str) -> Option<&ParamDescriptor> {
        self.descriptors.get(name)
    }

    pub fn get(&self, name: &str) -> Option<&ParamValue> {
        self.values.get(name)
    }

    pub fn get_bool(&self, name: &str) -> Result<bool, ParamError> {
        match self.typed(name, ParamType::Bool)? {
            ParamValue::Bool(b) => Ok(*b),
            _ => unreachable_type(name, ParamType::Bool),
        }
    }

    pub fn get_i64(&self, name: &str) -> Result<i64, ParamError> {
        match self.typed(name, ParamType::Integer)? {
            ParamValue::Integer(i) => Ok(*i),
            _ => unreachable_type(name, ParamType::Integer),
        }
    }

    pub fn get_f64(&self, name: &str) -> Result<f64, ParamError> {
        match self.typed(name, ParamType::Double)? {
            ParamValue::Double(d) => Ok(*d),
            _ => unreachable_type(name, ParamType::Double),
        }
    }

    pub fn get_str(&self, name: &str) -> Result<&str, ParamError> {
        match self.typed(name, ParamType::String)? {
            ParamValue::String(s) => Ok(s),
            _ => unreachable_type(name, ParamType::String),
        }
    }

    fn typed(&self, name: &str, want: ParamType) -> Result<&ParamValue, ParamError> {
        let v = self.values.get(name).ok_or_else(|| ParamError::Undeclared(name.to_string()))?;
        if v.param_type() != want {
            return Err(ParamError::WrongType { name: name.to_string(), expected: v.param_type(), got: want });
        }
        Ok(v)
    }

    /// On-set validation of one change, without side effects. Returns the value to store (an
    /// integer becomes a double only for [`Origin::Startup`]).
    pub fn check(&self, name: &str, value: Option<&ParamValue>, origin: Origin) -> Result<ParamValue, ParamError> {
        let d = self.descriptors.get(name).ok_or_else(|| ParamError::Undeclared(name.to_string()))?;
        let Some(value) = value else {
            return Err(ParamError::Undeclare(name.to_string()));
        };
        if d.read_only && (self.started || origin == Origin::Runtime) {
            return Err(ParamError::ReadOnly(name.to_string()));
        }
        let value = match (d.param_type, value) {
            (ParamType::Double, ParamValue::Integer(i)) if origin == Origin::Startup => ParamValue::Double(*i as f64),
            (t, v) if t != v.param_type() => {
                return Err(ParamError::WrongType { name: name.to_string(), expected: t, got: v.param_type() })
            }
            (_, v) => v.clone(),
        };
        if !in_range(&d.range, &value) {
            return Err(ParamError::OutOfRange {
                name: name.to_string(),
                value: value.to_string(),
                range: range_text(&d.range),
            });
        }
        if let ParamValue::String(s) = &value {
            if !d.choices.is_empty() && !d.choices.iter().any(|c| c == s) {
                return Err(ParamError::NotAChoice {
                    name: name.to_string(),
                    value: s.clone(),
                    choices: d.choices.clone(),
                });
            }
        }
        Ok(value)
    }

    /// rcl_interfaces/SetParameters: each change is validated and applied on its own. `None` is
    /// a request to undeclare (type NOT_SET), which is always refused.
    pub fn validate_and_set(&mut self, changes: &[(String, Option<ParamValue>)]) -> Vec<SetResult> {
        changes
            .iter()
            .map(|(name, value)| match self.check(name, value.as_ref(), Origin::Runtime) {
                Ok(v) => {
                    self.values.insert(name.clone(), v);
                    SetResult::ok()
                }
                Err(e) => SetResult::refused(e.to_string()),
            })
            .collect()
    }

    /// rcl_interfaces/SetParametersAtomically: all changes or none.
    pub fn set_atomically(&mut self, changes: &[(String, Option<ParamValue>)]) -> SetResult {
        let mut checked = Vec::with_capacity(changes.len());
        for (name, value) in changes {
            match self.check(name, value.as_ref(), Origin::Runtime) {
                Ok(v) => checked.push((name.clone(), v)),
                Err(e) => return SetResult::refused(e.to_string()),
            }
        }
        self.values.extend(checked);
        SetResult::ok()
    }

    /// Start-up overrides from parameter files and the command line, applied in order (later
    /// wins). Fails on the first bad one: a node must not start with a mistyped configuration.
    pub fn apply_overrides(&mut self, overrides: &[(String, ParamValue)]) -> Result<(), ParamError> {
        for (name, value) in overrides {
            let v = self.check(name, Some(value), Origin::Startup)?;
            self.values.insert(name.clone(), v);
        }
        Ok(())
    }

    /// rcl_interfaces/ListParameters with rclcpp's semantics: `depth` 0 is recursive; names are
    /// split at '.'. Returns (names, prefixes).
    pub fn list(&self, prefixes: &[String], depth: u64) -> (Vec<String>, Vec<String>) {
        let dots = |s: &str| s.matches('.').count() as u64;
        let recursive = prefixes.is_empty() && depth == 0;
        let mut names = Vec::new();
        let mut found_prefixes: Vec<String> = Vec::new();
        for name in self.descriptors.keys() {
            let all = prefixes.is_empty() && (recursive || dots(name) < depth);
            let matches = prefixes.iter().any(|p| {
                if name == p {
                    return true;
                }
                match name.strip_prefix(p.as_str()) {
                    Some(rest) if rest.starts_with('.') => depth == 0 || dots(rest) < depth,
                    _ => false,
                }
            });
            if all || matches {
                names.push(name.clone());
                if let Some((prefix, _)) = name.rsplit_once('.') {
                    if !found_prefixes.iter().any(|p| p == prefix) {
                        found_prefixes.push(prefix.to_string());
                    }
                }
            }
        }
        (names, found_prefixes)
    }
}

fn unreachable_type<T>(name: &str, want: ParamType) -> Result<T, ParamError> {
    // `typed` checked the type; kept as an error rather than a panic.
    Err(ParamError::WrongType { name: name.to_string(), expected: want, got: want })
}

/// Parses `name:=value` (ROS `-p`) or `name=value` (`--set`).
pub fn parse_assignment(arg: &str) -> Result<(String, ParamValue), ParamError> {
    let (name, value) = arg.split_once(":=").or_else(|| arg.split_once('=')).ok_or_else(|| ParamError::Syntax {
        what: format!("parameter assignment `{arg}`"),
        detail: "expected name:=value or name=value".into(),
    })?;
    let name = name.trim();
    if name.is_empty() {
        return Err(ParamError::Syntax { what: format!("parameter assignment `{arg}`"), detail: "empty name".into() });
    }
    Ok((name.to_string(), ParamValue::parse_cli(value)?))
}

/// A ROS 2 parameter file (`--params-file`): node-name keys, each with `ros__parameters`.
#[derive(Debug, Clone, Default)]
pub struct ParamFile {
    /// (node-name key as written, flattened parameters in file order)
    entries: Vec<(String, Vec<(String, ParamValue)>)>,
}

impl ParamFile {
    pub fn load(path: &Path) -> Result<ParamFile, ParamError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| ParamError::File { path: path.display().to_string(), detail: e.to_string() })?;
        ParamFile::parse(&text).map_err(|e| match e {
            ParamError::Syntax { what, detail } => {
                ParamError::File { path: path.display().to_string(), detail: format!("{what}: {detail}") }
            }
            other => other,
        })
    }

    pub fn parse(text: &str) -> Result<ParamFile, ParamError> {
        let syntax = |what: &str, detail: String| ParamError::Syntax { what: what.to_string(), detail };
        let root: Yaml = serde_yaml::from_str(text).map_err(|e| syntax("parameter file", e.to_string()))?;
        let Yaml::Mapping(nodes) = root else {
            return Err(syntax("parameter file", "the top level must map node names to `ros__parameters`".into()));
        };
        let mut entries = Vec::new();
        for (key, body) in nodes {
            let key =
                key.as_str().ok_or_else(|| syntax("parameter file", "node names must be strings".into()))?.to_string();
            let params = match &body {
                Yaml::Mapping(m) => m
                    .get("ros__parameters")
                    .ok_or_else(|| syntax(&format!("entry `{key}`"), "missing `ros__parameters`".into()))?,
                _ => return Err(syntax(&format!("entry `{key}`"), "expected a mapping with `ros__parameters`".into())),
            };
            let mut flat = Vec::new();
            flatten(params, "", &mut flat).map_err(|d| syntax(&format!("entry `{key}`"), d))?;
            entries.push((key, flat));
        }
        Ok(ParamFile { entries })
    }

    /// The parameters that apply to the node with fully qualified name `fqn` (`/ns/name`).
    /// Wildcard entries (`/**`, `/ns/*`) apply first, then exact ones, each in file order, so an
    /// exact entry wins (rclcpp's precedence). A key without a leading slash (`sssmnet:`) matches
    /// the node name in any namespace — rcl would match only the root namespace, which surprises
    /// users who add a namespace in their launch file.
    pub fn overrides_for(&self, fqn: &str) -> Vec<(String, ParamValue)> {
        let base = fqn.rsplit('/').next().unwrap_or(fqn);
        let mut wild = Vec::new();
        let mut exact = Vec::new();
        for (key, params) in &self.entries {
            if key.contains('*') {
                if glob_match(key, fqn) {
                    wild.extend(params.iter().cloned());
                }
            } else if key == fqn || (!key.starts_with('/') && key == base) {
                exact.extend(params.iter().cloned());
            }
        }
        wild.extend(exact);
        wild
    }
}

fn flatten(node: &Yaml, prefix: &str, out: &mut Vec<(String, ParamValue)>) -> Result<(), String> {
    let Yaml::Mapping(map) = node else {
        return Err("`ros__parameters` must be a mapping".into());
    };
    for (k, v) in map {
        let k = match k {
            Yaml::String(s) => s.clone(),
            Yaml::Number(n) => n.to_string(),
            Yaml::Bool(b) => b.to_string(),
            _ => return Err("parameter names must be strings".into()),
        };
        let name = if prefix.is_empty() { k } else { format!("{prefix}.{k}") };
        match v {
            Yaml::Mapping(_) => flatten(v, &name, out)?,
            _ => out.push((name.clone(), ParamValue::from_yaml(v).map_err(|e| format!("parameter `{name}`: {e}"))?)),
        }
    }
    Ok(())
}

/// rcl's node-name wildcards: `*` matches one name segment, `**` any number of segments.
fn glob_match(pattern: &str, fqn: &str) -> bool {
    fn rec(p: &[&str], n: &[&str]) -> bool {
        match (p.first(), n.first()) {
            (None, None) => true,
            (Some(&"**"), _) => rec(&p[1..], n) || (!n.is_empty() && rec(p, &n[1..])),
            (Some(&"*"), Some(_)) => rec(&p[1..], &n[1..]),
            (Some(a), Some(b)) if a == b => rec(&p[1..], &n[1..]),
            _ => false,
        }
    }
    let p: Vec<&str> = pattern.trim_start_matches('/').split('/').collect();
    let n: Vec<&str> = fqn.trim_start_matches('/').split('/').collect();
    rec(&p, &n)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn set(store: &mut ParamStore, name: &str, v: ParamValue) -> SetResult {
        store.validate_and_set(&[(name.to_string(), Some(v))]).remove(0)
    }

    #[test]
    fn defaults_are_valid_and_typed() {
        let s = ParamStore::new();
        for name in s.names() {
            let v = s.get(name).unwrap();
            assert!(s.check(name, Some(v), Origin::Startup).is_ok(), "{name}");
        }
        assert!(s.get_bool("online_learning.enabled").unwrap());
        assert_eq!(s.get_f64("online_learning.learning_rate").unwrap(), 1e-4);
        assert_eq!(s.get_i64("queue_size").unwrap(), 5);
        assert_eq!(s.get_str("model.preset").unwrap(), "fast");
        assert!(s.get_i64("model.preset").is_err());
        assert!(s.get_bool("nope").is_err());
    }

    #[test]
    fn unknown_name_refused() {
        let mut s = ParamStore::new();
        let r = set(&mut s, "online_learning.speed", ParamValue::Bool(true));
        assert!(!r.successful);
        assert!(r.reason.contains("not declared"), "{}", r.reason);
    }

    #[test]
    fn wrong_type_refused_at_runtime_int_for_double_only_at_startup() {
        let mut s = ParamStore::new();
        let r = set(&mut s, "online_learning.learning_rate", ParamValue::Integer(0));
        assert!(!r.successful);
        assert!(r.reason.contains("is of type {double}, setting it to {integer}"), "{}", r.reason);
        let r = set(&mut s, "online_learning.enabled", ParamValue::String("yes".into()));
        assert!(!r.successful);
        s.apply_overrides(&[("online_learning.learning_rate".into(), ParamValue::Integer(0))]).unwrap();
        assert_eq!(s.get("online_learning.learning_rate"), Some(&ParamValue::Double(0.0)));
        // A double for an integer is never converted.
        assert!(s.apply_overrides(&[("queue_size".into(), ParamValue::Double(5.0))]).is_err());
    }

    #[test]
    fn ranges_enforced() {
        let mut s = ParamStore::new();
        assert!(set(&mut s, "online_learning.learning_rate", ParamValue::Double(1e-2)).successful);
        let r = set(&mut s, "online_learning.learning_rate", ParamValue::Double(0.5));
        assert!(!r.successful);
        assert!(r.reason.contains("outside its range [0.0, 0.01]"), "{}", r.reason);
        assert!(!set(&mut s, "online_learning.learning_rate", ParamValue::Double(f64::NAN)).successful);
        assert!(!set(&mut s, "online_learning.batch_size", ParamValue::Integer(0)).successful);
        assert!(!set(&mut s, "online_learning.batch_size", ParamValue::Integer(17)).successful);
        assert!(set(&mut s, "online_learning.batch_size", ParamValue::Integer(16)).successful);
        assert!(!set(&mut s, "confidence_threshold", ParamValue::Double(-0.1)).successful);
        assert_eq!(s.get_i64("online_learning.batch_size").unwrap(), 16);
        // Ends compare with a tolerance, like rclcpp.
        assert!(set(&mut s, "confidence_threshold", ParamValue::Double(1.0 + 1e-16)).successful);
    }

    #[test]
    fn stepped_ranges() {
        let r = NumericRange::Integer { from: 0, to: 64, step: 16 };
        assert!(in_range(&r, &ParamValue::Integer(32)));
        assert!(!in_range(&r, &ParamValue::Integer(33)));
        let f = NumericRange::Floating { from: 0.0, to: 1.0, step: 0.1 };
        assert!(in_range(&f, &ParamValue::Double(0.3)));
        assert!(!in_range(&f, &ParamValue::Double(0.35)));
    }

    #[test]
    fn choices_enforced() {
        let mut s = ParamStore::new();
        let e = s.apply_overrides(&[("model.preset".into(), ParamValue::String("huge".into()))]).unwrap_err();
        assert!(e.to_string().contains("must be one of [\"fast\", \"paper\"]"), "{e}");
        s.apply_overrides(&[("device".into(), ParamValue::String("cuda".into()))]).unwrap();
        assert_eq!(s.get_str("device").unwrap(), "cuda");
    }

    #[test]
    fn read_only_after_start_and_at_runtime() {
        let mut s = ParamStore::new();
        // Before start, a run-time request is still refused for read-only parameters.
        let r = set(&mut s, "queue_size", ParamValue::Integer(3));
        assert!(!r.successful);
        assert!(r.reason.contains("read-only"), "{}", r.reason);
        s.apply_overrides(&[("queue_size".into(), ParamValue::Integer(3))]).unwrap();
        s.start();
        assert!(matches!(
            s.apply_overrides(&[("queue_size".into(), ParamValue::Integer(4))]),
            Err(ParamError::ReadOnly(_))
        ));
        assert_eq!(s.get_i64("queue_size").unwrap(), 3);
        // Dynamic ones still change.
        assert!(set(&mut s, "online_learning.enabled", ParamValue::Bool(false)).successful);
    }

    #[test]
    fn undeclare_refused() {
        let mut s = ParamStore::new();
        let r = s.validate_and_set(&[("publish_depth".into(), None)]).remove(0);
        assert!(!r.successful);
        assert!(r.reason.contains("cannot be undeclared"));
    }

    #[test]
    fn set_parameters_is_per_item_atomic_is_all_or_none() {
        let mut s = ParamStore::new();
        let changes = vec![
            ("publish_confidence".to_string(), Some(ParamValue::Bool(true))),
            ("confidence_threshold".to_string(), Some(ParamValue::Double(2.0))),
        ];
        let rs = s.validate_and_set(&changes);
        assert!(rs[0].successful && !rs[1].successful);
        assert!(s.get_bool("publish_confidence").unwrap());
        let mut s = ParamStore::new();
        let r = s.set_atomically(&changes);
        assert!(!r.successful);
        assert!(!s.get_bool("publish_confidence").unwrap());
    }

    #[test]
    fn list_parameters_semantics() {
        let s = ParamStore::new();
        let (all, prefixes) = s.list(&[], 0);
        assert_eq!(all.len(), s.names().count());
        assert!(prefixes.contains(&"online_learning".to_string()));
        assert!(prefixes.contains(&"qos.publisher".to_string()));
        // depth 1: names without a separator only
        let (top, _) = s.list(&[], 1);
        assert!(top.contains(&"device".to_string()));
        assert!(!top.iter().any(|n| n.contains('.')));
        // rclcpp counts the separators of the rest after the prefix, leading one included:
        // "qos" + ".publisher.depth" has 2, so it needs depth 3.
        let (q2, _) = s.list(&["qos".into()], 2);
        assert!(q2.is_empty(), "{q2:?}");
        let (q3, _) = s.list(&["qos".into()], 3);
        assert_eq!(q3.len(), 5);
        let (q0, _) = s.list(&["qos".into()], 0);
        assert_eq!(q0.len(), 5);
        let (exact, _) = s.list(&["device".into()], 1);
        assert_eq!(exact, vec!["device".to_string()]);
    }

    #[test]
    fn cli_values_are_yaml() {
        assert_eq!(ParamValue::parse_cli("true").unwrap(), ParamValue::Bool(true));
        assert_eq!(ParamValue::parse_cli("on").unwrap(), ParamValue::Bool(true));
        assert_eq!(ParamValue::parse_cli("3").unwrap(), ParamValue::Integer(3));
        assert_eq!(ParamValue::parse_cli("3.0").unwrap(), ParamValue::Double(3.0));
        assert_eq!(ParamValue::parse_cli("1e-4").unwrap(), ParamValue::Double(1e-4));
        assert_eq!(ParamValue::parse_cli("fast").unwrap(), ParamValue::String("fast".into()));
        assert_eq!(ParamValue::parse_cli("'3'").unwrap(), ParamValue::String("3".into()));
        assert_eq!(ParamValue::parse_cli("").unwrap(), ParamValue::String(String::new()));
        assert_eq!(ParamValue::parse_cli("[1, 2]").unwrap(), ParamValue::IntegerArray(vec![1, 2]));
        assert_eq!(ParamValue::parse_cli("[1.5, 2]").unwrap(), ParamValue::DoubleArray(vec![1.5, 2.0]));
        assert!(ParamValue::parse_cli("[1, a]").is_err());
        assert!(ParamValue::parse_cli("[]").is_err());
        assert!(ParamValue::parse_cli("{a: 1}").is_err());
        let (n, v) = parse_assignment("online_learning.enabled:=false").unwrap();
        assert_eq!((n.as_str(), v), ("online_learning.enabled", ParamValue::Bool(false)));
        let (n, v) = parse_assignment("checkpoint.dir=/tmp/a=b").unwrap();
        assert_eq!((n.as_str(), v), ("checkpoint.dir", ParamValue::String("/tmp/a=b".into())));
        assert!(parse_assignment("novalue").is_err());
        assert!(parse_assignment("=1").is_err());
    }

    const FILE: &str = r#"
/**:
  ros__parameters:
    queue_size: 7
    online_learning:
      learning_rate: 0
      enabled: true
/stereo/sssmnet:
  ros__parameters:
    queue_size: 9
/other/node:
  ros__parameters:
    queue_size: 11
sssmnet:
  ros__parameters:
    publish_confidence: true
/stereo/*:
  ros__parameters:
    device: cpu
"#;

    #[test]
    fn params_file_layout_and_precedence() {
        let f = ParamFile::parse(FILE).unwrap();
        let ov = f.overrides_for("/stereo/sssmnet");
        let mut s = ParamStore::new();
        s.apply_overrides(&ov).unwrap();
        assert_eq!(s.get_i64("queue_size").unwrap(), 9, "exact entry wins over /**");
        assert_eq!(s.get_f64("online_learning.learning_rate").unwrap(), 0.0);
        assert!(s.get_bool("publish_confidence").unwrap());
        assert_eq!(s.get_str("device").unwrap(), "cpu");
        // learning_rate 1 is out of range: applying the file fails as a whole.
        let mut s = ParamStore::new();
        let bad = ParamFile::parse("/**:\n  ros__parameters:\n    online_learning.learning_rate: 1\n")
            .unwrap()
            .overrides_for("/stereo/sssmnet");
        assert!(matches!(s.apply_overrides(&bad), Err(ParamError::OutOfRange { .. })));
        let other = f.overrides_for("/x/y");
        assert_eq!(other.len(), 3); // only /** applies
    }

    #[test]
    fn params_file_errors() {
        assert!(ParamFile::parse("- a\n- b\n").is_err());
        assert!(ParamFile::parse("/**:\n  params:\n    a: 1\n").is_err());
        assert!(ParamFile::parse("/**:\n  ros__parameters:\n    a: ~\n").is_err());
        let mut s = ParamStore::new();
        let ov = ParamFile::parse("/**:\n  ros__parameters:\n    nope: 1\n").unwrap().overrides_for("/n");
        assert!(matches!(s.apply_overrides(&ov), Err(ParamError::Undeclared(_))));
        let e = ParamFile::load(Path::new("/nonexistent/x.yaml")).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/x.yaml"));
    }

    #[test]
    fn wildcards() {
        assert!(glob_match("/**", "/a/b/c"));
        assert!(glob_match("/**", "/c"));
        assert!(glob_match("/a/*", "/a/b"));
        assert!(!glob_match("/a/*", "/a/b/c"));
        assert!(glob_match("/**/c", "/a/b/c"));
        assert!(!glob_match("/x/**", "/a/b"));
    }

    fn launch_config(name: &str) -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../launch-configs").join(name)
    }

    #[test]
    fn launch_configs_load() {
        for (file, preset, device) in [
            ("default.yaml", "fast", "auto"),
            ("cpu_realtime.yaml", "fast", "cpu"),
            ("gpu_paper.yaml", "paper", "cuda"),
        ] {
            let f = ParamFile::load(&launch_config(file)).unwrap();
            let ov = f.overrides_for("/stereo/sssmnet");
            assert!(!ov.is_empty(), "{file}");
            let mut s = ParamStore::new();
            s.apply_overrides(&ov).unwrap_or_else(|e| panic!("{file}: {e}"));
            assert_eq!(s.get_str("model.preset").unwrap(), preset, "{file}");
            assert_eq!(s.get_str("device").unwrap(), device, "{file}");
        }
    }
}
