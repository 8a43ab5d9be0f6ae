//! The bridge's hot paths on the shipped iiwa (7 joints):
//! - `gate/check`: one command through the safety gate (decode, verify, validate, order,
//!   map joints), as the subscriber runs it on every sample;
//! - `gate/check_resume`: the same with the reach test from the measured state;
//! - `tick/follow`: one 250 Hz interpolation tick of the set point alone;
//! - `tick/bridge`: one whole controller tick (set point, watchdog, simulated backend) plus
//!   encoding the `JointState` it publishes.
//!
//! `cargo bench -p robot-bridge --bench gate`

use criterion::{Criterion, criterion_group, criterion_main};
use robot_bridge::bridge::{load_model, simulated_backend};
use robot_bridge::gate::ResumeFrom;
use robot_bridge::{Bridge, BridgeConfig, Gate, Reference, SetPoint, Settings};
use sightline_schemas::{Header, JointCommand, WireMessage};

const NOW: i64 = 1_700_000_000_000_000_000;

fn command(config: &BridgeConfig, q: &[f64], stamp_ns: i64, seq: u64) -> JointCommand {
    JointCommand {
        header: Header::new(stamp_ns, seq, "iiwa_link_0"),
        planner_id: "bench".into(),
        joint_names: config.joint_names.clone(),
        positions: q.to_vec(),
        velocities: vec![0.1; q.len()],
        valid_until_ns: stamp_ns + 150_000_000,
        step: seq,
        newest_frame_stamp_ns: stamp_ns,
    }
}

fn benches(c: &mut Criterion) {
    let settings = Settings::defaults().expect("the embedded settings");
    let model = load_model(&settings, "defaults").expect("the shipped iiwa");
    let config = BridgeConfig::from_settings(&settings, &model, "defaults").expect("a config");
    let q0 = settings.simulated.initial_joints_rad.clone();
    // Distinct buffers with increasing stamps, so every check passes the order test.
    let buffers: Vec<Vec<u8>> = (0..4096u64)
        .map(|k| command(&config, &q0, NOW - 4096 + k as i64, k).encode())
        .collect();

    let mut group = c.benchmark_group("gate");
    // Each iteration checks the next buffer; a fresh gate takes over when they run out
    // (the order test would refuse a buffer twice).
    let check_each = |b: &mut criterion::Bencher<'_>, from: Option<ResumeFrom<'_>>| {
        let mut gate = Gate::new(config.joint_names.clone(), config.gate);
        let mut k = 0;
        b.iter(|| {
            if k == buffers.len() {
                gate = Gate::new(config.joint_names.clone(), config.gate);
                k = 0;
            }
            let accepted = gate.check(&buffers[k], NOW, from);
            k += 1;
            accepted.is_ok()
        });
    };
    group.bench_function("check", |b| check_each(b, None));
    let rest = vec![0.0; q0.len()];
    let from = ResumeFrom {
        positions: &q0,
        velocities: &rest,
        limits: &config.limits,
        horizon_s: config.command_period_s,
        tolerance: config.resume_tolerance,
    };
    group.bench_function("check_resume", |b| check_each(b, Some(from)));
    group.finish();

    let mut group = c.benchmark_group("tick");
    group.bench_function("follow", |b| {
        let mut sp = SetPoint::at_rest(&q0);
        let mut t = 0.0;
        let reference = Reference {
            positions: q0.iter().map(|q| q + 0.05).collect(),
            velocities: vec![0.5; q0.len()],
            at_s: 0.05,
            until_s: 1e9,
            closing_time_s: 0.0,
            blend: None,
        };
        b.iter(|| {
            sp.follow(&reference, &config.limits, t, config.tick_s);
            t += config.tick_s;
        });
    });
    group.bench_function("bridge", |b| {
        let backend = simulated_backend(&model, &q0).expect("a simulated arm");
        let mut bridge = Bridge::new(config.clone(), backend).expect("a bridge");
        let mut stamp = NOW;
        let mut seq = 0;
        b.iter(|| {
            // A fresh command every 12th tick (20 Hz at 250 Hz), from the measured state.
            if bridge.time_s() == 0.0 || (seq % 12 == 0) {
                let q = bridge.measured().positions.clone();
                let buf = command(bridge.config(), &q, stamp, seq).encode();
                let _ = bridge.on_command(&buf, stamp);
                stamp += 4_000_000;
            }
            seq += 1;
            bridge.tick();
            bridge.state_message(stamp).encode().len()
        });
    });
    group.finish();
}

criterion_group!(gate, benches);
criterion_main!(gate);
