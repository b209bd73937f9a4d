//! `/diagnostics` and the parameter services of the real node loop against a Cyclone DDS peer
//! (`node/tests/py/health_peer.py`), in a private network namespace:
//! * the backend's drops after the synchronizer (pairs superseded in the hand-off) are in the
//!   node's `drops_superseded` (2 images a pair) and, at a high share, a WARN that says so;
//! * the backend's health (an ERROR here) sets the level and leads the message;
//! * set_parameters refuses +-inf, NaN and a 1 MB string, each with its reason.
//!
//! The backend is a harness: it echoes one pair in four and reports the other three superseded.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use sssmnet_msgs::diagnostic_msgs::{DiagnosticStatus, KeyValue};
use sssmnet_msgs::sensor_msgs::{CameraInfo, Image};
use sssmnet_msgs::stereo_msgs::DisparityImage;
use sssmnet_node::drops::{DropCounters, DropReason};
use sssmnet_node::params::ParamValue;
use sssmnet_node::ros::{run_node_until, FrameOutput, RosArgs, StereoBackend};
use sssmnet_node::sync::SyncedPair;

mod common;

use common::{random_domain, run_in_netns, run_peer};

const CHILD_ENV: &str = "SSSMNET_TEST_IN_NETNS";
const FRAMES: u64 = 40;

#[derive(Default)]
struct SupersedingBackend {
    submitted: AtomicU64,
    out: Mutex<Vec<FrameOutput>>,
    changes: Mutex<Vec<String>>,
}

impl StereoBackend for SupersedingBackend {
    fn submit(&self, pair: SyncedPair<Image, CameraInfo>) {
        if self.submitted.fetch_add(1, Ordering::SeqCst).is_multiple_of(4) {
            let (w, h) = (pair.left.width, pair.left.height);
            let image = Image::from_mono_f32(pair.left.header.clone(), w, h, &vec![1.0; (w * h) as usize]).unwrap();
            let disparity =
                DisparityImage { header: pair.left.header.clone(), image, f: 50.0, t: 0.1, ..Default::default() };
            self.out.lock().unwrap().push(FrameOutput { disparity, depth: None, confidence: None, points: None });
        }
    }
    fn try_next_output(&self) -> Option<FrameOutput> {
        self.out.lock().unwrap().pop()
    }
    fn on_parameter_changed(&self, name: &str, _value: &ParamValue) {
        self.changes.lock().unwrap().push(name.to_string());
    }
    fn diagnostics(&self) -> Vec<KeyValue> {
        vec![KeyValue::new("backend", "superseding")]
    }
    fn drops(&self) -> DropCounters {
        let n = self.submitted.load(Ordering::SeqCst);
        let mut d = DropCounters::default();
        d.add(DropReason::Superseded, n - n.div_ceil(4));
        d
    }
    fn health(&self) -> Vec<(u8, String)> {
        vec![(DiagnosticStatus::ERROR, "checkpoint failed: injected for the test".to_string())]
    }
}

#[test]
fn diagnostics_report_superseded_pairs_and_backend_health_and_bad_values_are_refused() {
    if std::env::var_os(CHILD_ENV).is_none() {
        run_in_netns("diagnostics_report_superseded_pairs_and_backend_health_and_bad_values_are_refused", CHILD_ENV);
        return;
    }
    let domain = random_domain();
    std::env::set_var("ROS_DOMAIN_ID", domain.to_string());
    std::env::set_var("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST");
    let backend = Arc::new(SupersedingBackend::default());
    let b: Arc<dyn StereoBackend> = backend.clone();
    let args = RosArgs::parse(["--ros-args", "-r", "__ns:=/stereo"]).unwrap();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let node = std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
        rt.block_on(run_node_until(args, b, async {
            let _ = stop_rx.await;
        }))
    });
    let (ok, stdout) =
        run_peer("health_peer.py", &["--domain".into(), domain.to_string(), "--frames".into(), FRAMES.to_string()]);
    stop_tx.send(()).ok();
    node.join().expect("node thread").expect("node ran cleanly");
    assert!(ok, "{stdout}");
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).expect("peer JSON");
    let status = &v["status"];
    assert!(status.is_object(), "no /diagnostics counting the pairs: {v}");
    let values = &status["values"];
    let submitted = backend.submitted.load(Ordering::SeqCst);
    let pairs: u64 = values["pairs_total"].as_str().unwrap().parse().unwrap();
    assert!(pairs >= FRAMES / 2 && pairs <= submitted, "{v}");
    let superseded: u64 = values["drops_superseded"].as_str().unwrap().parse().unwrap();
    assert!(superseded > 0 && superseded.is_multiple_of(2), "drops_superseded {superseded} (2 images a pair): {v}");
    assert!(superseded / 2 >= pairs / 2, "drops_superseded {superseded} for {pairs} pairs, 3 in 4 superseded: {v}");
    assert_eq!(status["level"], DiagnosticStatus::ERROR, "{v}");
    let message = status["message"].as_str().unwrap();
    assert!(message.starts_with("checkpoint failed: injected for the test"), "{message}");
    let refusals = v["refusals"].as_array().unwrap();
    assert_eq!(refusals.len(), 4, "{v}");
    for r in &refusals[..3] {
        assert!(r["successful"] == false && r["reason"].as_str().unwrap().contains("not a finite number"), "{r}");
    }
    assert!(refusals[3]["successful"] == false && refusals[3]["reason"].as_str().unwrap().contains("more than 4096"));
    assert!(backend.changes.lock().unwrap().is_empty(), "a refused value reached the backend");
}
