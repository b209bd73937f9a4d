//! The ROS 2 package (`ros/`): its launch files, checked structurally, and a real `colcon build`
//! (colcon-ros-cargo + cargo-ament-build from PyPI, installed by scripts/env.sh) into a temporary
//! install tree.
//!
//! The colcon build reuses this repository's target directory (colcon's build folder of the package
//! is a link to it), so only the four local crates of `ros/`'s own workspace are compiled (about a
//! minute, once; later runs find them built).
//!
//!     cargo test --release -p sssmnet-node --test ros_package -- --test-threads=1

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use serde_yaml::Value;
use sssmnet_node::params::{declaration, ParamFile, ParamStore, ParamValue};

const PACKAGE: &str = "sssmnet";

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").canonicalize().expect("repository root")
}

/// The launch files shipped in `launch-configs/` (installed to share/sssmnet/launch-configs/).
fn launch_files() -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(repo_root().join("launch-configs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.to_string_lossy().ends_with(".launch.yaml"))
        .collect();
    files.sort();
    files
}

/// The `[[bin]]` names of the package's Cargo.toml: what cargo-ament-build installs in lib/sssmnet/.
fn package_executables() -> Vec<String> {
    let text = std::fs::read_to_string(repo_root().join("ros/Cargo.toml")).unwrap();
    let manifest: toml_like::Manifest = toml_like::parse(&text);
    assert_eq!(manifest.package_name, PACKAGE, "ros/Cargo.toml names the package `{PACKAGE}`");
    manifest.bins
}

/// Just enough of a Cargo.toml reader for `[package] name` and `[[bin]] name` (no toml crate here).
mod toml_like {
    pub struct Manifest {
        pub package_name: String,
        pub bins: Vec<String>,
    }

    pub fn parse(text: &str) -> Manifest {
        let (mut section, mut package_name, mut bins) = (String::new(), String::new(), Vec::new());
        for line in text.lines().map(str::trim).filter(|l| !l.starts_with('#')) {
            if line.starts_with('[') {
                section = line.to_string();
            } else if let Some(v) = line.strip_prefix("name = ") {
                let v = v.trim_matches('"').to_string();
                match section.as_str() {
                    "[package]" => package_name = v,
                    "[[bin]]" => bins.push(v),
                    _ => {}
                }
            }
        }
        Manifest { package_name, bins }
    }
}

/// A launch file's node entries with every substitution resolved: `$(var x)` from the file's
/// `arg` defaults, `$(find-pkg-share sssmnet)` as `share`.
struct LaunchNode {
    exec: String,
    args: String,
    param_files: Vec<PathBuf>,
    params: BTreeMap<String, Value>,
}

fn resolve(text: &str, vars: &BTreeMap<String, String>, share: &Path) -> String {
    let mut s = text.replace(&format!("$(find-pkg-share {PACKAGE})"), &share.display().to_string());
    for (k, v) in vars {
        s = s.replace(&format!("$(var {k})"), v);
    }
    assert!(!s.contains("$("), "unresolved substitution in `{text}`");
    s
}

fn launch_nodes(file: &Path, share: &Path) -> Vec<LaunchNode> {
    let doc: Value = serde_yaml::from_str(&std::fs::read_to_string(file).unwrap())
        .unwrap_or_else(|e| panic!("{}: not YAML: {e}", file.display()));
    let entries = doc["launch"].as_sequence().unwrap_or_else(|| panic!("{}: no `launch:` list", file.display()));
    let mut vars = BTreeMap::new();
    let mut nodes = Vec::new();
    for entry in entries {
        let map = entry.as_mapping().expect("a launch entry is a mapping");
        assert_eq!(map.len(), 1, "{}: one action per entry", file.display());
        let (action, body) = map.iter().next().unwrap();
        match action.as_str().unwrap() {
            "arg" => {
                let name = body["name"].as_str().expect("arg name").to_string();
                let default = body["default"].as_str().map(|d| resolve(d, &vars, share)).unwrap_or_default();
                vars.insert(name, default);
            }
            "node" => {
                assert_eq!(body["pkg"].as_str(), Some(PACKAGE), "{}: node pkg", file.display());
                let mut node = LaunchNode {
                    exec: body["exec"].as_str().expect("node exec").to_string(),
                    args: body["args"].as_str().unwrap_or("").to_string(),
                    param_files: Vec::new(),
                    params: BTreeMap::new(),
                };
                assert!(body["name"].as_str().is_some(), "{}: node name", file.display());
                resolve(body["namespace"].as_str().unwrap_or(""), &vars, share);
                for p in body["param"].as_sequence().map(Vec::as_slice).unwrap_or_default() {
                    if let Some(from) = p["from"].as_str() {
                        node.param_files.push(PathBuf::from(resolve(from, &vars, share)));
                    } else {
                        let name = p["name"].as_str().expect("param name or from").to_string();
                        node.params.insert(name, p["value"].clone());
                    }
                }
                nodes.push(node);
            }
            other => panic!("{}: unexpected launch action `{other}`", file.display()),
        }
    }
    nodes
}

/// Every node entry runs an executable of the package as `sssmnet node`, with parameter files that
/// exist under `share` and load into the node's parameters, and declared parameters only.
fn check_launch_files(share: &Path, executables: &[String]) -> Vec<(String, LaunchNode)> {
    let files = launch_files();
    assert!(files.len() >= 2, "launch-configs/ holds the live and the sim-time launch files: {files:?}");
    let mut all = Vec::new();
    for file in files {
        let name = file.file_name().unwrap().to_string_lossy().into_owned();
        let nodes = launch_nodes(&file, share);
        assert!(!nodes.is_empty(), "{name}: no node");
        for node in nodes {
            assert!(executables.contains(&node.exec), "{name}: exec `{}` is not one of {executables:?}", node.exec);
            assert_eq!(node.args.split_whitespace().next(), Some("node"), "{name}: runs `sssmnet node`");
            assert!(!node.param_files.is_empty(), "{name}: a parameter file");
            for f in &node.param_files {
                assert!(f.is_file(), "{name}: parameter file {} does not exist", f.display());
                let overrides = ParamFile::load(f).unwrap().overrides_for("/stereo/sssmnet");
                ParamStore::new().apply_overrides(&overrides).unwrap_or_else(|e| panic!("{name}: {e}"));
            }
            for (p, v) in &node.params {
                let d = declaration(p).unwrap_or_else(|| panic!("{name}: parameter {p} is not declared"));
                let Value::Bool(b) = v else { panic!("{name}: {p}: only boolean values are used here") };
                assert_eq!(d.param_type(), ParamValue::Bool(*b).param_type(), "{name}: {p}: type");
            }
            all.push((name.clone(), node));
        }
    }
    all
}

#[test]
fn launch_files_name_the_package_executable_and_existing_parameter_files() {
    // In the source tree, share/sssmnet/launch-configs/ is launch-configs/.
    let nodes = check_launch_files(&repo_root(), &package_executables());
    let sim: Vec<_> = nodes.iter().filter(|(_, n)| n.params.get("use_sim_time") == Some(&Value::Bool(true))).collect();
    assert_eq!(sim.len(), 1, "one launch file runs the node with use_sim_time: true");
    assert!(nodes.iter().any(|(_, n)| n.params.is_empty()), "one launch file runs the live node");
}

#[test]
fn package_xml_is_format_3_ament_cargo() {
    let xml = std::fs::read_to_string(repo_root().join("ros/package.xml")).unwrap();
    assert!(xml.contains(r#"<package format="3">"#), "format 3");
    assert!(xml.contains(&format!("<name>{PACKAGE}</name>")), "name");
    assert!(xml.contains("<build_type>ament_cargo</build_type>"), "build type");
}

#[test]
fn colcon_build_installs_executable_launch_and_parameter_files_and_ament_index() {
    let root = repo_root();
    let bin = root.join(".venv/bin");
    let colcon = bin.join("colcon");
    assert!(
        colcon.is_file() && bin.join("cargo-ament-build").is_file(),
        "colcon / cargo-ament-build missing from {}: run `source scripts/env.sh` (scripts/requirements-dev.txt)",
        bin.display()
    );
    let target_dir = Path::new(env!("CARGO_TARGET_TMPDIR")).parent().unwrap().to_path_buf();
    let ws = Path::new(env!("CARGO_TARGET_TMPDIR")).join("colcon-ws");
    if ws.exists() {
        std::fs::remove_dir_all(&ws).unwrap();
    }
    std::fs::create_dir_all(ws.join("build")).unwrap();
    // colcon's build folder of the package (cargo's --target-dir) is the repository's target dir.
    std::os::unix::fs::symlink(&target_dir, ws.join("build").join(PACKAGE)).unwrap();
    // The package's binary is uplifted to the same target/release/sssmnet as the repository's own
    // (the same program, built from ros/): put the repository's back afterwards.
    let _restore = RestoreFile::save(&target_dir.join("release/sssmnet"));
    let path = format!("{}:{}", bin.display(), std::env::var("PATH").unwrap_or_default());
    let out = Command::new(&colcon)
        .current_dir(&ws)
        .env("PATH", path)
        .args(["--log-base", "log", "build", "--base-paths"])
        .arg(root.join("ros"))
        .args(["--build-base", "build", "--install-base", "install", "--event-handlers", "console_direct-"])
        .args(["--cargo-args", "--release"])
        .output()
        .expect("running colcon");
    assert!(
        out.status.success(),
        "colcon build failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let prefix = ws.join("install").join(PACKAGE);
    let share = prefix.join("share").join(PACKAGE);
    let exe = prefix.join("lib").join(PACKAGE).join("sssmnet");
    let help = Command::new(&exe).arg("--help").output().unwrap_or_else(|e| panic!("{}: {e}", exe.display()));
    assert!(help.status.success(), "{} --help: {}", exe.display(), String::from_utf8_lossy(&help.stderr));
    assert!(String::from_utf8_lossy(&help.stdout).contains("replay"), "the installed program is sssmnet");
    let dump = Command::new(&exe).args(["node", "--dump-params"]).output().unwrap();
    let installed_defaults = std::fs::read_to_string(share.join("launch-configs/default.yaml")).unwrap_or_default();
    assert!(dump.status.success(), "sssmnet node --dump-params");
    assert_eq!(String::from_utf8_lossy(&dump.stdout), installed_defaults, "installed default.yaml = the program's");
    assert!(prefix.join("share/ament_index/resource_index/packages").join(PACKAGE).is_file(), "ament index");
    assert!(share.join("package.xml").is_file(), "share/sssmnet/package.xml");
    for f in ["default.yaml", "cpu_realtime.yaml", "gpu_paper.yaml"] {
        assert!(share.join("launch-configs").join(f).is_file(), "share/sssmnet/launch-configs/{f}");
    }
    for f in launch_files() {
        assert!(share.join("launch-configs").join(f.file_name().unwrap()).is_file(), "{} installed", f.display());
    }
    // The launch files resolve against the install tree, too.
    let executables: Vec<String> = std::fs::read_dir(prefix.join("lib").join(PACKAGE))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    check_launch_files(&prefix.join("share").join(PACKAGE), &executables);
}

/// Restores a file's bytes (and permissions) when dropped, even when the test fails.
struct RestoreFile {
    path: PathBuf,
    saved: Option<(Vec<u8>, std::fs::Permissions)>,
}

impl RestoreFile {
    fn save(path: &Path) -> Self {
        let saved = std::fs::read(path).ok().zip(std::fs::metadata(path).ok().map(|m| m.permissions()));
        RestoreFile { path: path.to_path_buf(), saved }
    }
}

impl Drop for RestoreFile {
    fn drop(&mut self) {
        if let Some((bytes, perms)) = &self.saved {
            // A new inode: the colcon build hard-linked its own binary at this path.
            let tmp = self.path.with_extension("restore");
            if std::fs::write(&tmp, bytes).is_ok() && std::fs::set_permissions(&tmp, perms.clone()).is_ok() {
                let _ = std::fs::rename(&tmp, &self.path);
            }
        }
    }
}
