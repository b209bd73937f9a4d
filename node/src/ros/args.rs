//! The ROS 2 command line (`--ros-args ... [--]`), as rcl parses it: remapping (`-r`), node name
//! and namespace (`-r __node:=`, `-r __ns:=`), parameters (`-p name:=value`, `--params-file`),
//! and name resolution of the node's topics (relative, `~/private`, absolute; remaps compared
//! after expansion, first match wins).

use std::path::PathBuf;

use crate::params::{parse_assignment, ParamError, ParamFile, ParamStore, ParamValue};

pub const DEFAULT_NODE_NAME: &str = "sssmnet";
pub const DEFAULT_NAMESPACE: &str = "/stereo";

#[derive(Debug, thiserror::Error)]
pub enum ArgsError {
    #[error("`{0}` needs a value")]
    MissingValue(String),
    #[error("unknown ROS argument `{0}` (after --ros-args)")]
    Unknown(String),
    #[error("invalid remapping rule `{0}`: expected from:=to")]
    BadRemap(String),
    #[error("invalid name `{name}`: {reason}")]
    BadName { name: String, reason: String },
    #[error(transparent)]
    Param(#[from] ParamError),
}

/// One `-r [node:]from:=to` rule.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Remap {
    pub node: Option<String>,
    pub from: String,
    pub to: String,
}

/// What `--ros-args` sections said, plus the arguments outside them.
#[derive(Debug, Clone, PartialEq)]
pub struct RosArgs {
    pub node_name: String,
    pub namespace: String,
    pub remaps: Vec<Remap>,
    /// `-p` assignments in command-line order (later wins).
    pub params: Vec<(String, ParamValue)>,
    pub params_files: Vec<PathBuf>,
    /// `--log-level` values as given (`debug` or `name:=debug`); the caller sets up logging.
    pub log_levels: Vec<String>,
    /// Arguments outside `--ros-args` sections, in order.
    pub other: Vec<String>,
}

impl Default for RosArgs {
    fn default() -> Self {
        RosArgs {
            node_name: DEFAULT_NODE_NAME.into(),
            namespace: DEFAULT_NAMESPACE.into(),
            remaps: Vec::new(),
            params: Vec::new(),
            params_files: Vec::new(),
            log_levels: Vec::new(),
            other: Vec::new(),
        }
    }
}

/// ROS flags that take no value and that we accept without effect (logging goes through `log`).
const IGNORED_FLAGS: &[&str] = &[
    "--enable-rosout-logs",
    "--disable-rosout-logs",
    "--enable-stdout-logs",
    "--disable-stdout-logs",
    "--enable-external-lib-logs",
    "--disable-external-lib-logs",
];

fn valid_token(tok: &str) -> bool {
    let mut chars = tok.chars();
    matches!(chars.next(), Some(c) if c.is_ascii_alphabetic() || c == '_')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
        && !tok.contains("__")
}

impl RosArgs {
    /// Parses a whole command line (without the program name).
    pub fn parse<I, S>(args: I) -> Result<RosArgs, ArgsError>
    where
        I: IntoIterator<Item = S>,
        S: Into<String>,
    {
        let mut out = RosArgs::default();
        let mut it = args.into_iter().map(Into::into);
        let mut in_ros = false;
        while let Some(arg) = it.next() {
            if !in_ros {
                if arg == "--ros-args" {
                    in_ros = true;
                } else {
                    out.other.push(arg);
                }
                continue;
            }
            let mut value = |flag: &str| it.next().ok_or_else(|| ArgsError::MissingValue(flag.into()));
            match arg.as_str() {
                "--" => in_ros = false,
                "--ros-args" => {}
                "-r" | "--remap" => {
                    let rule = value(&arg)?;
                    out.add_remap(&rule)?;
                }
                "-p" | "--param" => {
                    let a = value(&arg)?;
                    if !a.contains(":=") {
                        return Err(ParamError::Syntax {
                            what: format!("parameter assignment `{a}`"),
                            detail: "expected name:=value".into(),
                        }
                        .into());
                    }
                    out.params.push(parse_assignment(&a)?);
                }
                "--params-file" => out.params_files.push(PathBuf::from(value(&arg)?)),
                "--log-level" => out.log_levels.push(value(&arg)?),
                "--log-config-file" | "-e" | "--enclave" => {
                    let v = value(&arg)?;
                    log::warn!("ignoring ROS argument {arg} {v}: not supported by this node");
                }
                a if IGNORED_FLAGS.contains(&a) => {}
                other => return Err(ArgsError::Unknown(other.to_string())),
            }
        }
        Ok(out)
    }

