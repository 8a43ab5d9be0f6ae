//! The bridge's core: the gate, the set point, the watchdog and the mode, driven by two
//! calls and no clock of its own, so that tests run it in simulated time.
//!
//! - [`Bridge::on_command`] runs the gate on one buffer as it arrives (latest wins: a newer
//!   accepted command replaces one not yet used).
//! - [`Bridge::tick`] advances the controller clock by one tick: it takes up the latest
//!   command, runs the watchdog, moves the set point and hands it to the backend.
//!
//! Modes: the bridge comes up `Stopped`. An accepted command (which, from `Stopped` or
//! `Stopping`, must be reachable from the measured state) makes it `Running`. With no accepted
//! command for the watchdog's timeout, or on [`Bridge::begin_shutdown`], it goes `Stopping`
//! and brakes at the deceleration limit, then `Stopped`, with the reason kept in
//! `fault_reason`. A backend error (a controller that refuses a set point, or whose state
//! stops coming) makes it `Fault`, which only a restart clears: it refuses every command,
//! brakes the set point at the deceleration limit as in `Stopping`, still handing each one to
//! the backend, and then holds it (zero velocity). Faults are counted.

use std::path::Path;
use std::time::Duration;

use sightline_robot::CollisionRequirement;
use sightline_robot::{LoadOptions, RobotConfig, RobotModel, SimulatedArm, iiwa14};
use sightline_schemas::{BridgeMode, Header, JointState};

use crate::backend::{Backend, BackendCounters, BackendError, MeasuredState, SimulatedBackend};
use crate::gate::{AcceptedCommand, DropCounts, Gate, GateConfig, Rejection, ResumeFrom};
use crate::motion::{JointLimits, Reference, SetPoint};
use crate::settings::{Settings, SettingsError};

/// Everything the core needs, resolved from the settings and the robot model.
#[derive(Debug, Clone, PartialEq)]
pub struct BridgeConfig {
    pub robot_id: String,
    /// The frame of the published state (the chain's base link).
    pub base_link: String,
    pub joint_names: Vec<String>,
    /// The limits the bridge moves within (the model's, shrunk by the margins).
    pub limits: Vec<JointLimits>,
    pub tick_s: f64,
    pub command_period_s: f64,
    pub max_extrapolation_s: f64,
    pub closing_time_s: f64,
    pub watchdog_timeout_s: f64,
    pub resume_tolerance: f64,
    pub gate: GateConfig,
}

fn invalid(origin: &str, key: &str, reason: String) -> SettingsError {
    SettingsError::Invalid {
        origin: origin.to_owned(),
        key: key.to_owned(),
        reason,
    }
}

/// Loads the robot model the settings name (`origin` names the settings in errors).
pub fn load_model(settings: &Settings, origin: &str) -> Result<RobotModel, SettingsError> {
    let r = &settings.robot;
    let mut config = if !r.robot_config.as_os_str().is_empty() {
        RobotConfig::from_file(&r.robot_config)
            .map_err(|e| invalid(origin, "robot.robot_config", e.to_string()))?
    } else if r.urdf.as_os_str().is_empty() {
        iiwa14::config().map_err(|e| invalid(origin, "robot.robot_config", e.to_string()))?
    } else {
        RobotConfig::default()
    };
    for (joint, a) in &settings.limits.acceleration_rad_per_s2 {
        config.limits.acceleration.insert(joint.clone(), *a);
    }
    let options = LoadOptions {
        config,
        collision: CollisionRequirement::Optional,
        ..LoadOptions::chain(&r.base_link, &r.tip_link)
    };
    iiwa14::load_or_shipped(Path::new(&r.urdf), &options)
        .map_err(|e| invalid(origin, "robot", e.to_string()))
}

