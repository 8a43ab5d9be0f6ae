//! A real map of the shipped iiwa (coarse, to keep the test quick): the sanity
//! checks, the independent IK check, determinism across thread counts, and the chain
//! check on load.

#![allow(clippy::unwrap_used)] // test helpers: a failure is a failed test

use std::sync::OnceLock;

use nalgebra::Point3;
use sightline_reach::check::independent_check;
use sightline_reach::{
    BuildConfig, ChainId, Progress, ReachBound, ReachError, ReachabilityMap, build, cache,
};
use sightline_robot::{LoadOptions, RobotModel, iiwa14};

fn config() -> BuildConfig {
    BuildConfig {
        resolution_m: 0.15,
        orientations: BuildConfig::MIN_ORIENTATIONS,
        ..BuildConfig::default()
    }
}

fn model() -> RobotModel {
    iiwa14::model().unwrap()
}

/// One map shared by the tests of this file (built once).
fn map() -> &'static ReachabilityMap {
    static MAP: OnceLock<ReachabilityMap> = OnceLock::new();
    MAP.get_or_init(|| {
        let model = model();
        build(&model, ChainId::iiwa14(&model), &config(), Progress::Hidden)
            .unwrap()
            .0
    })
}

#[test]
fn cells_beyond_the_reach_score_zero() {
    let map = map();
    let bound = ReachBound::of(&model());
    let grid = map.grid();
    let mut beyond = 0;
    for cell in 0..grid.num_cells() {
        if (grid.center(cell) - bound.shoulder_in_base).norm() > bound.reach_m {
            assert_eq!(map.cell_score(cell), 0.0, "cell {cell}");
            beyond += 1;
        }
    }
    assert!(beyond > grid.num_cells() / 2);
    // Interpolated queries beyond reach plus a cell's diagonal are 0 too.
    let far = bound.reach_m + grid.resolution_m * 3f64.sqrt();
    for i in 0..500 {
        let t = i as f64 * 0.77;
        let dir = nalgebra::Vector3::new(
            t.sin() * (0.3 * t).cos(),
            t.cos() * (0.3 * t).cos(),
            (0.3 * t).sin(),
        );
        let p = bound.shoulder_in_base + dir * (far + 0.01 * (i % 7) as f64);
        assert_eq!(map.value(&p), 0.0);
    }
}

#[test]
fn no_cell_scores_above_one_and_some_score_high() {
    let map = map();
    let scores: Vec<f64> = (0..map.grid().num_cells())
        .map(|c| map.cell_score(c))
        .collect();
    assert!(scores.iter().all(|s| (0.0..=1.0).contains(s)));
    let best = scores.iter().copied().fold(0.0, f64::max);
    assert!(best >= 0.8, "best cell {best}");
}

#[test]
fn score_falls_as_the_distance_from_the_shoulder_nears_the_reach() {
    let map = map();
    let bound = ReachBound::of(&model());
    let grid = map.grid();
    // Mean score over shells of 0.15 m from 0.3 m out to the reach.
    let shell = 0.15;
    let mut sums = [(0.0, 0usize); 8];
    for cell in 0..grid.num_cells() {
        let d = (grid.center(cell) - bound.shoulder_in_base).norm();
        if d < 0.3 || d > bound.reach_m {
            continue;
        }
        let i = ((d - 0.3) / shell) as usize;
        sums[i].0 += map.cell_score(cell);
        sums[i].1 += 1;
    }
    let means: Vec<f64> = sums
        .iter()
        .filter(|(_, n)| *n > 0)
        .map(|(s, n)| s / *n as f64)
        .collect();
    eprintln!("mean V by shell from 0.3 m: {means:.3?}");
    assert!(means.len() >= 4);
    // Close in, the arm folds onto itself (self-collision, joint limits); from the best
    // shell outwards the score only falls, to a fraction of it at the reach.
    let peak = (0..means.len())
        .max_by(|&a, &b| means[a].total_cmp(&means[b]))
        .unwrap();
    assert!(
        peak + 2 < means.len(),
        "the best shell is at the rim: {means:?}"
    );
    for w in means[peak..].windows(2) {
        assert!(w[1] <= w[0] + 0.02, "the score rose outwards: {means:?}");
    }
    let last = means[means.len() - 1];
    assert!(
        last < 0.25 * means[peak],
        "the outermost shell is not much lower: {means:?}"
    );
}

#[test]
fn ik_succeeds_far_more_often_where_the_score_is_high() {
    let map = map();
    let check = independent_check(map, &model(), &config(), 600, 30, 99).unwrap();
    eprintln!("{check:#?}");
    let high = check.position_high.rate();
    let low = check.position_low_in_reach.rate();
    assert!(check.position_high.trials >= 20 && check.position_low_in_reach.trials >= 20);
    assert!(high >= 0.7, "V(p) >= 0.8: {high}");
    assert!(low <= 0.3, "V(p) <= 0.2 (within reach): {low}");
    let pose_high = check.pose_high.rate();
    let pose_low = check.pose_low_in_reach.rate();
    assert!(
        pose_high >= 0.8 && pose_low <= 0.2,
        "V(p, R): {pose_high} vs {pose_low}"
    );
}

