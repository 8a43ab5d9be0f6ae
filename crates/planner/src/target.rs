//! The target gate: a sighting is used only when it fits where the target should be.
//!
//! A detector on real images is sometimes wrong: a tag's planar ambiguity resolved the
//! wrong way, a blurred corner, a tag-like pattern elsewhere. The gate keeps a small
//! constant-velocity prediction of the target's position from the sightings it accepted
//! and turns a sighting away when it lies farther from the prediction than
//! `gate_m + gate_growth_m_per_s · (time since the last accepted sighting)` (the target may
//! have turned meanwhile), or when its reprojection error is above
//! `max_reprojection_error_px`. After `reacquire_after_s` without an accepted sighting the
//! prediction is stale: the next sighting that passes the reprojection bound is accepted
//! wherever it is, and tracking starts again from it. The first sighting is accepted the
//! same way.

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::PlannerError;

/// The gate's parameters, with documented defaults; unknown keys are rejected.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TargetGateConfig {
    /// Default true. False accepts every finite sighting (the paper's planner).
    pub enabled: bool,
    /// A sighting this close to the predicted position is accepted, metres. Default 0.15
    /// (the paper's target moves 2.5 cm in a 50 ms step; a turn between two sightings
    /// misses the straight-line prediction by at most twice that).
    pub gate_m: f64,
    /// The gate grows by this per second since the last accepted sighting, m/s. Default
    /// 1.0 (twice the paper's target speed: a turn while it was not seen).
    pub gate_growth_m_per_s: f64,
    /// With no sighting accepted for this long, the next one is accepted wherever it is
    /// (re-acquisition), seconds. Default 1.0.
    pub reacquire_after_s: f64,
    /// Sightings whose reprojection error is above this are rejected, pixels. Default 2.0.
    /// Sightings without one (the geometric detection) are not checked.
    pub max_reprojection_error_px: f64,
    /// The velocity estimate never exceeds this, m/s. Default 2.0.
    pub max_speed_m_per_s: f64,
}

impl Default for TargetGateConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            gate_m: 0.15,
            gate_growth_m_per_s: 1.0,
            reacquire_after_s: 1.0,
            max_reprojection_error_px: 2.0,
            max_speed_m_per_s: 2.0,
        }
    }
}

impl TargetGateConfig {
    pub fn validate(&self) -> Result<(), PlannerError> {
        for (field, value) in [
            ("target_gate.gate_m", self.gate_m),
            ("target_gate.reacquire_after_s", self.reacquire_after_s),
            (
                "target_gate.max_reprojection_error_px",
                self.max_reprojection_error_px,
            ),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(PlannerError::InvalidConfig {
                    field,
                    reason: format!("{value} is not a positive number"),
                });
            }
        }
        for (field, value) in [
            ("target_gate.gate_growth_m_per_s", self.gate_growth_m_per_s),
            ("target_gate.max_speed_m_per_s", self.max_speed_m_per_s),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(PlannerError::InvalidConfig {
                    field,
                    reason: format!("{value} is not a non-negative number"),
                });
            }
        }
        Ok(())
    }
}

/// Why a sighting was turned away.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TargetRejection {
    /// Farther from the predicted position than the gate.
    OffPrediction {
        distance_m: f64,
        gate_m: f64,
        /// Since the last accepted sighting.
        since_accepted_s: f64,
    },
    /// The detector's pose reprojects worse than the bound.
    ReprojectionError { error_px: f64, max_px: f64 },
}

impl std::fmt::Display for TargetRejection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            TargetRejection::OffPrediction {
                distance_m,
                gate_m,
                since_accepted_s,
            } => write!(
                f,
                "{distance_m:.3} m from the predicted target position (gate {gate_m:.3} m, \
                 {since_accepted_s:.2} s after the last accepted sighting)"
            ),
            TargetRejection::ReprojectionError { error_px, max_px } => write!(
                f,
                "reprojection error {error_px:.2} px above the bound {max_px:.2} px"
            ),
        }
    }
}

/// The gate's state: the last accepted sighting and a velocity estimate.
#[derive(Debug, Clone)]
pub struct TargetGate {
    config: TargetGateConfig,
    /// Stamp (ns) and world position of the newest accepted sighting.
    last: Option<(i64, Point3<f64>)>,
    /// The velocity estimate, once two sightings close enough in time were accepted.
    velocity_m_per_s: Option<Vector3<f64>>,
    rejected: u64,
}

