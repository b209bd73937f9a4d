//! The interface between the DDS side and the frame processing (`pipeline::live`): the node
//! hands over synchronized pairs and publishes whatever outputs the backend has ready.

/// Frame processing behind the node. Implementations must not block in any method: they are
/// called from the node's receive/publish loop.
pub trait StereoBackend: Send + Sync + 'static {
    /// Called on the receiving side for each synchronized pair; must not block.
    fn submit(
        &self,
        pair: crate::sync::SyncedPair<sssmnet_msgs::sensor_msgs::Image, sssmnet_msgs::sensor_msgs::CameraInfo>,
    );
    /// Next output ready to publish, if any (non-blocking).
    fn try_next_output(&self) -> Option<FrameOutput>;
    /// Called after a parameter change was accepted (post-set).
    fn on_parameter_changed(&self, name: &str, value: &crate::params::ParamValue);
    /// Key/values for /diagnostics (the node adds its own: input rate, drop counters).
    fn diagnostics(&self) -> Vec<sssmnet_msgs::diagnostic_msgs::KeyValue>;
    /// Pairs dropped after the synchronizer, by reason (superseded in the hand-off, not
    /// convertible); the node adds them to its `drops_*` counters (as 2 images each).
    fn drops(&self) -> crate::drops::DropCounters {
        crate::drops::DropCounters::default()
    }
    /// The node is stopping (SIGINT/SIGTERM): called once its loop has ended, so that the backend
    /// winds down while the DDS side closes; must not block.
    fn stop(&self) {}
    /// What is wrong now, each as a diagnostic level (WARN, ERROR) with a message saying what
    /// happened; empty when all is well. Called once per /diagnostics period.
    fn health(&self) -> Vec<(u8, String)> {
        Vec::new()
    }
}

/// One processed frame. Headers must carry the input pair's stamp (never "now"); the node
/// publishes `depth` / `confidence` only when present and enabled by `publish_depth` /
/// `publish_confidence`.
pub struct FrameOutput {
    pub disparity: sssmnet_msgs::stereo_msgs::DisparityImage,
    pub depth: Option<sssmnet_msgs::sensor_msgs::Image>,
    pub confidence: Option<sssmnet_msgs::sensor_msgs::Image>,
    /// Published on `points2` when present and `publish_point_cloud` is set.
    pub points: Option<sssmnet_msgs::sensor_msgs::PointCloud2>,
}
