//! The node's DDS side against a real, independent DDS: the node runs in this process (RustDDS),
//! Cyclone DDS peers (PyPI `cyclonedds`, `node/tests/py/`) talk to it.
//! * `parameter_services_both_layouts`: list/get/get_types/describe/set/set_atomically in the
//!   rmw_cyclonedds layout and in the plain (rmw_fastrtps) layout, and /parameter_events.
//! * `parameter_services_in_discovery_info`: the services' request readers and reply writers are
//!   the node's in `ros_discovery_info`, where `ros2 node info` and `ros2 service list` look.
//! * `topics_sync_and_diagnostics`: images and camera_infos in, `disparity`/`depth` out stamped
//!   with the input stamps, drops by reason on /diagnostics.
//!
//! Isolation: each test re-executes itself inside a fresh network namespace (`unshare -rn`) whose
//! only interface is `lo` with MULTICAST switched on, so all traffic stays on loopback and nothing
//! else on the machine can interfere; a random ROS domain id is used on top. The backends here
//! are harnesses for the DDS layer (a recorder of parameter changes; an echo that turns each pair
//! into a blank output with the pair's stamp), not the product's pipeline.

use std::collections::VecDeque;
use std::process::Command;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use sssmnet_msgs::diagnostic_msgs::KeyValue;
use sssmnet_msgs::sensor_msgs::{CameraInfo, Image};
use sssmnet_msgs::std_msgs::Header;
use sssmnet_msgs::stereo_msgs::DisparityImage;
use sssmnet_node::params::ParamValue;
use sssmnet_node::pipeline::settings::DEFAULT_PRESET;
use sssmnet_node::ros::{run_node, run_node_until, FrameOutput, RosArgs, StereoBackend};
use sssmnet_node::sync::SyncedPair;

mod common;

use common::{random_domain, run_in_netns, run_peer};

const CHILD_ENV: &str = "SSSMNET_TEST_IN_NETNS";

#[derive(Default)]
struct RecordingBackend {
    changes: Mutex<Vec<(String, ParamValue)>>,
}

impl StereoBackend for RecordingBackend {
    fn submit(&self, _pair: SyncedPair<Image, CameraInfo>) {}
    fn try_next_output(&self) -> Option<FrameOutput> {
        None
    }
    fn on_parameter_changed(&self, name: &str, value: &ParamValue) {
        self.changes.lock().unwrap().push((name.to_string(), value.clone()));
    }
    fn diagnostics(&self) -> Vec<KeyValue> {
        Vec::new()
    }
}

/// Echoes each pair as a blank output carrying the pair's stamp.
#[derive(Default)]
struct EchoBackend {
    out: Mutex<VecDeque<FrameOutput>>,
}

impl StereoBackend for EchoBackend {
    fn submit(&self, pair: SyncedPair<Image, CameraInfo>) {
        let header = Header { stamp: pair.left.header.stamp, frame_id: pair.left_info.header.frame_id.clone() };
        let (w, h) = (pair.left.width, pair.left.height);
        let blank = vec![0.0f32; (w * h) as usize];
        let Ok(image) = Image::from_mono_f32(header.clone(), w, h, &blank) else { return };
        let disparity = DisparityImage {
            header,
            image: image.clone(),
            f: 50.0,
            t: 0.1,
            max_disparity: 64.0,
            delta_d: 1.0 / 16.0,
            ..Default::default()
        };
        self.out.lock().unwrap().push_back(FrameOutput {
            disparity,
            depth: Some(image.clone()),
            confidence: Some(image),
            points: None,
        });
    }
    fn try_next_output(&self) -> Option<FrameOutput> {
        self.out.lock().unwrap().pop_front()
    }
    fn on_parameter_changed(&self, _name: &str, _value: &ParamValue) {}
    fn diagnostics(&self) -> Vec<KeyValue> {
        vec![KeyValue::new("backend", "echo")]
    }
}

