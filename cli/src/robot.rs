//! `sightline robot`: inspect a URDF (`info`) and compute forward kinematics (`fk`).
//!
//! A thin shell over `sightline-robot`. Bad input (a missing file, malformed XML, an unknown
//! link, a link off the chain, the wrong number of joint values, a value outside a limit with
//! `--strict`) exits with status 2.
//!
//! `fk --json` prints exactly `{"position":[x,y,z],"quaternion_xyzw":[x,y,z,w]}`: the tip in
//! the base link's frame, metres, with the quaternion's `w >= 0`. With `--all-links` a third
//! key follows: `"links":[{"name":N,"position":[..],"quaternion_xyzw":[..]},..]`, every model
//! link (the chain base to tip, then the links fixed to it) in the same frame.

use anyhow::anyhow;
use clap::Subcommand;
use nalgebra::Isometry3;
use serde::Serialize;
use sightline_robot::{CollisionRequirement, RobotModel, ShapeSource};

use crate::exit::CliError;
use crate::model_args::ModelArgs;

/// `sightline robot ...`
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub command: RobotCommand,
}

/// The `robot` subcommands. Adding one is a variant here and an arm in [`run`].
#[derive(Debug, Subcommand)]
pub enum RobotCommand {
    /// Print the chain, the joints and their limits, and the collision shapes.
    Info(InfoArgs),
    /// Print the tip pose in the base link's frame for the given joint values.
    Fk(FkArgs),
    /// Run the TRAC-IK benchmark: solve N random reachable poses from random starts.
    Ik(crate::robot_ik::IkArgs),
}

#[derive(Debug, clap::Args)]
pub struct InfoArgs {
    #[command(flatten)]
    pub model: ModelArgs,
}

#[derive(Debug, clap::Args)]
pub struct FkArgs {
    #[command(flatten)]
    pub model: ModelArgs,
    /// Joint values, comma-separated, in chain order (radians or metres).
    #[arg(long, value_name = "Q1,Q2,...", allow_hyphen_values = true)]
    pub joints: String,
    /// The joint values of rotational joints are in degrees.
    #[arg(long)]
    pub degrees: bool,
    /// Print JSON: `{"position":[x,y,z],"quaternion_xyzw":[x,y,z,w]}`.
    #[arg(long)]
    pub json: bool,
    /// Also print every link's pose.
    #[arg(long)]
    pub all_links: bool,
    /// A joint value outside its limit is an error (exit 2) instead of a warning.
    #[arg(long)]
    pub strict: bool,
}

/// Runs a `robot` subcommand.
pub fn run(args: Args) -> Result<(), CliError> {
    match args.command {
        RobotCommand::Info(args) => info(&args),
        RobotCommand::Fk(args) => fk(&args),
        RobotCommand::Ik(args) => crate::robot_ik::run(&args),
    }
}

/// Parses `--joints`: comma-separated numbers; an empty string is zero values.
pub fn parse_joint_values(text: &str) -> Result<Vec<f64>, CliError> {
    if text.trim().is_empty() {
        return Ok(Vec::new());
    }
    text.split(',')
        .enumerate()
        .map(|(i, item)| {
            let item = item.trim();
            match item.parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(v),
                _ => Err(CliError::usage(anyhow!(
                    "--joints value {} (`{item}`) is not a finite number",
                    i + 1
                ))),
            }
        })
        .collect()
}

/// Parses `--joints` for a model, converting degrees, and checks the count and the limits
/// (a warning on stderr, or with `strict` an error).
pub fn joint_values_for(
    model: &RobotModel,
    text: &str,
    degrees: bool,
    strict: bool,
) -> Result<Vec<f64>, CliError> {
    let mut q = parse_joint_values(text)?;
    model.check_joint_count(&q).map_err(CliError::usage)?;
    if degrees {
        for (value, limit) in q.iter_mut().zip(model.joint_limits()) {
            if limit.kind.is_rotational() {
                *value = value.to_radians();
            }
        }
    }
    let violations = model.limit_violations(&q);
    if strict {
        if let Some(first) = violations.into_iter().next() {
            return Err(CliError::usage(first));
        }
    } else {
        for violation in violations {
            eprintln!("warning: {violation}");
        }
    }
    Ok(q)
}

fn print_warnings(model: &RobotModel) {
    for warning in model.warnings() {
        eprintln!("warning: {warning}");
    }
}

