//! The groups a server holds: creation under the limits, lookup, close, and reclamation of idle
//! groups. All state that a request can change lives here.

use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use parking_lot::Mutex;
use uavdc_sim::{Autoreset, ScenarioConfig, StepBatch, VecEnv, World};

use crate::config::Limits;
use crate::error::ServiceError;

/// An upper bound on the encoded size of a step reply: observations twice (every lane may finish
/// and send its final observation), per-lane scalars and metrics, and with infos two per lane
/// (after the step and at the episode end).
pub fn step_reply_bytes(lanes: usize, k: usize, with_info: bool) -> usize {
    let obs = 4 * (2 * k + 3) + 8;
    let base = lanes * (2 * obs + 160);
    let info = if with_info {
        lanes * 2 * (k * 8 + 128)
    } else {
        0
    };
    base + info + 64
}

/// One group and the buffers reused by its steps.
#[derive(Debug)]
pub struct Group {
    /// The lanes and their shared world.
    pub env: VecEnv,
    /// Step output, reused so the hot path does not allocate.
    pub batch: StepBatch,
    /// Reset output, reused.
    pub obs: Vec<f32>,
}

/// A registered group: the group behind its own lock, plus bookkeeping readable without it.
#[derive(Debug)]
pub struct Slot {
    /// The group; one request at a time steps it.
    pub group: Mutex<Group>,
    /// When a request last touched it, as milliseconds since the registry's epoch.
    last_used_ms: AtomicU64,
    /// Lanes held, for the server-wide lane limit.
    lanes: usize,
    /// K, readable without the group lock (to size work before taking it).
    pub num_nodes: usize,
}

/// All groups of one server.
#[derive(Debug)]
pub struct Registry {
    /// Live groups by id.
    groups: Mutex<HashMap<u64, Arc<Slot>>>,
    /// Next id to hand out; ids are never reused.
    next_id: AtomicU64,
    /// The limits every creation is checked against.
    limits: Limits,
    /// Origin of `Slot::last_used_ms`.
    epoch: Instant,
}

impl Registry {
    /// An empty registry enforcing `limits`.
    pub fn new(limits: Limits) -> Self {
        Self {
            groups: Mutex::new(HashMap::new()),
            next_id: AtomicU64::new(1),
            limits,
            epoch: Instant::now(),
        }
    }

    /// The limits in force.
    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    fn now_ms(&self) -> u64 {
        self.epoch.elapsed().as_millis() as u64
    }

    /// Checks a scenario and a lane count against the limits, before anything is built.
    pub fn check_limits(&self, cfg: &ScenarioConfig, num_lanes: u32) -> Result<(), ServiceError> {
        let l = &self.limits;
        if num_lanes == 0 {
            return Err(ServiceError::invalid("num_lanes", "must be >= 1, got 0"));
        }
        if num_lanes as usize > l.max_lanes {
            return Err(ServiceError::exhausted(
                "num_lanes",
                format!("{num_lanes} exceeds {} lanes per group", l.max_lanes),
                "--max-lanes",
            ));
        }
        let k = cfg.k();
        if k as usize > l.max_nodes {
            return Err(ServiceError::exhausted(
                "scenario.num_nodes",
                format!("K = {k} exceeds {} nodes", l.max_nodes),
                "--max-nodes",
            ));
        }
        if cfg.max_steps > l.max_steps {
            return Err(ServiceError::exhausted(
                "scenario.max_steps",
                format!(
                    "{} exceeds {} steps per episode",
                    cfg.max_steps, l.max_steps
                ),
                "--max-steps",
            ));
        }
        if cfg.area_side.is_finite() && cfg.area_side > l.max_area_side {
            return Err(ServiceError::exhausted(
                "scenario.area_side",
                format!("{} m exceeds {} m", cfg.area_side, l.max_area_side),
                "--max-area-side",
            ));
        }
        if step_reply_bytes(num_lanes as usize, k as usize, false) > l.max_message_bytes {
            return Err(ServiceError::exhausted(
                "num_lanes",
                format!(
                    "a step reply for {num_lanes} lanes at K = {k} could reach {} bytes, over {} bytes",
                    step_reply_bytes(num_lanes as usize, k as usize, false),
                    l.max_message_bytes
                ),
                "--max-message-bytes",
            ));
        }
        let buildings = cfg.building_count();
        if buildings > l.max_buildings as u64 {
            return Err(ServiceError::exhausted(
                "scenario",
                format!("{buildings} buildings exceed {}", l.max_buildings),
                "--max-buildings",
            ));
        }
        Ok(())
    }

