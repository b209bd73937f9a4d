//! The parameter file at the defaults, generated from the declaration table
//! (`sssmnet node --dump-params`); `launch-configs/default.yaml` is its output, and a test keeps the
//! two equal.

use std::fmt::Write as _;

use super::range::range_text;
use super::{declarations, ParamValue};

const HEADER: &str = "\
# sssmnet node parameters at their defaults (ROS 2 --params-file layout). Generated from the
# declarations (node/src/params/declarations.rs): sssmnet node --dump-params > launch-configs/default.yaml
#   ros2 run ... sssmnet --ros-args --params-file launch-configs/default.yaml
# Read-only parameters (RO) are taken at start-up only; the others can be changed with
# `ros2 param set /stereo/sssmnet <name> <value>`.
/**:
  ros__parameters:
";

fn yaml_scalar(v: &ParamValue) -> String {
    match v {
        ParamValue::String(s) => serde_json::to_string(s).unwrap_or_default(),
        // Small values in exponent form, with a fraction so that YAML 1.1 readers see a float too.
        ParamValue::Double(d) if *d != 0.0 && d.abs() < 1e-3 => {
            let e = format!("{d:e}");
            match e.split_once('e') {
                Some((m, x)) if !m.contains('.') => format!("{m}.0e{x}"),
                _ => e,
            }
        }
        other => other.to_string(),
    }
}

/// Every declared parameter at its default, nested by name segment, with its description, range,
/// choices and read-only flag as comments.
pub fn defaults_yaml() -> String {
    let mut out = HEADER.to_string();
    let mut open: Vec<&str> = Vec::new();
    for d in declarations() {
        let segments: Vec<&str> = d.name.split('.').collect();
        let (leaf, groups) = segments.split_last().expect("a name has a segment");
        let common = open.iter().zip(groups).take_while(|(a, b)| a == b).count();
        open.truncate(common);
        for g in &groups[common..] {
            let _ = writeln!(out, "{}{g}:", "  ".repeat(2 + open.len()));
            open.push(g);
        }
        let indent = "  ".repeat(2 + open.len());
        let mut notes = Vec::new();
        if d.read_only {
            notes.push("RO".to_string());
        }
        if !d.choices.is_empty() {
            notes.push(d.choices.join(" | "));
        }
        let range = range_text(&d.range);
        if !range.is_empty() {
            notes.push(range);
        }
        let _ = writeln!(out, "{indent}# {}", d.description);
        let value = format!("{indent}{leaf}: {}", yaml_scalar(&d.default_value()));
        if notes.is_empty() {
            let _ = writeln!(out, "{value}");
        } else {
            let _ = writeln!(out, "{value}  # {}", notes.join("; "));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::{ParamFile, ParamStore};

    fn shipped() -> String {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../launch-configs/default.yaml");
        std::fs::read_to_string(path).unwrap()
    }

    #[test]
    fn shipped_default_yaml_is_generated_from_the_declarations() {
        assert!(
            shipped() == defaults_yaml(),
            "launch-configs/default.yaml differs from the declarations; regenerate it with \
             `sssmnet node --dump-params > launch-configs/default.yaml`"
        );
    }

    #[test]
    fn generated_file_reads_back_as_the_defaults() {
        let overrides = ParamFile::parse(&defaults_yaml()).unwrap().overrides_for("/stereo/sssmnet");
        let defaults = ParamStore::new();
        assert_eq!(overrides.len(), defaults.names().count());
        for (name, value) in overrides {
            assert_eq!(defaults.get(&name), Some(&value), "{name}");
        }
    }
}