#[derive(Serialize)]
struct PoseJson {
    position: [f64; 3],
    quaternion_xyzw: [f64; 4],
}

#[derive(Serialize)]
struct LinkPoseJson<'a> {
    name: &'a str,
    position: [f64; 3],
    quaternion_xyzw: [f64; 4],
}

#[derive(Serialize)]
struct AllLinksJson<'a> {
    position: [f64; 3],
    quaternion_xyzw: [f64; 4],
    links: Vec<LinkPoseJson<'a>>,
}

/// Position and quaternion (x, y, z, w) with `w >= 0`; `-0.0` is printed as `0.0`.
fn pose_parts(pose: &Isometry3<f64>) -> ([f64; 3], [f64; 4]) {
    let t = pose.translation.vector;
    let q = pose.rotation.quaternion();
    let sign = if q.w < 0.0 { -1.0 } else { 1.0 };
    (
        [t.x, t.y, t.z].map(no_negative_zero),
        [sign * q.i, sign * q.j, sign * q.k, sign * q.w].map(no_negative_zero),
    )
}

/// `-0.0 + 0.0` is `+0.0`; every other value is unchanged.
fn no_negative_zero(value: f64) -> f64 {
    value + 0.0
}

/// For text output: rounding noise below 1e-12 shown as zero (no `-0.0000`).
fn tidy(value: f64) -> f64 {
    if value.abs() < 1e-12 { 0.0 } else { value }
}

fn fk(args: &FkArgs) -> Result<(), CliError> {
    let model = args.model.load(CollisionRequirement::Optional)?;
    print_warnings(&model);
    let q = joint_values_for(&model, &args.joints, args.degrees, args.strict)?;
    let poses = model.fk_all_vec(&q).map_err(CliError::usage)?;
    let (position, quaternion_xyzw) = pose_parts(&poses[model.tip_index()]);
    if args.json {
        let text = if args.all_links {
            let links = model
                .links()
                .iter()
                .zip(&poses)
                .map(|(link, pose)| {
                    let (position, quaternion_xyzw) = pose_parts(pose);
                    LinkPoseJson {
                        name: &link.name,
                        position,
                        quaternion_xyzw,
                    }
                })
                .collect();
            serde_json::to_string(&AllLinksJson {
                position,
                quaternion_xyzw,
                links,
            })
        } else {
            serde_json::to_string(&PoseJson {
                position,
                quaternion_xyzw,
            })
        }
        .map_err(CliError::failure)?;
        println!("{text}");
        return Ok(());
    }
    println!("{} in {} (metres):", model.tip_link(), model.base_link());
    println!(
        "  position        {:>12.6} {:>12.6} {:>12.6}",
        tidy(position[0]),
        tidy(position[1]),
        tidy(position[2])
    );
    println!(
        "  quaternion_xyzw {:>12.6} {:>12.6} {:>12.6} {:>12.6}",
        tidy(quaternion_xyzw[0]),
        tidy(quaternion_xyzw[1]),
        tidy(quaternion_xyzw[2]),
        tidy(quaternion_xyzw[3])
    );
    let (roll, pitch, yaw) = poses[model.tip_index()].rotation.euler_angles();
    let (roll, pitch, yaw) = (tidy(roll), tidy(pitch), tidy(yaw));
    println!("  rpy_rad         {roll:>12.6} {pitch:>12.6} {yaw:>12.6}");
    if args.all_links {
        println!("links in {}:", model.base_link());
        let width = model
            .links()
            .iter()
            .map(|l| l.name.len())
            .max()
            .unwrap_or(4);
        for (link, pose) in model.links().iter().zip(&poses) {
            let (p, r) = pose_parts(pose);
            let (p, r) = (p.map(tidy), r.map(tidy));
            println!(
                "  {:<width$}  position {:>10.6} {:>10.6} {:>10.6}  quaternion_xyzw {:>9.6} {:>9.6} {:>9.6} {:>9.6}",
                link.name, p[0], p[1], p[2], r[0], r[1], r[2], r[3]
            );
        }
    }
    Ok(())
}

fn limit_text(value: f64, rotational: bool) -> String {
    if !value.is_finite() {
        return "unbounded".to_owned();
    }
    if rotational {
        format!("{value:.4} ({:.1}°)", value.to_degrees())
    } else {
        format!("{value:.4}")
    }
}