    /// Validates and builds a group, and registers it; returns its id and slot.
    pub fn create(
        &self,
        cfg: ScenarioConfig,
        num_lanes: u32,
        autoreset: Autoreset,
    ) -> Result<(u64, Arc<Slot>), ServiceError> {
        self.check_limits(&cfg, num_lanes)?;
        cfg.validate()?;
        // Cheap checks against the current population before the (possibly costly) build.
        self.check_population(num_lanes as usize)?;
        let world = Arc::new(World::new(cfg)?);
        let num_nodes = world.num_nodes();
        let env = VecEnv::new(world, num_lanes as usize, autoreset);
        let slot = Arc::new(Slot {
            group: Mutex::new(Group {
                env,
                batch: StepBatch::default(),
                obs: Vec::new(),
            }),
            last_used_ms: AtomicU64::new(self.now_ms()),
            lanes: num_lanes as usize,
            num_nodes,
        });
        let mut groups = self.groups.lock();
        // Re-check under the lock: another creation may have raced this one.
        Self::population_ok(&self.limits, &groups, num_lanes as usize)?;
        let id = self.next_id.fetch_add(1, Ordering::Relaxed);
        groups.insert(id, slot.clone());
        Ok((id, slot))
    }

    fn check_population(&self, lanes: usize) -> Result<(), ServiceError> {
        Self::population_ok(&self.limits, &self.groups.lock(), lanes)
    }

    fn population_ok(
        limits: &Limits,
        groups: &HashMap<u64, Arc<Slot>>,
        lanes: usize,
    ) -> Result<(), ServiceError> {
        if groups.len() >= limits.max_groups {
            return Err(ServiceError::exhausted(
                "group",
                format!("the server already holds {} groups", groups.len()),
                "--max-groups",
            ));
        }
        let held: usize = groups.values().map(|s| s.lanes).sum();
        if held + lanes > limits.max_total_lanes {
            return Err(ServiceError::exhausted(
                "num_lanes",
                format!(
                    "{lanes} more lanes would exceed {} lanes in all ({held} held)",
                    limits.max_total_lanes
                ),
                "--max-total-lanes",
            ));
        }
        Ok(())
    }

    /// The slot of group `id`, marked as used now.
    pub fn get(&self, id: u64) -> Result<Arc<Slot>, ServiceError> {
        let slot = self
            .groups
            .lock()
            .get(&id)
            .cloned()
            .ok_or(ServiceError::NotFound(id))?;
        slot.last_used_ms.store(self.now_ms(), Ordering::Relaxed);
        Ok(slot)
    }

    /// Removes group `id`.
    pub fn close(&self, id: u64) -> Result<(), ServiceError> {
        self.groups
            .lock()
            .remove(&id)
            .map(drop)
            .ok_or(ServiceError::NotFound(id))
    }

    /// Removes every group idle for longer than `timeout`; returns their ids.
    pub fn reap_idle(&self, timeout: Duration) -> Vec<u64> {
        let now = self.now_ms();
        let limit = timeout.as_millis() as u64;
        let mut groups = self.groups.lock();
        let idle: Vec<u64> = groups
            .iter()
            .filter(|(_, s)| now.saturating_sub(s.last_used_ms.load(Ordering::Relaxed)) > limit)
            .map(|(&id, _)| id)
            .collect();
        for id in &idle {
            groups.remove(id);
        }
        idle
    }

    /// Number of live groups.
    pub fn len(&self) -> usize {
        self.groups.lock().len()
    }

    /// Whether no group is live.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small_limits() -> Limits {
        Limits {
            max_groups: 2,
            max_lanes: 8,
            max_total_lanes: 10,
            ..Limits::default()
        }
    }

    #[test]
    fn limits_are_enforced_and_closing_frees() {
        let r = Registry::new(small_limits());
        let cfg = ScenarioConfig::default();
        assert!(matches!(
            r.create(cfg.clone(), 9, Autoreset::SameStep),
            Err(ServiceError::Exhausted(_))
        ));
        let (a, _) = r.create(cfg.clone(), 8, Autoreset::SameStep).unwrap();
        let e = r.create(cfg.clone(), 3, Autoreset::SameStep).unwrap_err();
        assert!(e.to_string().contains("--max-total-lanes"), "{e}");
        let (_b, _) = r.create(cfg.clone(), 2, Autoreset::SameStep).unwrap();
        let e = r.create(cfg.clone(), 1, Autoreset::SameStep).unwrap_err();
        assert!(e.to_string().contains("--max-groups"), "{e}");
        r.close(a).unwrap();
        assert!(matches!(r.close(a), Err(ServiceError::NotFound(_))));
        r.create(cfg, 1, Autoreset::SameStep).unwrap();
        assert_eq!(r.len(), 2);
    }

    #[test]
    fn idle_groups_are_reaped() {
        let r = Registry::new(small_limits());
        let (a, _) = r
            .create(ScenarioConfig::default(), 1, Autoreset::SameStep)
            .unwrap();
        assert!(r.reap_idle(Duration::from_secs(60)).is_empty());
        std::thread::sleep(Duration::from_millis(30));
        assert_eq!(r.reap_idle(Duration::from_millis(10)), [a]);
        assert!(matches!(r.get(a), Err(ServiceError::NotFound(_))));
    }
}
