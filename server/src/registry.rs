//! The groups a server holds: creation under the limits, lookup, close, and reclamation of idle
//! groups, the memory budget (`--max-memory`) with the estimate it counts, and the maps shared by
//! groups of identical scenarios. All state that a request can change lives here.
//!
//! **Shared maps.** A built [`World`] (the map, the LoS index, the nodes and every constant) is
//! immutable, so every group whose resolved scenario is identical (the same parameters and seeds,
//! or the same explicit map) steps on one copy: the registry keeps each live world in a
//! [`MapEntry`] found by its scenario, and a group holds its entry. The world is counted once
//! against the budget, in the entry; it is freed, and its bytes given back, when the last group
//! on it is dropped. Results are bit-identical to a group with its own copy, since lanes only read
//! the world. Two creations of one new scenario at once build it once: the second waits for the
//! first's build.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::hash::Hasher as _;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Weak};
use std::time::{Duration, Instant};

use parking_lot::Mutex;
use uavdc_sim::{Autoreset, Finished, Lane, ScenarioConfig, StepBatch, VecEnv, World};

use crate::config::{Limits, show_bytes};
use crate::error::ServiceError;

/// An upper bound on the encoded size of a step reply for `lanes` lanes of `cfg`: observations
/// twice (every lane may finish and send its final observation), per-lane scalars and metrics,
/// and with infos two per lane (after the step and at the episode end), each with its UAVs.
pub fn step_reply_bytes(lanes: usize, cfg: &ScenarioConfig, with_info: bool) -> usize {
    let (k, m) = (cfg.k() as usize, cfg.num_uavs as usize);
    let obs = 4 * cfg.obs_dim() + 8;
    let base = lanes * (2 * obs + 160);
    let info = if with_info {
        // Per UAV: six doubles, a flag and its share of the served nodes.
        lanes * 2 * (k * 8 + 128 + m * 80 + k * 6)
    } else {
        0
    };
    base + info + 64
}

/// The bytes a group of `num_lanes` lanes on the validated scenario `cfg` will hold, computed
/// before anything is built; what the memory budget (`--max-memory`) counts.
///
/// - the world ([`World::estimated_bytes`]): every copy of the buildings (40 bytes each, twice
///   for a lattice, three times for an explicit map), the LoS grid's offsets (4 bytes per cell)
///   and indices (4 bytes per building and cell it touches), the nodes;
/// - the lanes ([`Lane::estimated_bytes`]): about 19 bytes per node and lane plus the lane's
///   struct;
/// - the buffers a step and a reset keep: two observation arrays (reset and step, 4 bytes per
///   value, 2K + 3 values per lane), rewards and flags, and room for every lane's episode end
///   (lanes reset together also end together);
/// - one step reply being sent ([`step_reply_bytes`] without infos).
///
/// Buffers of steps with infos (`want_info`) are not counted; they are bounded by
/// `--max-message-bytes`. Neither are the temporaries of the build. The world and lane parts equal,
/// byte for byte, what the built group's buffers hold (tested in the core).
///
/// This is what a group costs alone; a group on a scenario whose world is already live adds only
/// [`GroupEstimate::without_world`] (see the module docs).
///
/// Calibration against the VmRSS of a real `env-server` (debug build, jemalloc; the test
/// `the_estimate_tracks_the_measured_rss_of_large_groups` in `tests/integration/memory.rs`, three
/// groups per shape on distinct seeds, each reset and stepped once): on the 41 km city
/// (242 064 buildings) with K = 1000 and 64 lanes the estimate is 25.2 MB (world 21.3 MB) and the
/// RSS grew by 0.97 times that per group; with 256 lanes at K = 1000 on 1 km it is 15.4 MB and the
/// RSS grew by 0.84–0.88 times that (the estimate counts every lane ending in one step and a reply
/// in flight). The test holds the ratio within [0.5, 2].
pub fn estimate_group(cfg: &ScenarioConfig, num_lanes: u32) -> GroupEstimate {
    let lanes = u64::from(num_lanes);
    let k = cfg.k() as usize;
    let obs = (cfg.obs_dim() * size_of::<f32>()) as u64;
    let world = World::estimated_bytes(cfg) + ARC_HEADER;
    let lane_state = lanes * Lane::estimated_bytes(k, cfg.num_uavs as usize);
    // Per lane: the reset and the step observations; reward, terminated, truncated; an episode
    // end with its final observation.
    let per_lane_buffers = 2 * obs
        + (size_of::<f64>() + 2 * size_of::<bool>()) as u64
        + size_of::<Finished>() as u64
        + obs;
    let buffers = lanes * per_lane_buffers + (size_of::<Slot>() as u64 + ARC_HEADER);
    let reply = step_reply_bytes(num_lanes as usize, cfg, false) as u64;
    GroupEstimate {
        world,
        lanes: lane_state,
        buffers,
        reply,
    }
}

