//! `sightline ros2 sim-camera`: a stand-in ROS 2 depth camera driver on rmw_zenoh keys, for
//! `sightline demo --ros2` and the system tests.
//!
//! It is the simulated edge camera with a ROS 2 driver's outputs: edge-camera's own
//! [`SimSource`] renders the scenario camera `--camera-id` exactly as `edge-camera --source
//! sim` does, from the sim node's world state and the bridge's joint state on Sightline's
//! native keys (subscribed by edge-camera's own `subscribe_inputs`, decoded into its
//! `Inputs`), at the camera's rate (the scenario's control rate). Each frame is published as
//! a driver would:
//!
//! - `sensor_msgs/CameraInfo` on `--info-topic` (the scenario camera's pinhole intrinsics,
//!   `plumb_bob` with zero distortion, `P = [K | 0]`);
//! - unless `--no-image`, a `mono8` `sensor_msgs/Image` on `--image-topic`: the intensity
//!   image the simulator's rendered marker detection makes of the same view (the target's
//!   AprilTag patterns drawn in, hidden by what is in front of them, lit, blurred and noisy
//!   as the scenario's `[detection.rendered]` says), registered to the depth image;
//! - `sensor_msgs/Image` `16UC1` (millimetres) on `--depth-topic`, last, so that a reader
//!   has the camera info and the image of the same instant when the depth arrives.
//!
//! All three carry `header.frame_id` `<camera-id>_optical_frame` and the capture time as
//! their stamp: the stamp of the world state rendered (the arm is rendered at that instant),
//! as the simulated edge camera stamps its frames. The node (`sightline_sim_camera_<id>`)
//! and its publishers are on the ROS graph. Frames the publisher cannot keep up with are
//! dropped (latest wins) and counted. Runs until SIGINT/SIGTERM, then prints its counters on
//! stdout.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::mpsc::{self, RecvTimeoutError};
use std::time::{Duration, Instant};

use anyhow::{Context, anyhow};
use clap::Args as ClapArgs;
use edge_camera::inputs::{Inputs, SharedInputs};
use edge_camera::settings::{MarkerMode, Settings, SourceKind};
use edge_camera::{FrameSource, SimSource};
use sightline_schemas::Keys;
use sightline_transport::process::{Throttle, shutdown_signal};
use sightline_transport::ros2::{Qos, Ros2Node, Ros2Settings, fully_qualified};
use sightline_transport::{ZenohArgs, now_ns};
use sightline_wire::ros2::depth::{camera_info_to_ros, depth_to_ros, grey_to_ros};
use sightline_wire::ros2::msg::{CameraInfo, Header, Image, Time};

use crate::exit::CliError;

