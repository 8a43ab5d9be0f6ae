//! `sightline robot ik`: the TRAC-IK benchmark protocol on a URDF chain.
//!
//! Draws N random joint vectors inside the limits, takes their FK poses, and solves each
//! from a different random start with the random-restart IK (`sightline-ik`), then prints
//! the success rate and the mean, median and p99 solve time. Bad input exits 2.

use anyhow::anyhow;
use serde::Serialize;
use sightline_ik::{RestartIk, RestartIkConfig, protocol};
use sightline_robot::CollisionRequirement;

use crate::exit::CliError;
use crate::model_args::ModelArgs;

#[derive(Debug, clap::Args)]
pub struct IkArgs {
    #[command(flatten)]
    pub model: ModelArgs,
    /// Number of random poses to solve (the protocol's N).
    #[arg(long, value_name = "N")]
    pub random: usize,
    /// Seed of the random joint vectors and starts.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Position tolerance, metres (TRAC-IK's ε).
    #[arg(long, default_value_t = 1e-5, value_name = "M")]
    pub tolerance_m: f64,
    /// Rotation tolerance, radians.
    #[arg(long, default_value_t = 1e-5, value_name = "RAD")]
    pub tolerance_rad: f64,
    /// Time budget per solve, milliseconds of the thread's CPU time.
    #[arg(long, default_value_t = 5.0, value_name = "MS")]
    pub budget_ms: f64,
    /// Also reject solutions in self-collision (needs the collision model).
    #[arg(long)]
    pub self_collision: bool,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct Json<'a> {
    robot: &'a str,
    base_link: &'a str,
    tip_link: &'a str,
    dof: usize,
    tolerance_m: f64,
    tolerance_rad: f64,
    budget_ms: f64,
    self_collision: bool,
    #[serde(flatten)]
    report: &'a protocol::ProtocolReport,
}

pub fn run(args: &IkArgs) -> Result<(), CliError> {
    if args.random == 0 {
        return Err(CliError::usage(anyhow!("--random must be at least 1")));
    }
    for (name, value) in [
        ("--tolerance-m", args.tolerance_m),
        ("--tolerance-rad", args.tolerance_rad),
        ("--budget-ms", args.budget_ms),
    ] {
        if !(value.is_finite() && value > 0.0) {
            return Err(CliError::usage(anyhow!(
                "{name} must be a positive number, got {value}"
            )));
        }
    }
    let requirement = if args.self_collision {
        CollisionRequirement::Required
    } else {
        CollisionRequirement::Optional
    };
    let model = args.model.load(requirement)?;
    let config = RestartIkConfig {
        position_tolerance_m: args.tolerance_m,
        rotation_tolerance_rad: args.tolerance_rad,
        time_budget_s: args.budget_ms * 1e-3,
        check_self_collision: args.self_collision,
        ..RestartIkConfig::default()
    };
    let ik = RestartIk::new(model, config).map_err(CliError::usage)?;
    let report = protocol::random_poses(&ik, args.random, args.seed).map_err(CliError::failure)?;
    let model = ik.model();
    if args.json {
        let json = Json {
            robot: model.robot_name(),
            base_link: model.base_link(),
            tip_link: model.tip_link(),
            dof: model.dof(),
            tolerance_m: args.tolerance_m,
            tolerance_rad: args.tolerance_rad,
            budget_ms: args.budget_ms,
            self_collision: args.self_collision,
            report: &report,
        };
        let text = serde_json::to_string(&json).map_err(CliError::failure)?;
        println!("{text}");
    } else {
        println!(
            "robot ik: {} random poses, {} -> {} ({} joints), seed {}",
            report.samples,
            model.base_link(),
            model.tip_link(),
            model.dof(),
            report.seed
        );
        println!(
            "  solved {} of {} ({:.2}%) within {} m and {} rad{}",
            report.solved,
            report.samples,
            100.0 * report.success_rate,
            args.tolerance_m,
            args.tolerance_rad,
            if args.self_collision {
                ", free of self-collision"
            } else {
                ""
            }
        );
        println!(
            "  time per solve (wall): mean {:.3} ms, median {:.3} ms, p99 {:.3} ms, max {:.3} ms",
            report.mean_ms, report.median_ms, report.p99_ms, report.max_ms
        );
        println!(
            "  time per solve (thread CPU): mean {:.3} ms, median {:.3} ms, p99 {:.3} ms; budget {} ms of CPU, hit {} times",
            report.cpu_mean_ms,
            report.cpu_median_ms,
            report.cpu_p99_ms,
            args.budget_ms,
            report.stopped_by_budget
        );
        println!("  attempts per solve: mean {:.2}", report.mean_attempts);
        println!(
            "  for comparison on the iiwa 14 (TRAC-IK paper): TRAC-IK 99.92% at 0.28 ms, KDL 38% at 3.3 ms"
        );
    }
    Ok(())
}