/// The two reference counts in front of an `Arc`'s value.
const ARC_HEADER: u64 = 2 * size_of::<usize>() as u64;

/// What [`estimate_group`] counts, in bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GroupEstimate {
    /// The world: map, LoS grid, nodes. Taken once per live map: a group on a scenario whose
    /// world is already live (see the module docs) adds only the other parts.
    pub world: u64,
    /// The lanes' states.
    pub lanes: u64,
    /// Observation, reward and episode-end buffers kept between calls, and the group's slot.
    pub buffers: u64,
    /// One step reply being encoded and sent.
    pub reply: u64,
}

impl GroupEstimate {
    /// The whole estimate.
    pub fn total(&self) -> u64 {
        self.world + self.lanes + self.buffers + self.reply
    }

    /// What a group adds on a world that is already live: everything but the world.
    pub fn without_world(&self) -> u64 {
        self.lanes + self.buffers + self.reply
    }
}

/// A group's share of the memory budget: taken before the group is built, given back when the
/// group is dropped (closed, reclaimed, its stream ended, or its creation failed).
#[derive(Debug)]
pub struct Reservation {
    bytes: u64,
    live: Arc<AtomicU64>,
}

impl Reservation {
    /// The bytes reserved.
    pub fn bytes(&self) -> u64 {
        self.bytes
    }

    /// Moves `bytes` of this reservation into a reservation of their own (all of it if it holds
    /// less).
    fn split_off(&mut self, bytes: u64) -> Reservation {
        let bytes = bytes.min(self.bytes);
        self.bytes -= bytes;
        Reservation {
            bytes,
            live: self.live.clone(),
        }
    }
}

/// A world shared by every group on its scenario, with the world's share of the memory budget;
/// both go when the last group holding the entry is dropped.
#[derive(Debug, Default)]
pub struct MapEntry {
    /// Empty until built; the lock is held during the build, so that a creation of the same
    /// scenario waits for it instead of building another copy.
    built: Mutex<Option<BuiltMap>>,
}

#[derive(Debug)]
struct BuiltMap {
    world: Arc<World>,
    /// [`GroupEstimate::world`], given back when the entry is dropped.
    _memory: Reservation,
}

/// The resolved form of a validated scenario, so that scenarios that build the same world compare
/// equal: K and the boundary penalty filled in (the world computes both from these anyway).
fn resolve(mut cfg: ScenarioConfig) -> ScenarioConfig {
    cfg.num_nodes = Some(cfg.k());
    cfg.boundary_penalty = Some(cfg.boundary_penalty());
    cfg
}

/// The key of a resolved scenario in the map cache: a hash of its `Debug` text, which writes every
/// parameter, every float exactly (shortest round-trip, the sign of zero included) and the
/// explicit map; streamed, so a large explicit map is not copied. A hit is confirmed by
/// comparing the scenarios themselves.
fn scenario_key(cfg: &ScenarioConfig) -> u64 {
    struct HashWriter(std::hash::DefaultHasher);
    impl std::fmt::Write for HashWriter {
        fn write_str(&mut self, s: &str) -> std::fmt::Result {
            self.0.write(s.as_bytes());
            Ok(())
        }
    }
    let mut h = HashWriter(std::hash::DefaultHasher::new());
    // Writing into a hasher cannot fail.
    let _ = write!(h, "{cfg:?}");
    h.0.finish()
}

impl Drop for Reservation {
    fn drop(&mut self) {
        self.live.fetch_sub(self.bytes, Ordering::AcqRel);
    }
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
    /// Its share of the memory budget (lanes, buffers, reply), given back when the slot is
    /// dropped: when it is closed and no call still uses it.
    pub memory: Reservation,
    /// What its creation added to the live estimate: [`Slot::memory`], plus the world when this
    /// group built it (a group on a map already live shares it and does not pay for it again).
    /// Reported as `estimated_bytes`.
    pub estimated_bytes: u64,
    /// The world it shares with every group on the same scenario (declared after `group`, so it
    /// is dropped after the lanes that read it).
    _map: Arc<MapEntry>,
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
    /// The estimated bytes of every group built or being built (see [`estimate_group`]).
    live_bytes: Arc<AtomicU64>,
    /// The live worlds by [`scenario_key`] (see the module docs); dead entries are pruned at the
    /// next creation.
    maps: Mutex<HashMap<u64, Weak<MapEntry>>>,
}