    fn add_remap(&mut self, rule: &str) -> Result<(), ArgsError> {
        let (lhs, to) = rule.split_once(":=").ok_or_else(|| ArgsError::BadRemap(rule.into()))?;
        // `node:from` (node-specific) unless the colon is part of `:=`.
        let (node, from) = match lhs.split_once(':') {
            Some((n, f)) => (Some(n.to_string()), f),
            None => (None, lhs),
        };
        if from.is_empty() || to.is_empty() {
            return Err(ArgsError::BadRemap(rule.into()));
        }
        let applies = node.as_deref().is_none_or(|n| n == DEFAULT_NODE_NAME || n == self.node_name);
        match from {
            "__ns" if applies => {
                let ns = if to.starts_with('/') { to.to_string() } else { format!("/{to}") };
                let ns = if ns.len() > 1 { ns.trim_end_matches('/').to_string() } else { ns };
                if ns != "/" && !ns[1..].split('/').all(valid_token) {
                    return Err(ArgsError::BadName { name: ns, reason: "not a valid namespace".into() });
                }
                self.namespace = ns;
            }
            "__node" | "__name" if applies => {
                if !valid_token(to) {
                    return Err(ArgsError::BadName { name: to.into(), reason: "not a valid node name".into() });
                }
                self.node_name = to.to_string();
            }
            "__ns" | "__node" | "__name" => {}
            _ => self.remaps.push(Remap { node, from: from.to_string(), to: to.to_string() }),
        }
        Ok(())
    }

    /// `/ns/node`.
    pub fn fully_qualified_name(&self) -> String {
        if self.namespace == "/" {
            format!("/{}", self.node_name)
        } else {
            format!("{}/{}", self.namespace, self.node_name)
        }
    }

    /// Expands a topic/service name against this node (rcl_expand_topic_name): `~` is the node's
    /// fully qualified name, `{node}` / `{ns}` are substituted, relative names go under the
    /// namespace.
    pub fn expand(&self, name: &str) -> Result<String, ArgsError> {
        let fqn = self.fully_qualified_name();
        let ns = self.namespace.trim_end_matches('/');
        let name = name.replace("{node}", &self.node_name).replace("{ns}", ns).replace("{namespace}", ns);
        let expanded = if name == "~" {
            fqn
        } else if let Some(rest) = name.strip_prefix("~/") {
            format!("{fqn}/{rest}")
        } else if name.starts_with('/') {
            name
        } else {
            format!("{ns}/{name}")
        };
        let bad = |reason: &str| ArgsError::BadName { name: expanded.clone(), reason: reason.into() };
        if expanded.ends_with('/') || expanded.len() < 2 {
            return Err(bad("empty or ends with '/'"));
        }
        if !expanded[1..].split('/').all(valid_token) {
            return Err(bad("tokens must be [A-Za-z_][A-Za-z0-9_]* without '__'"));
        }
        Ok(expanded)
    }

    /// The absolute name the node uses for `name` after remapping.
    pub fn resolve(&self, name: &str) -> Result<String, ArgsError> {
        let expanded = self.expand(name)?;
        for r in &self.remaps {
            if r.node.as_deref().is_some_and(|n| n != self.node_name) {
                continue;
            }
            if self.expand(&r.from)? == expanded {
                return self.expand(&r.to);
            }
        }
        Ok(expanded)
    }

