//! The running node: subscribes the four stereo inputs, feeds the synchronizer, hands pairs to
//! the backend, publishes its outputs, answers parameter services, publishes /parameter_events
//! and /diagnostics, and returns on SIGINT/SIGTERM (so the caller can checkpoint).
//!
//! One single-threaded async loop owns all state (no locks around the synchronizer or the
//! parameter store); the ros2-client spinner (graph discovery) runs on its own thread.

use std::collections::VecDeque;
use std::future::Future;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use futures::stream::{self, StreamExt};
use ros2_client::parameters::raw;
use ros2_client::{Context, MessageTypeName, Name, Node, NodeName, NodeOptions, QosProfile};
use rustdds::Topic;
use sssmnet_msgs::diagnostic_msgs::DiagnosticArray;
use sssmnet_msgs::rosgraph_msgs::Clock;
use sssmnet_msgs::sensor_msgs::{CameraInfo, CompressedImage, Image, PointCloud2};
use sssmnet_msgs::stereo_msgs::DisparityImage;

use super::args::RosArgs;
use super::backend::StereoBackend;
use super::diagnostics::Snapshot;
use super::param_services::ParamServices;
use super::participant::{participant, type_name};
use super::qos;
use super::ratelimit::LogLimiter;
use super::runtime::{Input, Runtime};
use crate::params::ParamStore;
use crate::pipeline::processor::FrameProcessor;
use crate::pipeline::settings::PipelineSettings;

/// Relative topic names (stereo_image_proc's), remappable with `-r`.
pub const LEFT_IMAGE: &str = "left/image_rect";
pub const RIGHT_IMAGE: &str = "right/image_rect";
pub const LEFT_INFO: &str = "left/camera_info";
pub const RIGHT_INFO: &str = "right/camera_info";
pub const DISPARITY: &str = "disparity";
pub const DEPTH: &str = "depth";
pub const CONFIDENCE: &str = "confidence";
pub const POINTS: &str = "points2";
pub const DIAGNOSTICS: &str = "/diagnostics";
pub const CLOCK: &str = "/clock";

const OUTPUT_POLL: Duration = Duration::from_millis(1);
const DIAGNOSTICS_PERIOD: Duration = Duration::from_secs(1);
const LOG_PERIOD: Duration = Duration::from_secs(5);

/// Runs the node until SIGINT or SIGTERM. Creates its own (single-threaded) tokio runtime, so
/// call it from synchronous code, not from inside an async runtime.
pub fn run_node(args: RosArgs, backend: Arc<dyn StereoBackend>) -> anyhow::Result<()> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot create the node's tokio runtime")?;
    rt.block_on(async {
        let shutdown = shutdown_signal()?;
        run_node_until(args, backend, shutdown).await
    })
}

/// Completes on the first SIGINT or SIGTERM.
pub fn shutdown_signal() -> anyhow::Result<impl Future<Output = ()>> {
    use tokio::signal::unix::{signal, SignalKind};
    let mut term = signal(SignalKind::terminate()).context("cannot install a SIGTERM handler")?;
    let mut int = signal(SignalKind::interrupt()).context("cannot install a SIGINT handler")?;
    Ok(async move {
        tokio::select! {
            _ = term.recv() => log::info!("SIGTERM: shutting down"),
            _ = int.recv() => log::info!("SIGINT: shutting down"),
        }
    })
}