#[test]
fn the_map_is_the_same_whatever_the_thread_count() {
    let model = model();
    let small = BuildConfig {
        resolution_m: 0.3,
        ..config()
    };
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let two = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let a = one.install(|| {
        build(&model, ChainId::iiwa14(&model), &small, Progress::Hidden)
            .unwrap()
            .0
    });
    let b = two.install(|| {
        build(&model, ChainId::iiwa14(&model), &small, Progress::Hidden)
            .unwrap()
            .0
    });
    assert_eq!(a.to_bytes(), b.to_bytes());
}

#[test]
fn loading_a_map_of_another_chain_or_robot_says_so() {
    let map = map();
    let dir = std::env::temp_dir().join(format!("sightline-reach-chain-{}", std::process::id()));
    let path = dir.join("iiwa.slreach");
    map.save(&path).unwrap();
    let model = model();
    let own = ChainId::iiwa14(&model);
    assert!(ReachabilityMap::load(&path, Some(&own)).is_ok());

    let flange = RobotModel::from_urdf_str(
        iiwa14::URDF,
        "iiwa",
        None,
        &LoadOptions {
            config: iiwa14::config().unwrap(),
            ..LoadOptions::chain(iiwa14::BASE_LINK, iiwa14::FLANGE_LINK)
        },
    )
    .unwrap();
    let err = ReachabilityMap::load(&path, Some(&ChainId::iiwa14(&flange))).unwrap_err();
    assert!(matches!(err.root(), ReachError::WrongChain { .. }), "{err}");
    let text = err.to_string();
    assert!(
        text.contains("another chain") && text.contains("iiwa_link_ee"),
        "{text}"
    );

    let other_robot = ChainId {
        robot_name: "ur5".into(),
        ..own
    };
    let err = ReachabilityMap::load(&path, Some(&other_robot)).unwrap_err();
    assert!(matches!(err.root(), ReachError::WrongRobot { .. }), "{err}");
    assert!(err.to_string().contains("ur5"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_shoulder_cell_is_reachable_in_most_orientations_nowhere_near_the_base_plate() {
    // A sanity check of the frames: 0.6 m in front of the shoulder at its height is the
    // arm's comfortable middle; 2 m away nothing is reachable.
    let map = map();
    let middle = map.value(&Point3::new(0.6, 0.0, 0.36));
    assert!(middle > 0.5, "V at the arm's middle: {middle}");
    assert_eq!(map.value(&Point3::new(0.0, 2.0, 0.36)), 0.0);
}

#[test]
fn the_cache_builds_once_then_reads_back_and_rebuilds_a_damaged_file() {
    let dir = std::env::temp_dir().join(format!("sightline-reach-cache-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let model = model();
    let chain = ChainId::iiwa14(&model);
    let small = BuildConfig {
        resolution_m: 0.3,
        ..config()
    };
    let path = cache::cached_path(Some(&dir), &chain, &small);
    assert!(!path.exists());
    let built = cache::load_or_build(Some(&dir), &model, &chain, &small, Progress::Hidden).unwrap();
    assert!(path.is_file());
    let bytes = std::fs::read(&path).unwrap();
    assert_eq!(bytes, built.to_bytes());
    // A second call reads the file: make the cached copy recognisably different (a valid
    // map with one cell cleared) and see that it comes back as it is.
    let mut bits = built.bits().to_vec();
    let cell = bits.iter().position(|w| *w != 0).unwrap();
    bits[cell] = 0;
    let marked = ReachabilityMap::from_parts(
        built.chain().clone(),
        built.build_hash(),
        built.grid().clone(),
        built.orientations().clone(),
        bits,
    )
    .unwrap();
    marked.save(&path).unwrap();
    let read = cache::load_or_build(Some(&dir), &model, &chain, &small, Progress::Hidden).unwrap();
    assert_eq!(read.bits()[cell], 0);
    // A damaged file is built again.
    let mut damaged = std::fs::read(&path).unwrap();
    let n = damaged.len();
    damaged[n / 2] ^= 1;
    std::fs::write(&path, &damaged).unwrap();
    let rebuilt =
        cache::load_or_build(Some(&dir), &model, &chain, &small, Progress::Hidden).unwrap();
    assert_eq!(rebuilt.to_bytes(), built.to_bytes());
    assert_eq!(std::fs::read(&path).unwrap(), built.to_bytes());
    std::fs::remove_dir_all(&dir).ok();
}