/// Sightings farther apart than this give no velocity (the target may have turned).
const MAX_VELOCITY_GAP_S: f64 = 0.5;

impl TargetGate {
    pub fn new(config: TargetGateConfig) -> Result<Self, PlannerError> {
        config.validate()?;
        Ok(Self {
            config,
            last: None,
            velocity_m_per_s: None,
            rejected: 0,
        })
    }

    pub fn config(&self) -> &TargetGateConfig {
        &self.config
    }

    /// Sightings rejected since the gate was made.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    /// Forgets the target (a new test, or the planner reset).
    pub fn reset(&mut self) {
        self.last = None;
        self.velocity_m_per_s = None;
    }

    /// Where the target should be at `stamp_ns`, from the accepted sightings.
    pub fn predict(&self, stamp_ns: i64) -> Option<Point3<f64>> {
        let (last_ns, position) = self.last?;
        let dt = (stamp_ns - last_ns) as f64 * 1e-9;
        let dt = dt.min(self.config.reacquire_after_s);
        Some(position + self.velocity_m_per_s.unwrap_or_else(Vector3::zeros) * dt)
    }

    /// Accepts the sighting of the target at `position` (world) taken at `stamp_ns`
    /// (updating the prediction), or says why not.
    pub fn check(
        &mut self,
        stamp_ns: i64,
        position: &Point3<f64>,
        reprojection_error_px: Option<f64>,
    ) -> Result<(), TargetRejection> {
        let verdict = self.verdict(stamp_ns, position, reprojection_error_px);
        match verdict {
            Ok(reacquired) => self.accept(stamp_ns, position, reacquired),
            Err(_) => self.rejected += 1,
        }
        verdict.map(|_| ())
    }

    /// `Ok(true)` when accepted as a (re-)acquisition, `Ok(false)` when it fits the
    /// prediction.
    fn verdict(
        &self,
        stamp_ns: i64,
        position: &Point3<f64>,
        reprojection_error_px: Option<f64>,
    ) -> Result<bool, TargetRejection> {
        if !self.config.enabled {
            return Ok(false);
        }
        if let Some(error_px) = reprojection_error_px
            && (error_px.is_nan() || error_px > self.config.max_reprojection_error_px)
        {
            return Err(TargetRejection::ReprojectionError {
                error_px,
                max_px: self.config.max_reprojection_error_px,
            });
        }
        let (Some((last_ns, _)), Some(predicted)) = (self.last, self.predict(stamp_ns)) else {
            return Ok(true);
        };
        let since_accepted_s = (stamp_ns - last_ns) as f64 * 1e-9;
        if since_accepted_s >= self.config.reacquire_after_s {
            return Ok(true);
        }
        let gate_m = self.config.gate_m + self.config.gate_growth_m_per_s * since_accepted_s.abs();
        let distance_m = (position - predicted).norm();
        if distance_m <= gate_m {
            Ok(false)
        } else {
            Err(TargetRejection::OffPrediction {
                distance_m,
                gate_m,
                since_accepted_s,
            })
        }
    }