fn info(args: &InfoArgs) -> Result<(), CliError> {
    let model = args.model.load(CollisionRequirement::Optional)?;
    print_warnings(&model);
    println!(
        "robot: {} ({})",
        model.robot_name(),
        args.model.urdf.display()
    );
    match args.model.config_path() {
        Some(path) => println!("config: {}", path.display()),
        None => println!("config: defaults"),
    }
    let chain: Vec<&str> = model
        .chain_links()
        .iter()
        .map(|l| l.name.as_str())
        .collect();
    println!(
        "chain: {} -> {} ({} links, {} degrees of freedom)",
        model.base_link(),
        model.tip_link(),
        chain.len(),
        model.dof()
    );
    println!("  {}", chain.join(" -> "));

    println!("joints (rad, rad/s, rad/s²; m, m/s, m/s² for prismatic):");
    let width = model
        .links()
        .iter()
        .filter_map(|l| l.joint.as_ref().map(|j| j.name.len()))
        .max()
        .unwrap_or(5);
    for link in &model.links()[1..] {
        let Some(joint) = &link.joint else { continue };
        let axis = joint.axis.into_inner();
        let kind = joint.kind.name();
        let which = match joint.drive {
            None => "fixed".to_owned(),
            Some(sightline_robot::Drive::Dof(i)) => format!("q[{i}]"),
            Some(sightline_robot::Drive::Mimic {
                leader_dof,
                multiplier,
                offset,
            }) => format!("mimic {multiplier} * q[{leader_dof}] + {offset}"),
        };
        print!(
            "  {:<width$}  {kind:<10}  {which:<8}  -> {:<}",
            joint.name, link.name
        );
        if let Some(sightline_robot::Drive::Dof(i)) = joint.drive {
            let l = &model.joint_limits()[i];
            let rot = l.kind.is_rotational();
            print!(
                "  axis [{:.3} {:.3} {:.3}]  position [{}, {}]  velocity {}  acceleration {}",
                axis.x,
                axis.y,
                axis.z,
                limit_text(l.lower, rot),
                limit_text(l.upper, rot),
                limit_text(l.velocity, rot),
                l.acceleration
            );
        }
        println!();
    }

    let fixed: Vec<&str> = model
        .links()
        .iter()
        .filter(|l| !l.on_chain)
        .map(|l| l.name.as_str())
        .collect();
    if !fixed.is_empty() {
        println!("fixed to the chain: {}", fixed.join(", "));
    }
    if !model.off_chain_links().is_empty() {
        println!(
            "not modelled (off the chain): {}",
            model.off_chain_links().join(", ")
        );
    }

    println!("collision capsules (link frame, metres):");
    for lc in model.capsules() {
        let c = &lc.capsule_in_link;
        let source = match &lc.source {
            ShapeSource::Sphere => "sphere".to_owned(),
            ShapeSource::Capsule => "capsule".to_owned(),
            ShapeSource::Cylinder => "bounding cylinder".to_owned(),
            ShapeSource::Box => "bounding box".to_owned(),
            ShapeSource::Mesh { path } => format!("bounding mesh {}", path.display()),
            ShapeSource::Override => "override".to_owned(),
        };
        println!(
            "  {:<width$}  a [{:.4} {:.4} {:.4}]  b [{:.4} {:.4} {:.4}]  radius {:.4}  from {source}",
            model.links()[lc.link].name,
            tidy(c.a.x),
            tidy(c.a.y),
            tidy(c.a.z),
            tidy(c.b.x),
            tidy(c.b.y),
            tidy(c.b.z),
            c.radius_m
        );
    }
    if !model.collision_complete() {
        println!(
            "  missing (see warnings): {}",
            model.links_without_shape().join(", ")
        );
    }
    let n = model.num_capsules();
    println!(
        "self-collision: {} capsule pairs checked of {}",
        model.self_collision_pairs().len(),
        n * n.saturating_sub(1) / 2
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn joint_values_parse_with_spaces_and_negatives() {
        let q = parse_joint_values(" -0.5, 1e-3 ,2").unwrap();
        assert_eq!(q, vec![-0.5, 1e-3, 2.0]);
        assert!(parse_joint_values("").unwrap().is_empty());
        assert!(parse_joint_values("1,,2").is_err());
        assert!(parse_joint_values("1,nan").is_err());
        assert!(parse_joint_values("1,x").is_err());
    }
}