impl BridgeConfig {
    /// Resolves the settings against the model: limits with margins, overrides that name
    /// real joints.
    pub fn from_settings(
        settings: &Settings,
        model: &RobotModel,
        origin: &str,
    ) -> Result<Self, SettingsError> {
        let names = model.dof_names();
        for joint in settings.limits.acceleration_rad_per_s2.keys() {
            if !names.contains(joint) {
                return Err(invalid(
                    origin,
                    &format!("limits.acceleration_rad_per_s2.{joint}"),
                    format!("names no joint of the arm ({})", names.join(", ")),
                ));
            }
        }
        let l = &settings.limits;
        let mut limits = Vec::with_capacity(names.len());
        for limit in model.joint_limits() {
            let lower = limit.lower + l.position_margin_rad;
            let upper = limit.upper - l.position_margin_rad;
            if !(lower.is_finite() && upper.is_finite()) {
                return Err(invalid(
                    origin,
                    "robot",
                    format!(
                        "joint `{}` has no finite position limits; the bridge drives only limited joints",
                        limit.joint
                    ),
                ));
            }
            if lower >= upper {
                return Err(invalid(
                    origin,
                    "limits.position_margin_rad",
                    format!(
                        "{} leaves no range on joint `{}` ([{}, {}])",
                        l.position_margin_rad, limit.joint, limit.lower, limit.upper
                    ),
                ));
            }
            limits.push(JointLimits {
                lower,
                upper,
                velocity: limit.velocity * l.velocity_scale,
                acceleration: limit.acceleration * l.acceleration_scale,
            });
        }
        Ok(Self {
            robot_id: settings.robot_id.clone(),
            base_link: model.base_link().to_owned(),
            joint_names: names,
            limits,
            tick_s: settings.tick_s(),
            command_period_s: settings.controller.command_period_s,
            max_extrapolation_s: settings.controller.max_extrapolation_s,
            closing_time_s: settings.controller.closing_time_s,
            watchdog_timeout_s: settings.watchdog.timeout_s,
            resume_tolerance: settings.gate.resume_tolerance_rad,
            gate: GateConfig {
                max_future_stamp_ns: (settings.gate.max_future_stamp_s * 1e9) as i64,
                drop_log_interval: Duration::from_secs_f64(settings.gate.drop_log_interval_s),
            },
        })
    }

