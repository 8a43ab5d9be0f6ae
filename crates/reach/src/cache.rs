//! Where built maps are kept, and building one at first use.
//!
//! A map is cached under a name made of the robot's name, the chain hash and the build
//! configuration's hash, so a changed URDF, chain, configuration file or build parameter
//! builds a new map, and an unchanged one is read back in milliseconds:
//!
//! ```text
//! <cache dir>/<robot>-<chain hash>-<build hash>.slreach
//! ```
//!
//! The cache folder is, in order: the `SIGHTLINE_REACH_CACHE` environment variable,
//! `$XDG_CACHE_HOME/sightline/reach`, `$HOME/.cache/sightline/reach`, and
//! `<temp dir>/sightline-reach`.

use std::path::{Path, PathBuf};

use sightline_robot::RobotModel;

use crate::ReachError;
use crate::build::{BuildConfig, Progress, build};
use crate::chain::ChainId;
use crate::map::ReachabilityMap;

/// The environment variable that overrides the cache folder.
pub const CACHE_ENV: &str = "SIGHTLINE_REACH_CACHE";

/// The cache folder (see the module documentation).
pub fn default_cache_dir() -> PathBuf {
    let non_empty = |name: &str| std::env::var_os(name).filter(|v| !v.is_empty());
    if let Some(dir) = non_empty(CACHE_ENV) {
        return PathBuf::from(dir);
    }
    if let Some(dir) = non_empty("XDG_CACHE_HOME") {
        return PathBuf::from(dir).join("sightline").join("reach");
    }
    if let Some(home) = non_empty("HOME") {
        return PathBuf::from(home)
            .join(".cache")
            .join("sightline")
            .join("reach");
    }
    std::env::temp_dir().join("sightline-reach")
}

/// The cached map's file name for a chain and build configuration.
pub fn file_name(chain: &ChainId, config: &BuildConfig) -> String {
    let robot: String = chain
        .robot_name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect();
    format!("{robot}-{:016x}-{:016x}.slreach", chain.hash, config.hash())
}

/// The cached map's path in `cache_dir` (default: [`default_cache_dir`]).
pub fn cached_path(cache_dir: Option<&Path>, chain: &ChainId, config: &BuildConfig) -> PathBuf {
    cache_dir
        .map(Path::to_owned)
        .unwrap_or_else(default_cache_dir)
        .join(file_name(chain, config))
}

/// The map a process reads: the file at `path` when given (an error if it was built for
/// another robot or chain), else the cached map of `chain` under the default build
/// configuration, built on first use and cached ([`load_or_build`]).
pub fn load_map(
    model: &RobotModel,
    chain: &ChainId,
    path: Option<&Path>,
    progress: Progress,
) -> Result<ReachabilityMap, ReachError> {
    match path {
        Some(path) => ReachabilityMap::load(path, Some(chain)),
        None => load_or_build(None, model, chain, &BuildConfig::default(), progress),
    }
}

/// The cached map for `chain` and `config`, built (and cached) if there is none or the
/// cached file is unreadable or for something else. `model` must be the model `chain`
/// was made from.
pub fn load_or_build(
    cache_dir: Option<&Path>,
    model: &RobotModel,
    chain: &ChainId,
    config: &BuildConfig,
    progress: Progress,
) -> Result<ReachabilityMap, ReachError> {
    let path = cached_path(cache_dir, chain, config);
    if path.is_file() {
        match ReachabilityMap::load(&path, Some(chain)) {
            Ok(map) if map.build_hash() == config.hash() => return Ok(map),
            // Unreadable, or built from something else: build it again below.
            Ok(_) | Err(_) => {}
        }
    }
    let (map, _report) = build(model, chain.clone(), config, progress)?;
    map.save(&path)?;
    Ok(map)
}