    fn accept(&mut self, stamp_ns: i64, position: &Point3<f64>, reacquired: bool) {
        match self.last {
            Some((last_ns, last)) if !reacquired => {
                if stamp_ns <= last_ns {
                    // An older sighting than the newest accepted: it fits; nothing to learn.
                    return;
                }
                let dt = (stamp_ns - last_ns) as f64 * 1e-9;
                if dt <= MAX_VELOCITY_GAP_S {
                    let measured = (position - last) / dt;
                    let mut v = match self.velocity_m_per_s {
                        Some(v) => 0.5 * (v + measured),
                        None => measured,
                    };
                    let speed = v.norm();
                    if speed > self.config.max_speed_m_per_s {
                        v *= self.config.max_speed_m_per_s / speed;
                    }
                    self.velocity_m_per_s = Some(v);
                } else {
                    self.velocity_m_per_s = None;
                }
            }
            _ => self.velocity_m_per_s = None,
        }
        self.last = Some((stamp_ns, *position));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const STEP_NS: i64 = 50_000_000;

    /// A target moving at 0.5 m/s along y, seen every 50 ms for `steps` steps.
    fn tracked(steps: i64) -> TargetGate {
        let mut gate = TargetGate::new(TargetGateConfig::default()).unwrap();
        for k in 0..steps {
            let p = Point3::new(-1.0, 2.0 + 0.025 * k as f64, 1.5);
            assert_eq!(gate.check(k * STEP_NS, &p, Some(0.3)), Ok(()), "step {k}");
        }
        gate
    }

    #[test]
    fn consistent_sightings_are_accepted_and_the_prediction_follows_the_motion() {
        let gate = tracked(10);
        let predicted = gate.predict(10 * STEP_NS).unwrap();
        assert!((predicted - Point3::new(-1.0, 2.25, 1.5)).norm() < 1e-9);
        assert_eq!(gate.rejected(), 0);
    }

    #[test]
    fn a_sighting_half_a_metre_off_the_prediction_is_rejected() {
        let mut gate = tracked(10);
        let off = Point3::new(-1.0, 2.25 + 0.5, 1.5);
        let verdict = gate.check(10 * STEP_NS, &off, Some(0.3));
        assert!(
            matches!(verdict, Err(TargetRejection::OffPrediction { distance_m, .. }) if (distance_m - 0.5).abs() < 1e-9),
            "{verdict:?}"
        );
        assert_eq!(gate.rejected(), 1);
        // The prediction is not moved by it: the next consistent sighting is accepted.
        let next = Point3::new(-1.0, 2.275, 1.5);
        assert_eq!(gate.check(11 * STEP_NS, &next, Some(0.3)), Ok(()));
    }

    #[test]
    fn a_large_reprojection_error_is_rejected() {
        let mut gate = tracked(3);
        let p = Point3::new(-1.0, 2.075, 1.5);
        assert!(matches!(
            gate.check(3 * STEP_NS, &p, Some(5.0)),
            Err(TargetRejection::ReprojectionError { .. })
        ));
        assert!(gate.check(3 * STEP_NS, &p, Some(f64::NAN)).is_err());
        // Without a reprojection error (geometric detection) it is not checked.
        assert_eq!(gate.check(3 * STEP_NS, &p, None), Ok(()));
    }

    #[test]
    fn a_lost_target_is_reacquired_after_the_configured_time() {
        let mut gate = tracked(10);
        // The target really is elsewhere now (the tracker was wrong, or it moved unseen).
        let elsewhere = Point3::new(-1.0, 1.85, 1.0);
        let last_ns = 9 * STEP_NS;
        // Within the re-acquisition time (0.5 s later, gate 0.65 m): rejected...
        assert!(
            gate.check(last_ns + 500_000_000, &elsewhere, Some(0.3))
                .is_err()
        );
        // ... and at 1 s after the last accepted sighting, accepted wherever it is.
        assert_eq!(
            gate.check(last_ns + 1_000_000_000, &elsewhere, Some(0.3)),
            Ok(())
        );
        // Tracking starts from it: no velocity yet.
        let p = gate.predict(last_ns + 1_050_000_000).unwrap();
        assert!((p - elsewhere).norm() < 1e-12);
    }

    #[test]
    fn the_gate_grows_with_the_time_since_the_last_acceptance() {
        let mut gate = tracked(2);
        // 0.3 m off, 0.2 s after the last accepted sighting: the gate is 0.15 + 1.0 * 0.2 m.
        let predicted = gate.predict(STEP_NS + 200_000_000).unwrap();
        let p = predicted + Vector3::new(0.0, 0.0, 0.3);
        assert_eq!(gate.check(STEP_NS + 200_000_000, &p, None), Ok(()));
    }

    #[test]
    fn bad_settings_are_errors_and_a_disabled_gate_accepts_everything() {
        for bad in [
            TargetGateConfig {
                gate_m: 0.0,
                ..TargetGateConfig::default()
            },
            TargetGateConfig {
                reacquire_after_s: f64::NAN,
                ..TargetGateConfig::default()
            },
            TargetGateConfig {
                gate_growth_m_per_s: -1.0,
                ..TargetGateConfig::default()
            },
        ] {
            assert!(TargetGate::new(bad).is_err());
        }
        let mut gate = TargetGate::new(TargetGateConfig {
            enabled: false,
            ..TargetGateConfig::default()
        })
        .unwrap();
        gate.check(0, &Point3::origin(), None).unwrap();
        gate.check(STEP_NS, &Point3::new(5.0, 0.0, 0.0), Some(100.0))
            .unwrap();
        let parsed: Result<TargetGateConfig, _> = toml::from_str("gate_metres = 1.0");
        assert!(parsed.is_err());
    }
}
