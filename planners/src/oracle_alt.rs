//! The yardstick of flight in three dimensions: the Oracle at the altitude it predicts fastest.

use crate::geometry::{Geometry, per_lane};
use crate::oracle::Oracle;
use crate::{BaselineConfig, Planner, Scene};

/// The Oracle that may choose its altitude (MODEL §8): with altitude control each UAV flies its
/// whole mission at one altitude of its choosing, the one at which its planned tour is predicted
/// fastest.
///
/// The candidate altitudes are the scenario's `altitude` (where every episode starts), `h_min`,
/// every `oracle_altitude_step` metres above it below `h_max`, and `h_max`. At each it is an
/// [`Oracle`] with that altitude's coverage (the scenario's exact LoS and the mean channel). At
/// the start of an episode the nodes are shared out as the Oracle shares them; then, for each
/// UAV, the Oracle of every candidate plans its covering tour from the UAV's start, and the UAV
/// takes the altitude whose tour is predicted to serve its nodes soonest
/// ([`Oracle::predicted_time`]: the steps' flight times and, at each step, the slowest
/// mean-channel upload of the nodes first covered there). A candidate must be faster by more
/// than a millisecond to be taken over the start altitude, then over the lower one.
///
/// It then flies as that altitude's Oracle (re-planning at every step), asking for that
/// altitude at every step: the UAV climbs or descends at the climb rate while it flies its
/// first legs, the climb's energy charged as the environment charges it. Without altitude
/// control the only candidate is the scenario's altitude: it flies as the Oracle, bit for bit.
#[derive(Debug)]
pub struct AltitudeOracle {
    geo: Geometry,
    /// One Oracle per candidate altitude; the scenario's altitude first.
    oracles: Vec<Oracle>,
    /// Per UAV ([`crate::geometry::Geometry::slot`]): the index of its chosen altitude.
    choice: Vec<usize>,
}

impl AltitudeOracle {
    /// An Oracle for every candidate altitude of `scene` ([`AltitudeOracle::candidates`]).
    pub fn new(scene: &Scene, b: &BaselineConfig) -> Self {
        let oracles = Self::candidates(scene, b)
            .into_iter()
            .map(|h| Oracle::at_altitude(scene, b, h))
            .collect();
        Self {
            geo: Geometry::new(scene),
            oracles,
            choice: Vec::new(),
        }
    }

    /// The altitudes it chooses from, m: the scenario's `altitude` first, then `h_min`, every
    /// `oracle_altitude_step` above it below `h_max`, and `h_max` (only `altitude` without
    /// altitude control).
    pub fn candidates(scene: &Scene, b: &BaselineConfig) -> Vec<f64> {
        let (world, cfg) = (&scene.world, &scene.world.cfg);
        let start = cfg.altitude;
        let mut hs = vec![start];
        if cfg.altitude_control {
            let (lo, hi) = world.altitude_range();
            let mut h = lo;
            // Ascending below h_max, then h_max; the start altitude is a candidate once.
            while h < hi - 1e-9 {
                if (h - start).abs() > 1e-9 {
                    hs.push(h);
                }
                h += b.oracle_altitude_step;
            }
            if (hi - start).abs() > 1e-9 {
                hs.push(hi);
            }
        }
        hs
    }

    /// The altitude each UAV of `lane` flies at (the start altitude before its first episode).
    pub fn altitudes(&self, lane: usize) -> Vec<f64> {
        let geo = &self.geo;
        (0..geo.uavs)
            .map(|u| {
                let c = self.choice.get(geo.slot(lane, u)).copied().unwrap_or(0);
                self.oracles[c].altitude
            })
            .collect()
    }
}

impl Planner for AltitudeOracle {
    fn name(&self) -> &'static str {
        crate::ORACLE_ALT
    }

    fn start_episode(&mut self, lane: usize, obs: &[f32]) {
        // One split of the nodes for every candidate (it does not depend on the altitude).
        let parts = self.oracles[0].split(obs);
        for o in &mut self.oracles {
            o.assign(lane, parts.clone());
        }
        let geo = &self.geo;
        geo.cover(&mut self.choice, lane, || 0);
        let (starts, _) = geo.read(obs);
        for (u, &start) in starts.iter().enumerate() {
            let slot = geo.slot(lane, u);
            let part = self.oracles[0].parts[slot].clone();
            let mut best = (f64::INFINITY, 0);
            let mut plans = Vec::with_capacity(self.oracles.len());
            for (c, o) in self.oracles.iter().enumerate() {
                let plan = o.plan(start, &part);
                let t = o.predicted_time(start, &plan, &part);
                if t < best.0 - 1e-3 {
                    best = (t, c);
                }
                plans.push(plan);
            }
            self.choice[slot] = best.1;
            // The chosen Oracle starts from the plan it was chosen by (it re-plans anyway).
            self.oracles[best.1].plans[slot] = plans.swap_remove(best.1);
        }
    }

    fn actions(&mut self, lanes: &[usize], obs: &[f32]) -> Vec<Vec<f32>> {
        if self.oracles.len() == 1 {
            return self.oracles[0].actions(lanes, obs);
        }
        let (geo, oracles, choice) = (&self.geo, &mut self.oracles, &mut self.choice);
        per_lane(lanes, obs, |lane, o| {
            let (pos, served) = geo.read(o);
            geo.cover(choice, lane, || 0);
            let k = served.len();
            let mut moves = Vec::with_capacity(pos.len());
            let mut alts = Vec::with_capacity(pos.len());
            for (u, &p) in pos.iter().enumerate() {
                let slot = geo.slot(lane, u);
                let oracle = &mut oracles[choice[slot]];
                // A lane that started no episode: every node is each UAV's.
                geo.cover(&mut oracle.plans, lane, Vec::new);
                geo.cover(&mut oracle.parts, lane, || (0..k).collect());
                moves.push(oracle.fly(slot, p, &served));
                alts.push(oracle.altitude as f32);
            }
            geo.action_at(&moves, &alts)
        })
    }
}

