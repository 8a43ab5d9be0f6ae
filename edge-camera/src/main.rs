//! The `edge-camera` binary: a thin shell over the library. Settings come from the
//! embedded defaults, then `--settings FILE`, then the flags. Exit status: 0 after a clean
//! stop (a signal, or a recording played to its end), 1 when the run failed, 2 on bad
//! settings or input.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use edge_camera::settings::{AtEnd, Settings, SourceKind};
use sightline_perception::DepthCodec;
use sightline_transport::ZenohArgs;
use tracing::info;

/// One Sightline edge camera: renders, plays back or takes from a ROS 2 driver its depth
/// frames, encodes them and publishes DepthFrame and MarkerDetections over Zenoh, answers
/// CameraInfo queries.
#[derive(Debug, Parser)]
#[command(name = "edge-camera", version, about)]
struct Args {
    /// Sightline settings (TOML) over the documented defaults (`--print-settings` shows
    /// them; the shipped edge-camera/config/*.toml are examples).
    #[arg(long, value_name = "FILE")]
    settings: Option<PathBuf>,
    /// This camera's id (keys <prefix>/camera/<id>/...).
    #[arg(long)]
    camera_id: Option<String>,
    /// Deployment prefix of every key.
    #[arg(long)]
    prefix: Option<String>,
    /// The scenario file a simulated camera renders (default: the shipped paper.toml); a
    /// ROS 2 camera takes its mount, range and target from it unless its settings give them.
    #[arg(long, value_name = "FILE")]
    scenario: Option<PathBuf>,
    /// Which camera of the scenario to be (default: the one named like --camera-id).
    #[arg(long)]
    scenario_camera: Option<String>,
    /// The robot whose joint state a simulated camera renders.
    #[arg(long)]
    robot_id: Option<String>,
    /// The source of frames.
    #[arg(long, value_enum)]
    source: Option<SourceKind>,
    /// A folder of 16-bit depth PNGs with its camera_info.toml (implies --source recorded).
    #[arg(long, value_name = "DIR")]
    recording: Option<PathBuf>,
    /// What a recording does at its last frame.
    #[arg(long, value_enum)]
    at_end: Option<AtEnd>,
    /// Depth codec: raw, rvl, zstd or rvl_zstd.
    #[arg(long)]
    codec: Option<DepthCodec>,
    /// Frames per second (0 = the source's own rate; for --source ros2, the most).
    #[arg(long)]
    rate_hz: Option<f64>,
    /// --source ros2: the driver's ROS_DOMAIN_ID.
    #[arg(long, value_name = "N")]
    ros_domain: Option<u32>,
    /// --source ros2: the depth image topic (16UC1 mm or 32FC1 m) [default:
    /// /<camera-id>/depth/image_raw].
    #[arg(long, value_name = "TOPIC")]
    depth_topic: Option<String>,
    /// --source ros2: the depth image's CameraInfo topic [default:
    /// /<camera-id>/depth/camera_info].
    #[arg(long, value_name = "TOPIC")]
    info_topic: Option<String>,
    /// --source ros2: a mono8/rgb8/bgr8 image registered to the depth image, for AprilTag
    /// detection [default: none].
    #[arg(long, value_name = "TOPIC")]
    image_topic: Option<String>,
    /// Fault injection: add this offset to every published stamp (ms, may be negative).
    #[arg(long, allow_negative_numbers = true)]
    clock_offset_ms: Option<i64>,
    /// Print the settings in effect (TOML) and exit.
    #[arg(long)]
    print_settings: bool,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

impl Args {
    fn settings(&self) -> Result<Settings, edge_camera::SettingsError> {
        let mut s = match &self.settings {
            Some(path) => Settings::load(path)?,
            None => Settings::default(),
        };
        if let Some(v) = &self.camera_id {
            s.camera_id.clone_from(v);
        }
        if let Some(v) = &self.prefix {
            s.prefix.clone_from(v);
        }
        if let Some(v) = &self.scenario {
            s.source.sim.scenario.clone_from(v);
        }
        if let Some(v) = &self.scenario_camera {
            s.source.sim.scenario_camera.clone_from(v);
        }
        if let Some(v) = &self.robot_id {
            s.source.sim.robot_id.clone_from(v);
        }
        if let Some(v) = &self.recording {
            s.source.recorded.dir.clone_from(v);
            s.source.kind = SourceKind::Recorded;
        }
        if let Some(v) = self.source {
            s.source.kind = v;
        }
        if let Some(v) = self.at_end {
            s.source.recorded.at_end = v;
        }
        if let Some(v) = self.codec {
            s.codec = v;
        }
        if let Some(v) = self.rate_hz {
            s.rate_hz = v;
        }
        if let Some(v) = self.clock_offset_ms {
            s.clock_offset_ms = v;
        }
        let ros2 = &mut s.source.ros2;
        if let Some(v) = self.ros_domain {
            ros2.domain = v;
        }
        if let Some(v) = &self.depth_topic {
            ros2.depth_topic.clone_from(v);
        }
        if let Some(v) = &self.info_topic {
            ros2.info_topic.clone_from(v);
        }
        if let Some(v) = &self.image_topic {
            ros2.image_topic.clone_from(v);
        }
        s.validate()?;
        Ok(s)
    }
}

fn main() -> ExitCode {
    let args = Args::parse();
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn,edge_camera=info")),
        )
        .init();
    let settings = match args.settings() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    if args.print_settings {
        print!("{}", settings.to_toml());
        return ExitCode::SUCCESS;
    }
    let camera = match edge_camera::build_camera(&settings, std::path::Path::new(".")) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    // Bad Zenoh flags are bad input too: check them before starting.
    if let Err(e) = args
        .zenoh
        .to_config(&edge_camera::agent::default_endpoints())
    {
        eprintln!("error: {e}");
        return ExitCode::from(2);
    }
    let runtime = match sightline_transport::process::runtime() {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: starting the runtime: {e}");
            return ExitCode::from(1);
        }
    };
    let result = runtime.block_on(edge_camera::run(
        &settings,
        camera,
        &args.zenoh,
        sightline_transport::process::shutdown_signal(),
    ));
    match result {
        Ok(summary) => {
            info!("camera {}: stopped: {summary}", settings.camera_id);
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(1)
        }
    }
}