/// Starts the node on its own thread in a random domain, loopback only; returns the domain, a
/// stop handle and the thread.
fn start_node(
    backend: Arc<dyn StereoBackend>,
    ros_args: &[&str],
) -> (u16, tokio::sync::oneshot::Sender<()>, JoinHandle<anyhow::Result<()>>) {
    let domain = random_domain();
    // Set before the node (the only other reader of the environment) starts.
    std::env::set_var("ROS_DOMAIN_ID", domain.to_string());
    std::env::set_var("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST");
    let args = RosArgs::parse(ros_args.iter().copied()).unwrap();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let node = std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
        rt.block_on(run_node_until(args, backend, async {
            let _ = stop_rx.await;
        }))
    });
    (domain, stop_tx, node)
}

/// Runs a Python peer from node/tests/py with the loopback Cyclone configuration.
#[test]
fn parameter_services_both_layouts() {
    if std::env::var_os(CHILD_ENV).is_none() {
        run_in_netns("parameter_services_both_layouts", CHILD_ENV);
        return;
    }
    let backend = Arc::new(RecordingBackend::default());
    let (domain, stop, node) =
        start_node(backend.clone(), &["--ros-args", "-r", "__ns:=/stereo", "-p", "queue_size:=4"]);
    let mut outcomes = Vec::new();
    for (layout, value) in [("cyclone", 0.002), ("plain", 0.003)] {
        let args = [
            "--domain",
            &domain.to_string(),
            "--node",
            "/stereo/sssmnet",
            "--layout",
            layout,
            "--value",
            &value.to_string(),
            "--preset",
            DEFAULT_PRESET,
        ]
        .map(String::from);
        let (ok, stdout) = run_peer("param_client.py", &args);
        outcomes.push((layout, value, ok, stdout));
    }
    std::thread::sleep(Duration::from_millis(100));
    stop.send(()).ok();
    node.join().expect("node thread").expect("node ran cleanly");

    for (layout, _, ok, stdout) in &outcomes {
        assert!(ok, "{layout} layout: {stdout}");
    }
    let changes = backend.changes.lock().unwrap().clone();
    for (_, value, _, _) in &outcomes {
        assert!(
            changes.contains(&("online_learning.learning_rate".to_string(), ParamValue::Double(*value))),
            "post-set callback missing for learning_rate={value}: {changes:?}"
        );
    }
    // Refused and atomic-refused changes never reach the backend.
    assert!(changes.iter().all(|(n, _)| n == "online_learning.learning_rate"), "{changes:?}");
}

#[test]
fn parameter_services_in_discovery_info() {
    if std::env::var_os(CHILD_ENV).is_none() {
        run_in_netns("parameter_services_in_discovery_info", CHILD_ENV);
        return;
    }
    let (domain, stop, node) =
        start_node(Arc::new(RecordingBackend::default()), &["--ros-args", "-r", "__ns:=/stereo"]);
    let args = ["--domain", &domain.to_string(), "--node", "/stereo/sssmnet"].map(String::from);
    let (ok, stdout) = run_peer("discovery_info_peer.py", &args);
    stop.send(()).ok();
    node.join().expect("node thread").expect("node ran cleanly");
    assert!(ok, "{stdout}");
}

#[test]
fn topics_sync_and_diagnostics() {
    if std::env::var_os(CHILD_ENV).is_none() {
        run_in_netns("topics_sync_and_diagnostics", CHILD_ENV);
        return;
    }
    // The real entry point this time: run_node returns on SIGTERM (this process is alone in its
    // network namespace, so signalling itself is safe once the handler is installed).
    let domain = random_domain();
    std::env::set_var("ROS_DOMAIN_ID", domain.to_string());
    std::env::set_var("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST");
    let backend: Arc<dyn StereoBackend> = Arc::new(EchoBackend::default());
    let node = std::thread::spawn(move || run_node(RosArgs::parse(["--ros-args"]).unwrap(), backend));
    let (ok, stdout) =
        run_peer("stereo_peer.py", &["--domain".into(), domain.to_string(), "--frames".into(), "10".into()]);
    let kill = Command::new("kill").args(["-TERM", &std::process::id().to_string()]).status().expect("run kill");
    assert!(kill.success());
    node.join().expect("node thread").expect("run_node returned cleanly on SIGTERM");
    assert!(ok, "{stdout}");
}
