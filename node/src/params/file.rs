//! ROS 2 parameter files (`--params-file`, `replay --params`).

use std::path::Path;

use serde_yaml::Value as Yaml;

use super::{ParamError, ParamValue};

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
    use crate::params::ParamStore;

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
            ("default.yaml", "realtime", "auto"),
            ("cpu_realtime.yaml", "realtime", "cpu"),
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