impl Registry {
    /// An empty registry enforcing `limits`.
    pub fn new(limits: Limits) -> Self {
        Self {
            groups: Mutex::new(HashMap::new()),
            next_id: AtomicU64::new(1),
            limits,
            epoch: Instant::now(),
            live_bytes: Arc::new(AtomicU64::new(0)),
            maps: Mutex::new(HashMap::new()),
        }
    }

    /// Live shared worlds (maps): one per distinct scenario of the live groups.
    pub fn live_maps(&self) -> usize {
        self.maps
            .lock()
            .values()
            .filter(|w| w.strong_count() > 0)
            .count()
    }

    /// The estimated bytes all live groups (and those being built) hold.
    pub fn live_bytes(&self) -> u64 {
        self.live_bytes.load(Ordering::Acquire)
    }

    /// Takes `bytes` (the whole `estimate`, or without its world when `shared`) from the budget
    /// (`--max-memory`), atomically with every other creation, or says how far over the budget it
    /// would go. Nothing changes on refusal.
    fn reserve(&self, estimate: &GroupEstimate, shared: bool) -> Result<Reservation, ServiceError> {
        let bytes = if shared {
            estimate.without_world()
        } else {
            estimate.total()
        };
        let budget = self.limits.max_memory.unwrap_or(u64::MAX);
        let taken = self
            .live_bytes
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |live| {
                live.checked_add(bytes).filter(|&total| total <= budget)
            });
        match taken {
            Ok(_) => Ok(Reservation {
                bytes,
                live: self.live_bytes.clone(),
            }),
            Err(live) => {
                let world = if shared {
                    "shared, already counted".to_owned()
                } else {
                    estimate.world.to_string()
                };
                Err(ServiceError::exhausted(
                    "group",
                    format!(
                        "the group would hold an estimated {} (world {world}, lanes {}, buffers {}, reply {}); with the {} the live groups hold that exceeds the memory budget of {}",
                        show_bytes(bytes),
                        estimate.lanes,
                        estimate.buffers,
                        estimate.reply,
                        show_bytes(live),
                        show_bytes(budget),
                    ),
                    "--max-memory",
                ))
            }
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
        if cfg.num_uavs as usize > l.max_uavs {
            return Err(ServiceError::exhausted(
                "scenario.num_uavs",
                format!("M = {} exceeds {} UAVs per lane", cfg.num_uavs, l.max_uavs),
                "--max-uavs",
            ));
        }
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
        if step_reply_bytes(num_lanes as usize, cfg, false) > l.max_message_bytes {
            return Err(ServiceError::exhausted(
                "num_lanes",
                format!(
                    "a step reply for {num_lanes} lanes at K = {k} could reach {} bytes, over {} bytes",
                    step_reply_bytes(num_lanes as usize, cfg, false),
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

    /// Validates and builds a group, and registers it; returns its id and slot. A scenario whose
    /// world is live is not built again: the group shares it (see the module docs).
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
        let estimate = estimate_group(&cfg, num_lanes);
        let cfg = resolve(cfg);
        let entry = self.map_entry(scenario_key(&cfg));
        // Held while building: a creation of the same scenario waits here, then shares.
        let mut built = entry.built.lock();
        let live = built
            .as_ref()
            .filter(|b| b.world.cfg == cfg)
            .map(|b| b.world.clone());
        // A hash collision with another live scenario (not seen in practice) builds a world of
        // its own, outside the cache.
        let collided = live.is_none() && built.is_some();
        let (world, memory, map, estimated_bytes) = match live {
            Some(world) => {
                let memory = self.reserve(&estimate, true)?;
                let bytes = memory.bytes();
                drop(built);
                (world, memory, entry, bytes)
            }
            None => {
                // The budget is taken before the build (which is where the memory goes) and
                // given back if anything below fails.
                let mut memory = self.reserve(&estimate, false)?;
                let bytes = memory.bytes();
                let world_memory = memory.split_off(estimate.world);
                let world = Arc::new(World::new(cfg)?);
                let map = BuiltMap {
                    world: world.clone(),
                    _memory: world_memory,
                };
                let entry = if collided {
                    drop(built);
                    Arc::new(MapEntry {
                        built: Mutex::new(Some(map)),
                    })
                } else {
                    *built = Some(map);
                    drop(built);
                    entry
                };
                (world, memory, entry, bytes)
            }
        };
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
            memory,
            estimated_bytes,
            _map: map,
        });
        let mut groups = self.groups.lock();
        // Re-check under the lock: another creation may have raced this one.
        Self::population_ok(&self.limits, &groups, num_lanes as usize)?;
        let id = self.next_id.fetch_add(1, Ordering::Relaxed);
        groups.insert(id, slot.clone());
        Ok((id, slot))
    }

    /// The live map entry of scenario `key`, or a new empty one registered under it; prunes the
    /// entries whose last group has gone.
    fn map_entry(&self, key: u64) -> Arc<MapEntry> {
        let mut maps = self.maps.lock();
        maps.retain(|_, w| w.strong_count() > 0);
        if let Some(entry) = maps.get(&key).and_then(Weak::upgrade) {
            return entry;
        }
        let entry = Arc::new(MapEntry::default());
        maps.insert(key, Arc::downgrade(&entry));
        entry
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

    /// Lanes of the live groups.
    pub fn live_lanes(&self) -> usize {
        self.groups.lock().values().map(|s| s.lanes).sum()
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
    fn the_memory_budget_is_taken_before_the_build_and_given_back_when_the_group_goes() {
        // Distinct scenario seeds: each group builds a world of its own.
        let cfg = |seed| ScenarioConfig {
            num_nodes: Some(40),
            scenario_seed: seed,
            ..ScenarioConfig::default()
        };
        let e = estimate_group(&cfg(0), 4).total();
        let r = Registry::new(Limits {
            max_memory: Some(2 * e + e / 2),
            ..Limits::default()
        });
        let (a, slot_a) = r.create(cfg(1), 4, Autoreset::SameStep).unwrap();
        assert_eq!(slot_a.estimated_bytes, e);
        r.create(cfg(2), 4, Autoreset::SameStep).unwrap();
        assert_eq!((r.live_bytes(), r.live_maps()), (2 * e, 2));
        let err = r.create(cfg(3), 4, Autoreset::SameStep).unwrap_err();
        assert!(matches!(err, ServiceError::Exhausted(_)), "{err}");
        let msg = err.to_string();
        assert!(
            msg.contains("--max-memory") && msg.contains(&format!("estimated {e} bytes")),
            "{msg}"
        );
        assert_eq!((r.len(), r.live_bytes(), r.live_maps()), (2, 2 * e, 2));
        // A scenario refused before the build takes nothing.
        let bad = ScenarioConfig {
            altitude: -1.0,
            ..cfg(4)
        };
        r.create(bad, 1, Autoreset::SameStep).unwrap_err();
        assert_eq!(r.live_bytes(), 2 * e);
        // A closed group that a call still uses keeps its share until that call lets it go.
        r.close(a).unwrap();
        assert_eq!(r.live_bytes(), 2 * e);
        drop(slot_a);
        assert_eq!((r.live_bytes(), r.live_maps()), (e, 1));
        r.create(cfg(1), 4, Autoreset::SameStep).unwrap();
        assert_eq!(r.live_bytes(), 2 * e);
        std::thread::sleep(Duration::from_millis(30));
        assert_eq!(r.reap_idle(Duration::from_millis(10)).len(), 2);
        assert_eq!((r.live_bytes(), r.live_maps()), (0, 0));
    }

    #[test]
    fn identical_scenarios_share_one_world_counted_once_until_the_last_group_goes() {
        let cfg = ScenarioConfig {
            area_side: 3000.0,
            num_nodes: Some(60),
            ..ScenarioConfig::default()
        };
        let est = estimate_group(&cfg, 3);
        let r = Registry::new(Limits::default());
        let (a, slot_a) = r.create(cfg.clone(), 3, Autoreset::SameStep).unwrap();
        // The same scenario, K written out instead of defaulted, and another lane count.
        let same = ScenarioConfig {
            boundary_penalty: Some(cfg.boundary_penalty()),
            ..cfg.clone()
        };
        let (b, slot_b) = r.create(same, 3, Autoreset::SameStep).unwrap();
        assert!(Arc::ptr_eq(
            slot_a.group.lock().env.world(),
            slot_b.group.lock().env.world()
        ));
        assert_eq!(slot_a.estimated_bytes, est.total());
        assert_eq!(slot_b.estimated_bytes, est.without_world());
        assert_eq!(r.live_maps(), 1);
        assert_eq!(r.live_bytes(), est.total() + est.without_world());
        // Another seed is another world.
        let other = ScenarioConfig {
            scenario_seed: 9,
            ..cfg.clone()
        };
        let (c, slot_c) = r.create(other, 3, Autoreset::SameStep).unwrap();
        assert!(!Arc::ptr_eq(
            slot_a.group.lock().env.world(),
            slot_c.group.lock().env.world()
        ));
        assert_eq!(slot_c.estimated_bytes, est.total());
        assert_eq!(r.live_maps(), 2);
        drop((slot_a, slot_b, slot_c));
        // The builder closes first: the world stays, counted, for the group still on it (which,
        // with it, now holds what one unshared group does).
        r.close(a).unwrap();
        assert_eq!(r.live_bytes(), 2 * est.total());
        assert_eq!(r.live_maps(), 2);
        r.close(c).unwrap();
        assert_eq!((r.live_bytes(), r.live_maps()), (est.total(), 1));
        r.close(b).unwrap();
        assert_eq!((r.live_bytes(), r.live_maps()), (0, 0));
        // Built again after it was freed, and paid for again.
        let (_, slot) = r.create(cfg, 3, Autoreset::SameStep).unwrap();
        assert_eq!(slot.estimated_bytes, est.total());
    }

    #[test]
    fn a_shared_world_steps_exactly_like_an_own_one() {
        let cfg = ScenarioConfig {
            num_nodes: Some(30),
            ..ScenarioConfig::default()
        };
        let r = Registry::new(Limits::default());
        let (_, shared_a) = r.create(cfg.clone(), 2, Autoreset::SameStep).unwrap();
        let (_, shared_b) = r.create(cfg.clone(), 2, Autoreset::SameStep).unwrap();
        let mut own = VecEnv::new(Arc::new(World::new(cfg).unwrap()), 2, Autoreset::SameStep);
        let run = |env: &mut VecEnv| {
            let mut obs = Vec::new();
            env.reset(None, &[5, 6], &mut obs, None).unwrap();
            let mut out = StepBatch::default();
            let mut trace = Vec::new();
            for i in 0..40 {
                let a = [0.3 * i as f32, 20.0, -0.2 * i as f32, 25.0];
                env.step(&a, &mut out, false).unwrap();
                trace.extend(out.obs.iter().map(|v| u64::from(v.to_bits())));
                trace.extend(out.rewards.iter().map(|v| v.to_bits()));
            }
            trace
        };
        let want = run(&mut own);
        assert_eq!(run(&mut shared_a.group.lock().env), want);
        assert_eq!(run(&mut shared_b.group.lock().env), want);
    }

    #[test]
    fn concurrent_creations_of_one_new_scenario_build_it_once() {
        let cfg = ScenarioConfig {
            area_side: 4000.0,
            num_nodes: Some(50),
            ..ScenarioConfig::default()
        };
        let est = estimate_group(&cfg, 1);
        let r = Registry::new(Limits::default());
        let slots: Vec<Arc<Slot>> = std::thread::scope(|s| {
            let handles: Vec<_> = (0..4)
                .map(|_| s.spawn(|| r.create(cfg.clone(), 1, Autoreset::SameStep).unwrap().1))
                .collect();
            handles.into_iter().map(|h| h.join().unwrap()).collect()
        });
        assert_eq!(r.live_maps(), 1);
        assert_eq!(r.live_bytes(), est.world + 4 * est.without_world());
        let full = slots
            .iter()
            .filter(|s| s.estimated_bytes == est.total())
            .count();
        assert_eq!(full, 1);
    }

    #[test]
    fn estimates_grow_with_the_map_the_nodes_and_the_lanes() {
        let base = ScenarioConfig::default();
        let e = |cfg: &ScenarioConfig, lanes| estimate_group(cfg, lanes).total();
        let wider = ScenarioConfig {
            area_side: 4000.0,
            ..base.clone()
        };
        let more_nodes = ScenarioConfig {
            num_nodes: Some(500),
            ..base.clone()
        };
        assert!(e(&wider, 1) > 10 * e(&base, 1));
        assert!(e(&more_nodes, 1) > 2 * e(&base, 1));
        let one = estimate_group(&more_nodes, 1);
        let many = estimate_group(&more_nodes, 100);
        assert_eq!(one.world, many.world);
        assert_eq!(many.lanes, 100 * one.lanes);
        assert!(many.buffers > 99 * one.buffers / 2 && many.reply > 99 * one.reply / 2);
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
