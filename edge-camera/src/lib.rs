//! Edge camera agent: one process per camera. A [`source`] gives depth frames (the
//! simulator's camera rendering the published world, a folder of recorded 16-bit depth
//! PNGs, or a ROS 2 camera driver's topics over rmw_zenoh, with AprilTag detection on its
//! image); the [`camera`] encodes them with the configured codec and builds the
//! `DepthFrame` and `MarkerDetections` messages; the [`agent`] publishes them over Zenoh
//! (latest wins, dropped on congestion), answers `CameraInfo` queries and holds a
//! liveliness token.
//!
//! - [`settings`]: the TOML settings (`config/default.toml`), validated, unknown keys refused.
//! - [`inputs`]: the simulator's `WorldState` and the arm's `JointState`, decoded, counted,
//!   kept fresh.
//!
//! Every conversion to and from the wire is `sightline-wire`'s. The simulated source is
//! behind the default feature `sim`: `cargo build -p edge-camera --no-default-features`
//! builds a camera for a real camera box (recorded or live sources) with no simulator code.
//!
//! Stamps: a simulated camera's frame carries the stamp of the `WorldState` it rendered, and
//! renders the arm at that same instant (the joint states around it, interpolated); a
//! recorded frame carries the wall-clock time it was played; a ROS 2 camera's frame the
//! stamp of its depth image's header, its markers that of the image they were read in.
//! `clock_offset_ms` adds a fixed offset to every published stamp (a fault for tests).

pub mod agent;
pub mod camera;
pub mod inputs;
pub mod settings;
pub mod skip;
pub mod source;

pub use agent::{AgentError, EndReason, RunSummary, run};
pub use camera::{Camera, CameraCounters, FrameOutput, FrameTimings};
pub use inputs::{InputCounters, Inputs, SharedInputs};
pub use settings::{AtEnd, MarkerMode, Settings, SettingsError, SourceKind};
pub use sightline_wire::CameraDescription;
#[cfg(feature = "sim")]
pub use source::SimSource;
pub use source::{FrameSource, RecordedSource, Ros2Feed, Ros2Source, Skip};

use std::path::Path;

/// Why a camera could not be built from its settings.
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    #[error(transparent)]
    Settings(#[from] SettingsError),
    #[cfg(feature = "sim")]
    #[error(transparent)]
    Scenario(#[from] sightline_sim::ScenarioError),
    #[cfg(feature = "sim")]
    #[error(transparent)]
    Sim(#[from] source::SimSourceError),
    #[error(
        "source.kind = \"sim\": this edge-camera was built without the simulator (cargo feature `sim`)"
    )]
    NoSimulator,
    #[error(transparent)]
    Recording(#[from] source::RecordingError),
    #[error(transparent)]
    Ros2(#[from] source::Ros2SourceError),
    #[error(transparent)]
    Camera(#[from] camera::CameraError),
}

/// The scenario file the settings name (the embedded one when none).
#[cfg(feature = "sim")]
pub fn scenario_file(
    settings: &Settings,
) -> Result<sightline_sim::ScenarioFile, sightline_sim::ScenarioError> {
    use sightline_sim::ScenarioFile;

    let path = &settings.source.sim.scenario;
    if path.as_os_str().is_empty() {
        Ok(ScenarioFile::paper())
    } else {
        ScenarioFile::load(path)
    }
}

/// Validates `settings` and builds the camera they describe. A non-shipped robot URDF in
/// the scenario file is read relative to `repo_root`.
pub fn build_camera(settings: &Settings, repo_root: &Path) -> Result<Camera, BuildError> {
    settings.validate()?;
    let source: Box<dyn FrameSource> = match settings.source.kind {
        #[cfg(feature = "sim")]
        SourceKind::Sim => {
            let file = scenario_file(settings)?;
            Box::new(SimSource::new(&file, repo_root, settings)?)
        }
        #[cfg(not(feature = "sim"))]
        SourceKind::Sim => {
            let _ = repo_root;
            return Err(BuildError::NoSimulator);
        }
        SourceKind::Recorded => {
            let r = &settings.source.recorded;
            Box::new(RecordedSource::open(
                &r.dir,
                &r.camera_info,
                r.at_end,
                (settings.rate_hz > 0.0).then_some(settings.rate_hz),
            )?)
        }
        SourceKind::Ros2 => Box::new(ros2_source(settings, repo_root)?),
    };
    Ok(Camera::new(settings, source)?)
}

/// A ROS 2 source from `settings`; built with the simulator, what they leave out (the
/// mount and range, the target's layout) is the scenario's (`source.sim.scenario`,
/// `scenario_camera`).
fn ros2_source(settings: &Settings, repo_root: &Path) -> Result<source::Ros2Source, BuildError> {
    let r = &settings.source.ros2;
    let needs_camera = r.mount.is_none();
    let needs_markers = !r.image_topic.is_empty() && r.target_layout.as_os_str().is_empty();
    #[cfg(feature = "sim")]
    let fallback = if needs_camera || needs_markers {
        let file = scenario_file(settings)?;
        source::CameraFallback {
            camera: if needs_camera {
                Some(source::scenario_camera(&file, repo_root, settings)?)
            } else {
                None
            },
            markers: if needs_markers {
                Some(source::scenario_markers(&file)?)
            } else {
                None
            },
        }
    } else {
        source::CameraFallback::default()
    };
    #[cfg(not(feature = "sim"))]
    let fallback = {
        let _ = (repo_root, needs_camera, needs_markers);
        source::CameraFallback::default()
    };
    Ok(source::Ros2Source::new(settings, fallback)?)
}
