//! Edge camera agent: one process per camera. A [`source`] gives depth frames (the
//! simulator's camera rendering the published world, or a folder of recorded 16-bit depth
//! PNGs); the [`camera`] encodes them with the configured codec and builds the
//! `DepthFrame` and `MarkerDetections` messages; the [`agent`] publishes them over Zenoh
//! (latest wins, dropped on congestion), answers `CameraInfo` queries and holds a
//! liveliness token.
//!
//! - [`settings`]: the TOML settings (`config/default.toml`), validated, unknown keys refused.
//! - [`inputs`]: the simulator's `WorldState` and the arm's `JointState`, decoded, counted,
//!   kept fresh.
//! - [`wire`]: between the simulator's types and the wire's (also used by the sim node).
//! - [`status`]: rate-limited reporting and resident memory.
//!
//! Stamps: a simulated camera's frame carries the stamp of the `WorldState` it rendered, and
//! renders the arm at that same instant (the joint states around it, interpolated); a
//! recorded frame carries the wall-clock time it was played. `clock_offset_ms` adds a fixed
//! offset to every published stamp (a fault for tests).

pub mod agent;
pub mod camera;
pub mod inputs;
pub mod settings;
pub mod source;
pub mod status;
pub mod wire;

pub use agent::{AgentError, EndReason, RunSummary, run};
pub use camera::{Camera, CameraCounters, FrameOutput, FrameTimings};
pub use inputs::{InputCounters, Inputs, SharedInputs};
pub use settings::{AtEnd, MarkerMode, Settings, SettingsError, SourceKind};
pub use source::{FrameSource, RecordedSource, SimSource, Skip};
pub use wire::CameraDescription;

use std::path::Path;

use sightline_sim::ScenarioFile;

/// Why a camera could not be built from its settings.
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    #[error(transparent)]
    Settings(#[from] SettingsError),
    #[error(transparent)]
    Scenario(#[from] sightline_sim::ScenarioError),
    #[error(transparent)]
    Sim(#[from] source::SimSourceError),
    #[error(transparent)]
    Recording(#[from] source::RecordingError),
    #[error(transparent)]
    Camera(#[from] camera::CameraError),
}

/// The scenario file the settings name (the embedded one when none).
pub fn scenario_file(settings: &Settings) -> Result<ScenarioFile, sightline_sim::ScenarioError> {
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
        SourceKind::Sim => {
            let file = scenario_file(settings)?;
            Box::new(SimSource::new(&file, repo_root, settings)?)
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
    };
    Ok(Camera::new(settings, source)?)
}
