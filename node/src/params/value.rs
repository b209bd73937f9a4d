//! The parameter value type (rcl_interfaces/ParameterValue) and its YAML typing, shared by
//! parameter files and `-p name:=value` / `--set name=value` on the command line.

use std::fmt;

use serde_yaml::Value as Yaml;

use super::ParamError;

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

#[cfg(test)]
mod tests {
    use super::*;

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
}