#[cfg(test)]
mod tests {
    use uavdc_sim::{Env, ScenarioConfig};

    use super::*;

    fn scene(altitude_control: bool, num_uavs: u32) -> (ScenarioConfig, Scene) {
        let cfg = ScenarioConfig {
            num_nodes: Some(25),
            altitude_control,
            num_uavs,
            ..ScenarioConfig::default()
        };
        (cfg.clone(), Scene::from_config(cfg).unwrap())
    }

    /// Flies `seed` with `p`, returning every action and whether the mission completed.
    fn fly(cfg: &ScenarioConfig, p: &mut dyn Planner, seed: u64) -> (Vec<Vec<f32>>, bool) {
        let mut env = Env::new(cfg.clone()).unwrap();
        let mut obs = env.reset(seed);
        p.start_episode(0, &obs);
        let mut actions = Vec::new();
        loop {
            let a = p.actions(&[0], &obs).remove(0);
            let out = env.step(&a).unwrap();
            actions.push(a);
            obs = env.obs();
            if out.terminated || out.truncated {
                return (actions, out.terminated);
            }
        }
    }

    /// Without altitude control its only candidate is the scenario's altitude, and it flies as
    /// the Oracle, action for action.
    #[test]
    fn without_altitude_control_it_is_the_oracle() {
        for m in [1, 2] {
            let (cfg, scene) = scene(false, m);
            let b = BaselineConfig::default();
            assert_eq!(AltitudeOracle::candidates(&scene, &b), vec![95.0]);
            let mut alt = AltitudeOracle::new(&scene, &b);
            let mut oracle = Oracle::new(&scene, &b);
            for seed in [1_000_000, 1_000_001] {
                assert_eq!(fly(&cfg, &mut alt, seed), fly(&cfg, &mut oracle, seed));
            }
        }
    }

    /// With altitude control: the candidates are the start altitude, then h_min to h_max; each
    /// UAV asks for one of them at every step, the one its plan was predicted fastest at, and the
    /// missions complete.
    #[test]
    fn with_altitude_control_each_uav_holds_the_altitude_it_predicts_fastest() {
        for m in [1, 2] {
            let (cfg, scene) = scene(true, m);
            let b = BaselineConfig::default();
            let (lo, hi) = scene.world.altitude_range();
            let hs = AltitudeOracle::candidates(&scene, &b);
            assert_eq!(hs[0], 95.0);
            assert_eq!((hs[1], *hs.last().unwrap()), (lo, hi));
            assert!(
                hs[1..]
                    .windows(2)
                    .all(|w| w[1] > w[0] && w[1] - w[0] <= 10.0 + 1e-9)
            );
            assert_eq!(hs.iter().filter(|&&h| h == 95.0).count(), 1);
            let mut p = AltitudeOracle::new(&scene, &b);
            let mut moved = 0;
            for seed in 1_000_000..1_000_004 {
                let (actions, done) = fly(&cfg, &mut p, seed);
                assert!(done, "M = {m}, seed {seed}: not completed");
                let chosen = p.altitudes(0);
                for (u, &h) in chosen.iter().enumerate() {
                    assert!(hs.contains(&h));
                    // Every step asks for the chosen altitude.
                    assert!(actions.iter().all(|a| a[3 * u + 2] == h as f32));
                    moved += usize::from(h != 95.0);
                    // Its plan is predicted no slower than the start altitude's.
                    let c = hs.iter().position(|&x| x == h).unwrap();
                    let mut env = Env::new(cfg.clone()).unwrap();
                    let obs = env.reset(seed);
                    let (starts, _) = p.geo.read(&obs);
                    let part = p.oracles[0].parts[u].clone();
                    let t =
                        |o: &Oracle| o.predicted_time(starts[u], &o.plan(starts[u], &part), &part);
                    assert!(t(&p.oracles[c]) <= t(&p.oracles[0]));
                }
            }
            // Not vacuous: some UAV left the start altitude.
            assert!(moved > 0, "M = {m}: every UAV kept 95 m");
        }
    }
}
