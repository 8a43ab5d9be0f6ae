//! Probe: one test with rendered detection, every step's detection beside the geometric
//! verdict. `cargo run --release -p sightline-eval --example rendered_probe -- s2-move 0 320x240`

use sightline_eval::{EvalPlan, PlannerFactory, TestSpec, run_test};
use sightline_planner::config::UConfiguration;
use sightline_sim::{Case, DetectionMode, ScenarioFile};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let case = Case::parse(args.get(1).map_or("s2-move", |s| s.as_str())).expect("case");
    let seed: u64 = args.get(2).map_or(0, |s| s.parse().expect("seed"));
    let (w, h) = args
        .get(3)
        .and_then(|s| s.split_once('x'))
        .map_or((320, 240), |(w, h)| {
            (w.parse().expect("w"), h.parse().expect("h"))
        });
    let scenario = ScenarioFile::paper()
        .with_resolution(w, h)
        .expect("resolution");
    let mut plan = EvalPlan::paper(scenario);
    plan.sim_options.detection = DetectionMode::Rendered;
    let spec = TestSpec {
        case,
        configuration: UConfiguration::TrackOccl,
        seed,
    };
    let result = run_test(&plan, &spec, &PlannerFactory::new(None)).expect("runs");
    for r in &result.records {
        let d = r.rendered.as_ref().expect("rendered");
        println!(
            "{:3} dist {:.2} ang {:5.1} vis {:5} found {:5} face {:4.1} turn {:4.2} rel {:4.2} err {:?} rep {:?}",
            r.step,
            r.target_distance_m,
            r.target_angle_rad.to_degrees(),
            d.geometric_visible,
            r.detected,
            d.best_face_angle_deg,
            d.camera_turn_rad_per_s,
            d.relative_speed_m_per_s,
            d.position_error_m.map(|e| (e * 1000.0).round()),
            d.reprojection_error_px.map(|e| (e * 100.0).round() / 100.0)
        );
    }
    println!("tracking {}", result.metrics.tracking_rate);
}