    /// Checks initial joints for the simulated arm: one per joint, inside the bridge's limits.
    pub fn check_initial_joints(&self, q: &[f64], source: &str) -> Result<(), SettingsError> {
        if q.len() != self.joint_names.len() {
            return Err(invalid(
                source,
                "initial joints",
                format!(
                    "has {} values but the arm has {} joints ({})",
                    q.len(),
                    self.joint_names.len(),
                    self.joint_names.join(", ")
                ),
            ));
        }
        for ((name, l), v) in self.joint_names.iter().zip(&self.limits).zip(q) {
            if !(l.lower..=l.upper).contains(v) {
                return Err(invalid(
                    source,
                    "initial joints",
                    format!(
                        "joint `{name}` = {v} is outside [{}, {}] (the limits less the margin)",
                        l.lower, l.upper
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// The simulated backend for `model`, at rest at `initial_q`.
pub fn simulated_backend(
    model: &RobotModel,
    initial_q: &[f64],
) -> Result<SimulatedBackend, BackendError> {
    let arm = SimulatedArm::from_model(model, initial_q).map_err(|source| BackendError::Robot {
        backend: "simulated",
        source,
    })?;
    Ok(SimulatedBackend::new(arm, model.dof_names()))
}

/// Why the bridge could not start.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    #[error(transparent)]
    Backend(#[from] BackendError),
    #[error(
        "the {backend} backend drives joints {backend_joints:?}, the model has {model_joints:?}"
    )]
    JointMismatch {
        backend: &'static str,
        backend_joints: Vec<String>,
        model_joints: Vec<String>,
    },
}

/// Figures the bridge reports at exit (and the tests read).
#[derive(Debug, Clone, serde::Serialize)]
pub struct Counters {
    pub accepted: u64,
    /// Accepted commands replaced by a newer one before a tick used them (latest wins).
    pub superseded: u64,
    pub dropped_total: u64,
    pub dropped: DropCounts,
    pub ticks: u64,
    /// Times the bridge went to `Fault` (at most once per run: only a restart clears it).
    pub faults: u64,
    pub mode: String,
    pub reason: String,
    /// The backend's own figures ([`Backend::counters`]).
    pub backend: BackendCounters,
}

/// The bridge's core over a backend.
pub struct Bridge<B: Backend> {
    config: BridgeConfig,
    backend: B,
    gate: Gate,
    mode: BridgeMode,
    reason: String,
    setpoint: SetPoint,
    measured: MeasuredState,
    reference: Option<Reference>,
    pending: Option<AcceptedCommand>,
    /// Controller clock (s), advanced by one tick per [`Bridge::tick`].
    t_s: f64,
    ticks: u64,
    last_accept_s: f64,
    last_command_seq: u64,
    superseded: u64,
    faults: u64,
    shutting_down: bool,
}

impl<B: Backend> Bridge<B> {
    /// A bridge over `backend`, `Stopped` at the backend's measured state.
    pub fn new(config: BridgeConfig, mut backend: B) -> Result<Self, BridgeError> {
        if backend.joint_names() != config.joint_names.as_slice() {
            return Err(BridgeError::JointMismatch {
                backend: backend.name(),
                backend_joints: backend.joint_names().to_vec(),
                model_joints: config.joint_names.clone(),
            });
        }
        let mut measured = MeasuredState::default();
        backend.read(&mut measured)?;
        let setpoint = SetPoint::at_rest(&measured.positions);
        Ok(Self {
            gate: Gate::new(config.joint_names.clone(), config.gate),
            config,
            backend,
            mode: BridgeMode::Stopped,
            reason: "started: waiting for commands that start from the measured state".into(),
            setpoint,
            measured,
            reference: None,
            pending: None,
            t_s: 0.0,
            ticks: 0,
            last_accept_s: f64::NEG_INFINITY,
            last_command_seq: 0,
            superseded: 0,
            faults: 0,
            shutting_down: false,
        })
    }

    pub fn config(&self) -> &BridgeConfig {
        &self.config
    }

    pub fn mode(&self) -> BridgeMode {
        self.mode
    }

    pub fn reason(&self) -> &str {
        &self.reason
    }

    pub fn measured(&self) -> &MeasuredState {
        &self.measured
    }

    pub fn setpoint(&self) -> &SetPoint {
        &self.setpoint
    }

    pub fn backend(&self) -> &B {
        &self.backend
    }

    pub fn gate(&self) -> &Gate {
        &self.gate
    }

    /// Controller time in seconds since start.
    pub fn time_s(&self) -> f64 {
        self.t_s
    }

    fn set_mode(&mut self, mode: BridgeMode, reason: String) {
        if mode != self.mode || reason != self.reason {
            if reason.is_empty() {
                tracing::info!(from = %self.mode, to = %mode, "mode");
            } else {
                tracing::info!(from = %self.mode, to = %mode, "mode: {reason}");
            }
        }
        self.mode = mode;
        self.reason = reason;
    }

    /// Runs the gate on one command buffer, at wall-clock time `now_ns`.
    pub fn on_command(&mut self, buf: &[u8], now_ns: i64) -> Result<(), Rejection> {
        if self.mode == BridgeMode::Fault {
            return Err(self.gate.refuse(Rejection {
                reason: crate::gate::DropReason::Faulted,
                detail: format!("the bridge is in Fault ({})", self.reason),
            }));
        }
        if self.shutting_down {
            return Err(self.gate.refuse(Rejection {
                reason: crate::gate::DropReason::ShuttingDown,
                detail: "the bridge is shutting down".into(),
            }));
        }
        let resume = (self.mode != BridgeMode::Running).then(|| ResumeFrom {
            positions: &self.measured.positions,
            velocities: &self.measured.velocities,
            limits: &self.config.limits,
            horizon_s: self.config.command_period_s,
            tolerance: self.config.resume_tolerance,
        });
        let accepted = self.gate.check(buf, now_ns, resume)?;
        self.last_accept_s = self.t_s;
        self.last_command_seq = accepted.seq;
        if self.pending.replace(accepted).is_some() {
            self.superseded += 1;
        }
        Ok(())
    }

    /// Stops for good: brake, then stay `Stopped` and refuse commands.
    pub fn begin_shutdown(&mut self) {
        self.shutting_down = true;
        self.pending = None;
        if matches!(self.mode, BridgeMode::Running | BridgeMode::Stopping) {
            self.set_mode(BridgeMode::Stopping, "shutting down".into());
        } else if self.mode == BridgeMode::Stopped {
            self.set_mode(BridgeMode::Stopped, "shut down".into());
        }
    }

    /// Whether the process may end: shutting down, with the set point at rest and staying so
    /// (`Stopped`, or braked in `Fault`).
    pub fn is_done(&self) -> bool {
        self.shutting_down
            && match self.mode {
                BridgeMode::Stopped => true,
                BridgeMode::Fault => self.setpoint.velocities.iter().all(|v| *v == 0.0),
                BridgeMode::Running | BridgeMode::Stopping => false,
            }
    }

    /// One controller tick.
    pub fn tick(&mut self) {
        let dt = self.config.tick_s;
        if let Some(command) = self.pending.take() {
            if self.mode != BridgeMode::Running {
                // Resume from where the arm is, moving as it moves.
                self.setpoint
                    .reset_to(&self.measured.positions, &self.measured.velocities);
                self.reference = None;
                self.set_mode(BridgeMode::Running, String::new());
            }
            let at_s = self.t_s + self.config.command_period_s;
            self.reference = Some(Reference::blended(
                self.reference.as_ref(),
                &self.setpoint,
                &self.config.limits,
                self.t_s,
                command.positions,
                command.velocities,
                at_s,
                at_s + self.config.max_extrapolation_s,
                self.config.closing_time_s,
            ));
        }
        if self.mode == BridgeMode::Running {
            let silent_s = self.t_s - self.last_accept_s;
            if silent_s > self.config.watchdog_timeout_s {
                self.reference = None;
                let reason = format!(
                    "watchdog: no valid command for {:.0} ms (last seq {}); stopping within {:.0} ms",
                    silent_s * 1e3,
                    self.last_command_seq,
                    self.setpoint.stopping_time_s(&self.config.limits) * 1e3
                );
                self.set_mode(BridgeMode::Stopping, reason);
            }
        }
        match self.mode {
            BridgeMode::Running => {
                if let Some(reference) = &self.reference {
                    self.setpoint
                        .follow(reference, &self.config.limits, self.t_s, dt);
                }
            }
            BridgeMode::Stopping => {
                if self.setpoint.brake(&self.config.limits, dt) {
                    let reason = self
                        .reason
                        .replace("stopping within", "stopped within")
                        .replace("shutting down", "shut down");
                    self.set_mode(BridgeMode::Stopped, reason);
                }
            }
            BridgeMode::Fault => {
                if self.setpoint.brake(&self.config.limits, dt)
                    && self.reason.contains("stopping within")
                {
                    let reason = self.reason.replace("stopping within", "stopped within");
                    self.set_mode(BridgeMode::Fault, reason);
                }
            }
            BridgeMode::Stopped => self.setpoint.hold(),
        }
        // Read even when the write failed: in `Fault` the published state stays the newest
        // the backend has.
        let wrote = self.backend.write(&self.setpoint, dt);
        let read = self.backend.read(&mut self.measured);
        // Once in `Fault` the backend's errors are its own to log (and throttle); the bridge
        // keeps braking and holding whatever they are.
        if let (Err(e), false) = (wrote.and(read), self.mode == BridgeMode::Fault) {
            tracing::error!("{e}");
            self.pending = None;
            self.reference = None;
            self.faults += 1;
            let stop_s = self.setpoint.stopping_time_s(&self.config.limits);
            let reason = if stop_s > 0.0 {
                format!("{e}; stopping within {:.0} ms", stop_s * 1e3)
            } else {
                format!("{e}; holding still")
            };
            self.set_mode(BridgeMode::Fault, reason);
        }
        self.t_s += dt;
        self.ticks += 1;
    }

    /// The state to publish now (`now_ns`: wall clock), with `seq` the tick count.
    pub fn state_message(&self, now_ns: i64) -> JointState {
        JointState {
            header: Header::new(now_ns, self.ticks, self.config.base_link.clone()),
            robot_id: self.config.robot_id.clone(),
            joint_names: self.config.joint_names.clone(),
            positions: self.measured.positions.clone(),
            velocities: self.measured.velocities.clone(),
            mode: self.mode,
            fault_reason: self.reason.clone(),
            last_command_seq: self.last_command_seq,
            commands_accepted: self.gate.accepted(),
            commands_dropped: self.gate.drops().total(),
        }
    }

    pub fn counters(&self) -> Counters {
        Counters {
            accepted: self.gate.accepted(),
            superseded: self.superseded,
            dropped_total: self.gate.drops().total(),
            dropped: self.gate.drops().clone(),
            ticks: self.ticks,
            faults: self.faults,
            mode: self.mode.name().to_owned(),
            reason: self.reason.clone(),
            backend: self.backend.counters(),
        }
    }
}
