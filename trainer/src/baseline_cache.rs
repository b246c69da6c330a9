//! The planners' evaluations, cached: a planner is deterministic, so its evaluation on a
//! scenario's missions is flown once and read back after (the Oracle's paired one of every
//! `trainer eval`, `--baselines`, and the experiments' baselines at every sweep point).

use std::path::Path;

use serde::Serialize;
use sha2::{Digest, Sha256};

use crate::baselines::by_name;
use crate::checkpoint::write_atomic;
use crate::config::TrainConfig;
use crate::envs::Envs;
use crate::eval::{EvalReport, evaluate};
use crate::missions::Missions;

/// The version of the cached reports' format (raised when `EvalReport` changes meaning).
pub const CACHE_FORMAT: u32 = 1;

/// The key of a cached evaluation: 16 hex digits of the SHA-256 of `v` as JSON, the same in every
/// build (unlike `std`'s `DefaultHasher`, which may change between Rust releases).
pub fn cache_key(v: &impl Serialize) -> anyhow::Result<String> {
    let digest = Sha256::digest(serde_json::to_string(v)?.as_bytes());
    Ok(digest.iter().take(8).map(|b| format!("{b:02x}")).collect())
}

/// Baseline `name`'s evaluation on the missions `first_seed .. first_seed + count` of `cfg`'s
/// scenario: read from `cache` when these revisions of the simulator and the planners flew them
/// with these parameters before, else flown and stored there
/// (`<name>-<set>-<key>.json`, written atomically). Planners are deterministic, so a stored report
/// is the one a new evaluation would give.
pub fn cached_eval(
    cache: &Path,
    envs: &Envs,
    cfg: &TrainConfig,
    name: &str,
    first_seed: u64,
    count: u32,
) -> anyhow::Result<EvalReport> {
    let missions = Missions::of(first_seed, count);
    // The simulator's and the planners' revisions and the report's format too: the cache may be
    // shared by checkouts of other commits (~/.cache/uavdc), and a report of another simulator or
    // planner must not be read back.
    let k = cache_key(&(
        cfg.env_scenario(),
        &missions,
        name,
        &cfg.baselines,
        uavdc_planners::REVISION,
        uavdc_sim::REVISION,
        CACHE_FORMAT,
    ))?;
    let path = cache.join(format!("{name}-{}-{k}.json", missions.set));
    if let Ok(text) = std::fs::read_to_string(&path) {
        if let Ok(r) = serde_json::from_str::<EvalReport>(&text) {
            return Ok(r);
        }
        tracing::warn!(path = %path.display(), "unreadable cached evaluation: flying it again");
    }
    let scenario = uavdc_proto::convert::scenario_to_proto(&cfg.env_scenario(), true);
    let mut p = by_name(name, &cfg.baselines)?;
    let report = evaluate(envs, scenario, p.as_mut(), count, first_seed, true)?;
    // A cache that cannot be written (a read-only volume, no home) costs only the next run's time.
    let stored = std::fs::create_dir_all(cache)
        .map_err(anyhow::Error::from)
        .and_then(|()| write_atomic(&path, serde_json::to_string(&report)?.as_bytes()));
    if let Err(e) = stored {
        tracing::warn!(path = %path.display(), error = %e, "cannot cache the evaluation");
    }
    Ok(report)
}

/// Where `trainer eval` caches the planners' evaluations by default: `$XDG_CACHE_HOME/uavdc`, else
/// `~/.cache/uavdc`, else `.uavdc-cache` in the working directory.
pub fn default_cache_dir() -> std::path::PathBuf {
    let from = |v: &str| {
        std::env::var_os(v)
            .filter(|p| !p.is_empty())
            .map(std::path::PathBuf::from)
    };
    from("XDG_CACHE_HOME")
        .or_else(|| from("HOME").map(|h| h.join(".cache")))
        .map_or_else(|| ".uavdc-cache".into(), |c| c.join("uavdc"))
}
