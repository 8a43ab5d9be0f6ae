//! What the evaluation's probes share: `key=value` arguments, seed lists, and F_reach's
//! score from the cached reachability map of the shipped arm.

use std::collections::BTreeMap;

use sightline_robot::RobotModel;

/// The command line's `key=value` arguments.
pub fn args() -> Result<BTreeMap<String, String>, String> {
    std::env::args()
        .skip(1)
        .map(|a| {
            a.split_once('=')
                .map(|(k, v)| (k.to_owned(), v.to_owned()))
                .ok_or(format!("expected key=value, got {a}"))
        })
        .collect()
}

/// Seeds: a range `A-B` (inclusive) or a list `A,B,C`.
#[allow(dead_code, reason = "step_trace runs one seed")]
pub fn seeds(text: &str) -> Result<Vec<u64>, std::num::ParseIntError> {
    match text.split_once('-') {
        Some((lo, hi)) => Ok((lo.parse()?..=hi.parse()?).collect()),
        None => text.split(',').map(str::parse).collect(),
    }
}

/// F_reach's score provider for `model` (the shipped iiwa, placed): the cached map with the
/// default build parameters (built on first use), queried with the default settings.
pub fn shipped_reach_provider(
    model: &RobotModel,
) -> Result<sightline_eval::ReachProvider, sightline_reach::ReachError> {
    let map = sightline_eval::load_reach_map(
        model,
        sightline_robot::iiwa14::URDF,
        None,
        sightline_reach::Progress::Hidden,
    )?;
    Ok(sightline_eval::reach_provider(
        map,
        *model.world_from_base(),
        sightline_reach::ReachQueryConfig::default(),
    ))
}
