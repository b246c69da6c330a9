//! The baselines of MODEL §6 (and their fleet versions, §8) as evaluation policies: the planners
//! of `uavdc-planners`, each built from its group's Describe reply once the evaluation has
//! connected ([`Policy::bind`]), so that it plans on the map and the observation layout the
//! server describes.

use std::path::Path;

use serde::Serialize;
use sha2::{Digest, Sha256};
use uavdc_planners::{Planner, Scene};
use uavdc_proto::v1 as pb;

use crate::checkpoint::write_atomic;
use crate::config::TrainConfig;
use crate::envs::Envs;
use crate::eval::{EvalReport, Policy, evaluate};
use crate::missions::Missions;

pub use uavdc_planners::{BaselineConfig, NAMES};

/// A planner as an evaluation policy; it plans once bound to its group.
#[derive(Debug)]
pub struct Baseline {
    name: &'static str,
    cfg: BaselineConfig,
    planner: Option<Box<dyn Planner>>,
}

impl Policy for Baseline {
    fn name(&self) -> String {
        self.name.into()
    }

    fn bind(&mut self, described: &pb::DescribeResponse) -> anyhow::Result<()> {
        let scene = Scene::from_describe(described)?;
        self.planner = Some(uavdc_planners::by_name(self.name, &scene, &self.cfg)?);
        Ok(())
    }

    fn start_episode(&mut self, lane: usize, obs: &[f32]) {
        self.planner_mut().start_episode(lane, obs);
    }

    fn actions(&mut self, lanes: &[usize], obs: &[f32]) -> Vec<Vec<f32>> {
        self.planner_mut().actions(lanes, obs)
    }
}

impl Baseline {
    fn planner_mut(&mut self) -> &mut dyn Planner {
        match &mut self.planner {
            Some(p) => p.as_mut(),
            None => panic!(
                "the {} baseline acts only once bound to its group (Policy::bind, which evaluate calls)",
                self.name
            ),
        }
    }
}

/// A baseline by name (one of [`NAMES`]); an unknown name is an error naming them.
pub fn by_name(name: &str, b: &BaselineConfig) -> anyhow::Result<Box<dyn Policy>> {
    Ok(Box::new(Baseline {
        name: uavdc_planners::check_name(name)?,
        cfg: b.clone(),
        planner: None,
    }))
}

/// The key of a cached evaluation: 16 hex digits of the SHA-256 of `v` as JSON, the same in every
/// build (unlike `std`'s `DefaultHasher`, which may change between Rust releases).
pub fn cache_key(v: &impl Serialize) -> anyhow::Result<String> {
    let digest = Sha256::digest(serde_json::to_string(v)?.as_bytes());
    Ok(digest.iter().take(8).map(|b| format!("{b:02x}")).collect())
}

/// Baseline `name`'s evaluation on the missions `first_seed .. first_seed + count` of `cfg`'s
/// scenario: read from `cache` when this build of the trainer (its commit) and revision of the
/// planners flew them with these parameters before, else flown and stored there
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
    // The build too: a change to the simulator or to the report's format must not be read back
    // from a report of an older one (the cache may be shared by checkouts: ~/.cache/uavdc).
    let k = cache_key(&(
        cfg.env_scenario(),
        &missions,
        name,
        &cfg.baselines,
        uavdc_planners::REVISION,
        crate::COMMIT,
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