    /// Parameter values for this node at start-up: parameter files in order, then `-p`
    /// assignments (later wins), validated against the declarations. Does not start the store.
    pub fn apply_params(&self, store: &mut ParamStore) -> Result<(), ArgsError> {
        let fqn = self.fully_qualified_name();
        for path in &self.params_files {
            store.apply_overrides(&ParamFile::load(path)?.overrides_for(&fqn))?;
        }
        store.apply_overrides(&self.params)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(s: &str) -> RosArgs {
        RosArgs::parse(s.split_whitespace()).unwrap()
    }

    #[test]
    fn defaults_and_other_args() {
        let a = parse("run --foo");
        assert_eq!(a.fully_qualified_name(), "/stereo/sssmnet");
        assert_eq!(a.other, vec!["run", "--foo"]);
        let a = parse("run --ros-args -p queue_size:=3 -- --bar");
        assert_eq!(a.other, vec!["run", "--bar"]);
        assert_eq!(a.params, vec![("queue_size".to_string(), ParamValue::Integer(3))]);
    }

    #[test]
    fn node_name_and_namespace() {
        let a = parse("--ros-args -r __ns:=/x/y -r __node:=depth");
        assert_eq!(a.fully_qualified_name(), "/x/y/depth");
        let a = parse("--ros-args -r __ns:=/");
        assert_eq!(a.fully_qualified_name(), "/sssmnet");
        let a = parse("--ros-args -r other:__node:=z");
        assert_eq!(a.node_name, "sssmnet");
        assert!(RosArgs::parse(["--ros-args", "-r", "__node:=a-b"]).is_err());
        assert!(RosArgs::parse(["--ros-args", "-r", "__ns:=/a//b"]).is_err());
    }

    #[test]
    fn expansion() {
        let a = parse("--ros-args");
        assert_eq!(a.expand("left/image_rect").unwrap(), "/stereo/left/image_rect");
        assert_eq!(a.expand("/diagnostics").unwrap(), "/diagnostics");
        assert_eq!(a.expand("~/set_parameters").unwrap(), "/stereo/sssmnet/set_parameters");
        assert_eq!(a.expand("{node}/x").unwrap(), "/stereo/sssmnet/x");
        assert!(a.expand("bad name").is_err());
        assert!(a.expand("a/").is_err());
        let root = parse("--ros-args -r __ns:=/");
        assert_eq!(root.expand("disparity").unwrap(), "/disparity");
    }

    #[test]
    fn remapping() {
        let a = parse(
            "--ros-args -r left/image_rect:=/cam/left/image_raw \
             -r /stereo/disparity:=out -r other:depth:=/nope -r sssmnet:confidence:=conf",
        );
        assert_eq!(a.resolve("left/image_rect").unwrap(), "/cam/left/image_raw");
        assert_eq!(a.resolve("right/image_rect").unwrap(), "/stereo/right/image_rect");
        assert_eq!(a.resolve("disparity").unwrap(), "/stereo/out");
        assert_eq!(a.resolve("depth").unwrap(), "/stereo/depth");
        assert_eq!(a.resolve("confidence").unwrap(), "/stereo/conf");
        // The first matching rule wins.
        let a = parse("--ros-args -r depth:=/a -r depth:=/b");
        assert_eq!(a.resolve("depth").unwrap(), "/a");
        assert!(RosArgs::parse(["--ros-args", "-r", "nothing"]).is_err());
    }

    #[test]
    fn errors() {
        assert!(matches!(RosArgs::parse(["--ros-args", "-p"]), Err(ArgsError::MissingValue(_))));
        assert!(matches!(RosArgs::parse(["--ros-args", "--bogus"]), Err(ArgsError::Unknown(_))));
        assert!(RosArgs::parse(["--ros-args", "-p", "queue_size=3"]).is_err());
        assert!(RosArgs::parse(["--ros-args", "--disable-rosout-logs", "--log-level", "debug"]).is_ok());
    }

    #[test]
    fn params_files_then_cli() {
        let dir = std::env::temp_dir().join(format!("sssmnet-args-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("p.yaml");
        std::fs::write(&f, "/**:\n  ros__parameters:\n    queue_size: 7\n    publish_depth: false\n").unwrap();
        let a = RosArgs::parse([
            "--ros-args".to_string(),
            "--params-file".into(),
            f.display().to_string(),
            "-p".into(),
            "queue_size:=9".into(),
        ])
        .unwrap();
        let mut s = ParamStore::new();
        a.apply_params(&mut s).unwrap();
        assert_eq!(s.get_i64("queue_size").unwrap(), 9);
        assert!(!s.get_bool("publish_depth").unwrap());
        let bad = RosArgs::parse(["--ros-args", "-p", "queue_size:=0"]).unwrap();
        assert!(bad.apply_params(&mut ParamStore::new()).is_err());
        std::fs::remove_dir_all(&dir).ok();
    }
}