/// Runs the node until `shutdown` completes (tests and embedding use this directly). Must be
/// polled on a tokio runtime with time enabled; the future is not `Send` (single-threaded loop).
pub async fn run_node_until(
    args: RosArgs,
    backend: Arc<dyn StereoBackend>,
    shutdown: impl Future<Output = ()>,
) -> anyhow::Result<()> {
    let mut store = ParamStore::new();
    args.apply_params(&mut store).context("invalid parameters")?;
    store.start();
    let fqn = args.fully_qualified_name();

    let dp = participant()?;
    let context = Context::from_domain_participant(dp.clone()).context("cannot create the ROS context")?;
    let node_name = NodeName::new(&args.namespace, &args.node_name)
        .map_err(|e| anyhow::anyhow!("invalid node name {fqn}: {e:?}"))?;
    let mut node = context
        .new_node(node_name, NodeOptions::new().enable_rosout(false).start_parameter_services(false))
        .map_err(|e| anyhow::anyhow!("cannot create node {fqn}: {e:?}"))?;
    let spinner = node.spinner().context("cannot create the node spinner")?;
    let spin_thread = std::thread::Builder::new()
        .name("ros2-spinner".into())
        .spawn(move || {
            if let Err(e) = futures::executor::block_on(spinner.spin()) {
                log::error!("ros2-client spinner stopped: {e:?}");
            }
        })
        .context("cannot start the spinner thread")?;

    let sub_qos = qos::subscription(&store)?;
    let pub_qos = qos::publisher(&store)?;
    let topic = |node: &mut Node, name: &str, ty: MessageTypeName, q: &QosProfile| -> anyhow::Result<Topic> {
        let resolved = args.resolve(name)?;
        let parsed = Name::parse(&resolved).map_err(|e| anyhow::anyhow!("topic name {resolved}: {e:?}"))?;
        node.create_topic(&parsed, ty, q).with_context(|| format!("cannot create topic {resolved}"))
    };
    // image_transport: the transport's topic is the resolved base name plus `/<transport>`.
    let compressed = PipelineSettings::from_params(&store)?.image_transport == "compressed";
    let compressed_topic = |node: &mut Node, name: &str| -> anyhow::Result<Topic> {
        let resolved = format!("{}/compressed", args.resolve(name)?);
        let parsed = Name::parse(&resolved).map_err(|e| anyhow::anyhow!("topic name {resolved}: {e:?}"))?;
        node.create_topic(&parsed, type_name::<CompressedImage>(), &sub_qos)
            .with_context(|| format!("cannot create topic {resolved}"))
    };
    let (mut raw_images, mut compressed_images) = (None, None);
    if compressed {
        let t_left = compressed_topic(&mut node, LEFT_IMAGE)?;
        let t_right = compressed_topic(&mut node, RIGHT_IMAGE)?;
        let left = node.create_subscription::<CompressedImage>(&t_left, Some(sub_qos.clone()))?;
        let right = node.create_subscription::<CompressedImage>(&t_right, Some(sub_qos.clone()))?;
        compressed_images = Some((left, right));
    } else {
        let t_left = topic(&mut node, LEFT_IMAGE, type_name::<Image>(), &sub_qos)?;
        let t_right = topic(&mut node, RIGHT_IMAGE, type_name::<Image>(), &sub_qos)?;
        let left = node.create_subscription::<Image>(&t_left, Some(sub_qos.clone()))?;
        let right = node.create_subscription::<Image>(&t_right, Some(sub_qos.clone()))?;
        raw_images = Some((left, right));
    }
    let t_left_info = topic(&mut node, LEFT_INFO, type_name::<CameraInfo>(), &sub_qos)?;
    let t_right_info = topic(&mut node, RIGHT_INFO, type_name::<CameraInfo>(), &sub_qos)?;
    let left_info = node.create_subscription::<CameraInfo>(&t_left_info, Some(sub_qos.clone()))?;
    let right_info = node.create_subscription::<CameraInfo>(&t_right_info, Some(sub_qos.clone()))?;

    let t_disparity = topic(&mut node, DISPARITY, type_name::<DisparityImage>(), &pub_qos)?;
    let t_depth = topic(&mut node, DEPTH, type_name::<Image>(), &pub_qos)?;
    let t_confidence = topic(&mut node, CONFIDENCE, type_name::<Image>(), &pub_qos)?;
    let t_points = topic(&mut node, POINTS, type_name::<PointCloud2>(), &pub_qos)?;
    let t_diagnostics = topic(&mut node, DIAGNOSTICS, type_name::<DiagnosticArray>(), &qos::events())?;
    let t_clock = topic(&mut node, CLOCK, type_name::<Clock>(), &qos::clock())?;
    let disparity = node.create_publisher::<DisparityImage>(&t_disparity, Some(pub_qos.clone()))?;
    let diagnostics_pub = node.create_publisher::<DiagnosticArray>(&t_diagnostics, None)?;
    let param_events = node.create_publisher::<raw::ParameterEvent>(&context.get_parameter_events_topic(), None)?;
    let services = ParamServices::new(&mut node, &dp, &fqn, &(&qos::services()).into())?;

    let settings = PipelineSettings::from_params(&store)?;
    let (policy, queue_size) = (settings.sync_policy(), settings.queue_size);
    let mut rt = Runtime {
        fqn: fqn.clone(),
        node_name: args.node_name.clone(),
        frames: FrameProcessor::new(policy, queue_size, true),
        backend,
        pub_qos,
        disparity,
        depth: None,
        confidence: None,
        publish_depth: false,
        publish_confidence: false,
        points: None,
        publish_points: false,
        t_depth,
        t_confidence,
        t_points,
        t_clock,
        diagnostics_pub,
        param_events,
        clock: None,
        outputs: 0,
        last_snapshot: Snapshot::default(),
        last_diag: Instant::now(),
        recent_stamps: VecDeque::new(),
        limit_input: LogLimiter::new(LOG_PERIOD),
        limit_output: LogLimiter::new(LOG_PERIOD),
        limit_service: LogLimiter::new(LOG_PERIOD),
        store,
    };
    rt.configure_outputs(&mut node)?;
    rt.configure_clock(&mut node)?;
    let suffix = if compressed { "/compressed" } else { "" };
    log::info!(
        "{fqn}: listening on {}{suffix}, {}{suffix}, {}, {} ({:?}); publishing {}",
        args.resolve(LEFT_IMAGE)?,
        args.resolve(RIGHT_IMAGE)?,
        args.resolve(LEFT_INFO)?,
        args.resolve(RIGHT_INFO)?,
        policy,
        args.resolve(DISPARITY)?,
    );

    let mut input_streams = vec![
        left_info.async_stream().map(Input::LeftInfo).boxed_local(),
        right_info.async_stream().map(Input::RightInfo).boxed_local(),
    ];
    if let Some((left, right)) = &raw_images {
        input_streams.push(left.async_stream().map(Input::LeftImage).boxed_local());
        input_streams.push(right.async_stream().map(Input::RightImage).boxed_local());
    }
    if let Some((left, right)) = &compressed_images {
        input_streams.push(left.async_stream().map(Input::LeftCompressed).boxed_local());
        input_streams.push(right.async_stream().map(Input::RightCompressed).boxed_local());
    }
    let mut inputs = stream::select_all(input_streams);
    let mut requests = stream::select_all(
        services
            .endpoints
            .iter()
            .enumerate()
            .map(|(i, ep)| ep.reader.as_async_stream().map(move |r| (i, r)).boxed_local()),
    );
    let mut output_tick = tokio::time::interval(OUTPUT_POLL);
    output_tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut diag_tick = tokio::time::interval(DIAGNOSTICS_PERIOD);
    diag_tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    tokio::pin!(shutdown);

    loop {
        tokio::select! {
            _ = &mut shutdown => break,
            Some(input) = inputs.next() => rt.on_input(input),
            Some((i, request)) = requests.next() => match request {
                Ok(sample) => match services.handle(i, sample, &mut rt.store) {
                    Ok(events) => rt.post_set(&mut node, events),
                    Err(e) => rt.limit_service.warn(|| format!("{fqn}: {e}")),
                },
                Err(e) => rt.limit_service.warn(|| format!("{fqn}: parameter service read error: {e:?}")),
            },
            _ = output_tick.tick() => {
                rt.publish_outputs();
                services.flush_replies();
            }
            _ = diag_tick.tick() => rt.publish_diagnostics(),
        }
    }

    rt.backend.stop();
    // Count what is still queued, so the final counters add up.
    rt.frames.flush();
    log::info!("{fqn}: stopped; drops: {:?}", rt.frames.drops());
    drop(rt);
    // Dropping the node stops its spinner (an explicit stop_spinner() first would make the drop's
    // own stop request fail, logged as an error at every shutdown).
    drop(node);
    if spin_thread.join().is_err() {
        log::warn!("{fqn}: spinner thread panicked");
    }
    Ok(())
}
