//! The parameter store: the node's values with their descriptors, validated with rclcpp's
//! `ParameterDescriptor` rules.

use std::collections::BTreeMap;

use super::declarations::declarations;
use super::range::{in_range, range_text};
use super::{Origin, ParamDescriptor, ParamError, ParamType, ParamValue, SetResult};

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
            descriptors.insert(d.name.to_string(), d.descriptor());
            values.insert(d.name.to_string(), d.default_value());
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
        check_value(name, &value)?;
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

/// Longest string value accepted, in bytes (a path or a choice; the node has no longer text).
pub const MAX_STRING_BYTES: usize = 4096;

/// The rules every value obeys whatever its declaration: doubles are finite (an infinite learning
/// rate or threshold is never meant), strings at most [`MAX_STRING_BYTES`].
fn check_value(name: &str, value: &ParamValue) -> Result<(), ParamError> {
    let refuse = |detail: String| Err(ParamError::Invalid { name: name.to_string(), detail });
    match value {
        ParamValue::Double(v) if !v.is_finite() => refuse(format!("{v} is not a finite number")),
        ParamValue::DoubleArray(vs) if vs.iter().any(|v| !v.is_finite()) => {
            refuse("the array holds a value that is not a finite number".to_string())
        }
        ParamValue::String(s) if s.len() > MAX_STRING_BYTES => {
            refuse(format!("the string is {} bytes, more than {MAX_STRING_BYTES}", s.len()))
        }
        ParamValue::StringArray(ss) if ss.iter().any(|s| s.len() > MAX_STRING_BYTES) => {
            refuse(format!("the array holds a string of more than {MAX_STRING_BYTES} bytes"))
        }
        _ => Ok(()),
    }
}

fn unreachable_type<T>(name: &str, want: ParamType) -> Result<T, ParamError> {
    // `typed` checked the type; kept as an error rather than a panic.
    Err(ParamError::WrongType { name: name.to_string(), expected: want, got: want })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::{ParamValue, SetResult};

    fn set(store: &mut ParamStore, name: &str, v: ParamValue) -> SetResult {
        store.validate_and_set(&[(name.to_string(), Some(v))]).remove(0)
    }

    /// A run-time change that must be refused; its reason.
    fn refusal(store: &mut ParamStore, name: &str, v: ParamValue) -> String {
        let r = set(store, name, v);
        assert!(!r.successful, "{name} accepted");
        r.reason
    }

    #[test]
    fn defaults_are_valid_and_typed() {
        let s = ParamStore::new();
        for name in s.names() {
            let v = s.get(name).unwrap();
            assert!(s.check(name, Some(v), Origin::Startup).is_ok(), "{name}");
        }
        assert!(s.get_bool("online_learning.enabled").unwrap());
        assert_eq!(
            s.get_f64("online_learning.learning_rate").unwrap(),
            crate::pipeline::settings::STREAM_LEARNING_RATE
        );
        assert_eq!(s.get_i64("queue_size").unwrap(), 5);
        assert_eq!(s.get_str("model.preset").unwrap(), "realtime");
        assert!(s.get_i64("model.preset").is_err());
        assert!(s.get_bool("nope").is_err());
    }

    #[test]
    fn unknown_name_refused() {
        let mut s = ParamStore::new();
        let reason = refusal(&mut s, "online_learning.speed", ParamValue::Bool(true));
        assert!(reason.contains("not declared"), "{reason}");
    }

    #[test]
    fn wrong_type_refused_at_runtime_int_for_double_only_at_startup() {
        let mut s = ParamStore::new();
        let reason = refusal(&mut s, "online_learning.learning_rate", ParamValue::Integer(0));
        assert!(reason.contains("is of type {double}, setting it to {integer}"), "{reason}");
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
        let reason = refusal(&mut s, "online_learning.learning_rate", ParamValue::Double(0.5));
        assert!(reason.contains("outside its range [0.0, 0.01]"), "{reason}");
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
    fn non_finite_and_huge_values_refused_everywhere() {
        let mut s = ParamStore::new();
        for name in ["confidence_threshold", "online_learning.learning_rate", "online_learning.rollback_factor"] {
            for v in [f64::INFINITY, f64::NEG_INFINITY, f64::NAN] {
                let reason = refusal(&mut s, name, ParamValue::Double(v));
                assert!(reason.contains("not a finite number"), "{name}={v}: {reason}");
                assert!(s.apply_overrides(&[(name.into(), ParamValue::Double(v))]).is_err(), "{name}={v}");
            }
        }
        // `.inf` in a parameter file or on the command line is YAML's infinity.
        let inf = ParamValue::parse_cli(".inf").unwrap();
        assert!(s.apply_overrides(&[("confidence_threshold".into(), inf)]).is_err());
        let long = "x".repeat(MAX_STRING_BYTES + 1);
        let reason = refusal(&mut s, "checkpoint.dir", ParamValue::String(long.clone()));
        assert!(reason.contains("more than 4096"), "{reason}");
        assert!(s.apply_overrides(&[("model.weights".into(), ParamValue::String(long))]).is_err());
        assert!(set(&mut s, "checkpoint.dir", ParamValue::String("y".repeat(MAX_STRING_BYTES))).successful);
    }

    #[test]
    fn choices_enforced() {
        let mut s = ParamStore::new();
        let e = s.apply_overrides(&[("model.preset".into(), ParamValue::String("huge".into()))]).unwrap_err();
        assert!(e.to_string().contains("must be one of [\"realtime\", \"fast\", \"paper\"]"), "{e}");
        s.apply_overrides(&[("device".into(), ParamValue::String("cuda".into()))]).unwrap();
        assert_eq!(s.get_str("device").unwrap(), "cuda");
    }

    #[test]
    fn read_only_after_start_and_at_runtime() {
        let mut s = ParamStore::new();
        // Before start, a run-time request is still refused for read-only parameters.
        let reason = refusal(&mut s, "queue_size", ParamValue::Integer(3));
        assert!(reason.contains("read-only"), "{reason}");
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
}