#[derive(Debug, ClapArgs)]
pub struct Args {
    /// The scenario camera to be (wrist or external in the shipped scenario); also the first
    /// chunk of the default topics.
    #[arg(long, default_value = "wrist")]
    camera_id: String,
    /// The scenario file, the one the sim node runs (as edge-camera takes it) [default: the
    /// shipped scenarios/paper.toml].
    #[arg(long, value_name = "FILE")]
    scenario: Option<PathBuf>,
    /// ROS_DOMAIN_ID.
    #[arg(long, value_name = "N", default_value_t = 0)]
    ros_domain: u32,
    /// The 16UC1 depth image topic [default: /<camera-id>/depth/image_raw].
    #[arg(long, value_name = "TOPIC")]
    depth_topic: Option<String>,
    /// The CameraInfo topic [default: /<camera-id>/depth/camera_info].
    #[arg(long, value_name = "TOPIC")]
    info_topic: Option<String>,
    /// The mono8 image topic, for marker detection [default: /<camera-id>/color/image_raw].
    #[arg(long, value_name = "TOPIC")]
    image_topic: Option<String>,
    /// Publish no image (depth and camera info only).
    #[arg(long)]
    no_image: bool,
    /// Deployment prefix of Sightline's keys the world and joint states come on.
    #[arg(long, default_value = Keys::DEFAULT_PREFIX)]
    prefix: String,
    /// The robot whose joint state (<prefix>/robot/<id>/state) places the arm (and an
    /// eye-in-hand camera).
    #[arg(long, default_value = "iiwa")]
    robot_id: String,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

/// How often the same reason for publishing nothing is said again.
const SKIP_LOG_INTERVAL: Duration = Duration::from_secs(5);

/// One frame's messages, in publication order.
struct Frame {
    info: CameraInfo,
    image: Option<Image>,
    depth: Image,
}

/// The topics, fully qualified.
struct Topics {
    depth: String,
    info: String,
    image: Option<String>,
}

fn topics(args: &Args) -> Result<Topics, CliError> {
    let id = &args.camera_id;
    let resolve = |flag: &str, given: &Option<String>, default: String| {
        let topic = given.clone().unwrap_or(default);
        fully_qualified("/", &topic)
            .map_err(|e| CliError::usage(anyhow!("--{flag} {topic:?}: {e}")))
    };
    Ok(Topics {
        depth: resolve(
            "depth-topic",
            &args.depth_topic,
            format!("/{id}/depth/image_raw"),
        )?,
        info: resolve(
            "info-topic",
            &args.info_topic,
            format!("/{id}/depth/camera_info"),
        )?,
        image: if args.no_image {
            None
        } else {
            Some(resolve(
                "image-topic",
                &args.image_topic,
                format!("/{id}/color/image_raw"),
            )?)
        },
    })
}

/// The simulated edge camera's settings for this camera: the same scenario, robot and
/// prefix; rendered markers when an image is published (that detection makes the image),
/// none otherwise.
fn camera_settings(args: &Args) -> Settings {
    let mut s = Settings {
        camera_id: args.camera_id.clone(),
        prefix: args.prefix.clone(),
        ..Settings::default()
    };
    s.source.kind = SourceKind::Sim;
    if let Some(path) = &args.scenario {
        s.source.sim.scenario.clone_from(path);
    }
    s.source.sim.robot_id.clone_from(&args.robot_id);
    s.source.sim.markers = if args.no_image {
        MarkerMode::None
    } else {
        MarkerMode::Rendered
    };
    s
}

/// The ROS 2 node name: `sightline_sim_camera_<camera-id>`, other characters written `_`.
fn node_name(camera_id: &str) -> String {
    let id: String = camera_id
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    format!("sightline_sim_camera_{id}")
}

pub fn run(args: Args) -> Result<(), CliError> {
    let settings = camera_settings(&args);
    settings.validate().map_err(CliError::usage)?;
    let topics = topics(&args)?;
    let keys = settings.keys().map_err(CliError::usage)?;
    let file = edge_camera::scenario_file(&settings).map_err(CliError::usage)?;
    let source =
        SimSource::new(&file, std::path::Path::new("."), &settings).map_err(CliError::usage)?;
    // Bad Zenoh flags are bad input too: checked before anything starts.
    args.zenoh
        .to_config(&edge_camera::agent::default_endpoints())
        .map_err(CliError::usage)?;
    let runtime = sightline_transport::process::runtime()
        .context("starting the runtime")
        .map_err(CliError::failure)?;
    runtime.block_on(serve(&args, &settings, &keys, topics, source))
}

/// What the driver did.
#[derive(Debug, Default)]
struct Counters {
    published: u64,
    skipped: u64,
    /// Frames rendered while the previous one was still being published.
    dropped: u64,
    publish_errors: u64,
}

async fn serve(
    args: &Args,
    settings: &Settings,
    keys: &Keys,
    topics: Topics,
    source: SimSource,
) -> Result<(), CliError> {
    let shutdown = shutdown_signal();
    let failure = |e: &dyn std::fmt::Display| CliError::failure(anyhow!("{e}"));
    let session = args
        .zenoh
        .open(&edge_camera::agent::default_endpoints())
        .await
        .map_err(|e| failure(&e))?;
    let joint_names = source
        .joint_names()
        .map(<[String]>::to_vec)
        .unwrap_or_default();
    let inputs = Arc::new(SharedInputs::new(Inputs::new(joint_names)));
    let subscribers = edge_camera::agent::subscribe_inputs(&session, keys, settings, &inputs)
        .await
        .map_err(|e| failure(&e))?;
    let ros2 = Ros2Settings {
        domain: args.ros_domain,
        ..Ros2Settings::default()
    };
    let node = Ros2Node::new(&session, &ros2, &node_name(&args.camera_id))
        .await
        .map_err(|e| failure(&e))?;
    let info_pub = node
        .publisher::<CameraInfo>(&topics.info, Qos::SENSOR_DATA)
        .await
        .map_err(|e| failure(&e))?;
    let image_pub = match &topics.image {
        Some(topic) => Some(
            node.publisher::<Image>(topic, Qos::SENSOR_DATA)
                .await
                .map_err(|e| failure(&e))?,
        ),
        None => None,
    };
    let depth_pub = node
        .publisher::<Image>(&topics.depth, Qos::SENSOR_DATA)
        .await
        .map_err(|e| failure(&e))?;
    let d = source.description();
    let rate_hz = d.rate_hz;
    println!(
        "sim-camera ready: {} {}x{} at {rate_hz} Hz on ROS domain {}: depth {}, camera info {}, {}",
        args.camera_id,
        d.intrinsics.width,
        d.intrinsics.height,
        args.ros_domain,
        topics.depth,
        topics.info,
        topics
            .image
            .as_deref()
            .map_or("no image".to_owned(), |t| format!("image {t}"))
    );

    // Latest wins: one frame in flight, one waiting.
    let (frames_tx, mut frames_rx) = tokio::sync::mpsc::channel::<Frame>(1);
    let (stop_tx, stop_rx) = mpsc::channel::<()>();
    let camera_id = args.camera_id.clone();
    let render_inputs = Arc::clone(&inputs);
    let render = std::thread::Builder::new()
        .name(format!("sim-camera-{camera_id}"))
        .spawn(move || render_loop(source, &render_inputs, &camera_id, &frames_tx, &stop_rx))
        .context("starting the render thread")
        .map_err(CliError::failure)?;

    let mut published = 0u64;
    let mut publish_errors = 0u64;
    let mut errors_said = Throttle::new(SKIP_LOG_INTERVAL);
    let publish = async {
        while let Some(frame) = frames_rx.recv().await {
            let results = [
                info_pub.publish(&frame.info).await,
                match (&image_pub, &frame.image) {
                    (Some(p), Some(image)) => p.publish(image).await,
                    _ => Ok(()),
                },
                depth_pub.publish(&frame.depth).await,
            ];
            let mut ok = true;
            for e in results.into_iter().filter_map(Result::err) {
                ok = false;
                publish_errors += 1;
                if let Some(held) = errors_said.allow("publish", Instant::now()) {
                    eprintln!(
                        "sim-camera {}: {e} ({held} more errors since the last report)",
                        args.camera_id
                    );
                }
            }
            published += u64::from(ok);
        }
    };
    let signal = tokio::select! {
        () = publish => None,
        signal = shutdown => Some(signal),
    };
    if let Some(signal) = signal {
        eprintln!("sim-camera {}: {}: exiting", args.camera_id, signal.name());
    }
    // The render loop may already have ended (then nobody listens).
    let _ = stop_tx.send(());
    let rendered = tokio::task::spawn_blocking(move || render.join())
        .await
        .map_err(|e| failure(&e))?
        .map_err(|_| CliError::failure(anyhow!("the render thread panicked")))?;
    drop(subscribers);
    drop((info_pub, image_pub, depth_pub, node));
    if let Err(e) = session.close().await {
        eprintln!(
            "sim-camera {}: closing the zenoh session: {e}",
            args.camera_id
        );
    }
    let counters = Counters {
        published,
        publish_errors,
        ..rendered
    };
    println!(
        "counters {{\"published\":{},\"skipped\":{},\"dropped\":{},\"publish_errors\":{},\"inputs\":\"{}\"}}",
        counters.published,
        counters.skipped,
        counters.dropped,
        counters.publish_errors,
        inputs.lock().counters()
    );
    if signal.is_none() {
        return Err(CliError::failure(anyhow!(
            "sim-camera {}: the render loop stopped",
            args.camera_id
        )));
    }
    Ok(())
}

/// Renders at the camera's rate until told to stop, handing each frame's messages to the
/// publisher (a frame it has no room for is dropped and counted).
fn render_loop(
    mut source: SimSource,
    inputs: &SharedInputs,
    camera_id: &str,
    frames: &tokio::sync::mpsc::Sender<Frame>,
    stop: &mpsc::Receiver<()>,
) -> Counters {
    let description = source.description().clone();
    let period = Duration::from_secs_f64(1.0 / description.rate_hz);
    let frame_id = format!("{camera_id}_optical_frame");
    let mut counters = Counters::default();
    let mut skips = Throttle::new(SKIP_LOG_INTERVAL);
    let mut skipping = false;
    let mut next = Instant::now();
    loop {
        let now = Instant::now();
        let captured = source.capture(inputs, now_ns()).map(|capture| {
            let header = Header {
                stamp: Time::from_ns(capture.stamp_ns),
                frame_id: frame_id.clone(),
            };
            (depth_to_ros(capture.image, header.clone()), header)
        });
        match captured {
            Ok((depth, header)) => {
                if skipping {
                    eprintln!("sim-camera {camera_id}: publishing again");
                    skipping = false;
                    skips.reset();
                }
                // The scenario camera is an exact pinhole: plumb_bob, zero distortion.
                let info = camera_info_to_ros(&description.intrinsics, "", &[], header.clone());
                let image = source.intensity_image().map(|grey| {
                    grey_to_ros(grey.width(), grey.height(), grey.pixels().to_vec(), header)
                });
                let frame = Frame { info, image, depth };
                match frames.try_send(frame) {
                    Ok(()) => {}
                    Err(tokio::sync::mpsc::error::TrySendError::Full(_)) => counters.dropped += 1,
                    Err(tokio::sync::mpsc::error::TrySendError::Closed(_)) => break,
                }
            }
            Err(skip) => {
                counters.skipped += 1;
                skipping = true;
                if let Some(held) = skips.allow(skip.kind(), now) {
                    let more = if held > 0 {
                        format!(" ({held} more ticks since the last report)")
                    } else {
                        String::new()
                    };
                    eprintln!("sim-camera {camera_id}: publishing nothing: {skip}{more}");
                }
            }
        }
        next += period;
        let now = Instant::now();
        if next < now {
            // Behind: skip the missed ticks rather than bursting to catch up.
            next = now;
        }
        match stop.recv_timeout(next - now) {
            Err(RecvTimeoutError::Timeout) => {}
            Ok(()) | Err(RecvTimeoutError::Disconnected) => break,
        }
    }
    counters
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[derive(Debug, Parser)]
    struct Cli {
        #[command(flatten)]
        args: Args,
    }

    fn parse(flags: &[&str]) -> Args {
        Cli::try_parse_from(std::iter::once("sim-camera").chain(flags.iter().copied()))
            .unwrap()
            .args
    }

    #[test]
    fn the_topics_default_to_the_camera_id_and_bad_ones_are_usage_errors() {
        let t = topics(&parse(&["--camera-id", "external"])).unwrap();
        assert_eq!(t.depth, "/external/depth/image_raw");
        assert_eq!(t.info, "/external/depth/camera_info");
        assert_eq!(t.image.as_deref(), Some("/external/color/image_raw"));
        let t = topics(&parse(&["--no-image", "--depth-topic", "/cam/depth"])).unwrap();
        assert_eq!((t.depth.as_str(), t.image), ("/cam/depth", None));
        assert!(matches!(
            topics(&parse(&["--info-topic", "a b"])),
            Err(CliError::Usage(_))
        ));
        assert_eq!(node_name("cam-1"), "sightline_sim_camera_cam_1");
    }

    #[test]
    fn the_image_comes_from_the_rendered_detection_of_the_same_view() {
        let with = camera_settings(&parse(&[]));
        assert_eq!(with.source.sim.markers, MarkerMode::Rendered);
        let without = camera_settings(&parse(&["--no-image", "--robot-id", "arm2"]));
        assert_eq!(without.source.sim.markers, MarkerMode::None);
        assert_eq!(without.source.sim.robot_id, "arm2");
    }
}
