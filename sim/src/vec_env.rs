//! A group of N lanes on one world, stepped with one call, with a declared autoreset rule.
//!
//! **Autoreset (same step).** When a lane's episode ends (terminated or truncated) in a step, that
//! step's reward and flags belong to the ending step, its final observation and metrics are
//! returned in [`StepBatch::finished`], and the lane is reset at once with
//! [`next_episode_seed`] of the seed that ended, so `obs` already holds its next first observation.
//! With [`Autoreset::Disabled`] the lane stays done and must be reset explicitly.

use std::sync::Arc;

use crate::env::{EpisodeMetrics, Lane, LaneStatus, StepInfo};
use crate::error::SimError;
use crate::world::World;

/// What happens to a lane whose episode ended.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Autoreset {
    /// Restart it in the step that ended it (see the module docs).
    #[default]
    SameStep,
    /// Leave it done until it is reset.
    Disabled,
}

/// The seed of the episode after the one seeded `seed`: SplitMix64's finaliser of
/// `seed + 0x9E3779B97F4A7C15`. Distinct lanes seeded `s, s+1, …` never share later seeds in
/// practice, unlike `seed + 1`.
pub fn next_episode_seed(seed: u64) -> u64 {
    let mut z = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The end of one lane's episode within a step.
#[derive(Clone, Debug, PartialEq)]
pub struct Finished {
    /// Which lane.
    pub lane: u32,
    /// Its last observation, before any autoreset.
    pub final_obs: Vec<f32>,
    /// The episode's metrics.
    pub metrics: EpisodeMetrics,
    /// The seed of the episode that ended.
    pub seed: u64,
    /// The seed the lane restarted with (equal to `seed` when autoreset is disabled).
    pub next_seed: u64,
    /// The info of the final step, when infos were requested.
    pub final_info: Option<StepInfo>,
}

/// The results of one batched step; reused between steps to avoid allocation.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StepBatch {
    /// `[lane][obs_dim]`, row-major.
    pub obs: Vec<f32>,
    /// Per lane.
    pub rewards: Vec<f64>,
    /// Per lane.
    pub terminated: Vec<bool>,
    /// Per lane.
    pub truncated: Vec<bool>,
    /// Lanes whose episode ended in this step.
    pub finished: Vec<Finished>,
    /// Per lane, after any autoreset; empty unless requested.
    pub infos: Vec<StepInfo>,
}

/// N lanes sharing one world.
#[derive(Clone, Debug)]
pub struct VecEnv {
    world: Arc<World>,
    lanes: Vec<Lane>,
    autoreset: Autoreset,
}

impl VecEnv {
    /// `num_lanes` fresh lanes on `world`.
    pub fn new(world: Arc<World>, num_lanes: usize, autoreset: Autoreset) -> Self {
        let lanes = (0..num_lanes).map(|_| Lane::new(&world)).collect();
        Self {
            world,
            lanes,
            autoreset,
        }
    }

    /// The shared world.
    pub fn world(&self) -> &Arc<World> {
        &self.world
    }

    /// The lanes' states.
    pub fn lanes(&self) -> &[Lane] {
        &self.lanes
    }

    /// Number of lanes.
    pub fn num_lanes(&self) -> usize {
        self.lanes.len()
    }

    /// The autoreset rule.
    pub fn autoreset(&self) -> Autoreset {
        self.autoreset
    }

    /// The lanes a request names (all lanes, in order, when `None`), checked: in range, no
    /// duplicates.
    fn resolve_lanes(&self, lanes: Option<&[u32]>) -> Result<Vec<usize>, SimError> {
        let n = self.lanes.len();
        let Some(list) = lanes else {
            return Ok((0..n).collect());
        };
        let mut seen = vec![false; n];
        list.iter()
            .enumerate()
            .map(|(i, &lane)| {
                let li = lane as usize;
                if li >= n {
                    return Err(SimError::invalid(
                        format!("lanes[{i}]"),
                        format!("lane {lane} does not exist (the group has {n} lanes)"),
                    ));
                }
                if std::mem::replace(&mut seen[li], true) {
                    return Err(SimError::invalid(
                        format!("lanes[{i}]"),
                        format!("lane {lane} is listed twice"),
                    ));
                }
                Ok(li)
            })
            .collect()
    }

    /// Resets `lanes` (all lanes when `None`) with one seed each, writing their observations in
    /// request order into `obs`. Validates everything first: on error nothing changes.
    pub fn reset(
        &mut self,
        lanes: Option<&[u32]>,
        seeds: &[u64],
        obs: &mut Vec<f32>,
        mut infos: Option<&mut Vec<StepInfo>>,
    ) -> Result<(), SimError> {
        let chosen = self.resolve_lanes(lanes)?;
        if seeds.len() != chosen.len() {
            return Err(SimError::invalid(
                "seeds",
                format!(
                    "expected one seed per reset lane ({}), got {}",
                    chosen.len(),
                    seeds.len()
                ),
            ));
        }
        let dim = self.world.obs_dim();
        obs.clear();
        obs.resize(chosen.len() * dim, 0.0);
        if let Some(i) = infos.as_deref_mut() {
            i.clear();
        }
        for (j, (&lane, &seed)) in chosen.iter().zip(seeds).enumerate() {
            let l = &mut self.lanes[lane];
            l.reset(&self.world, seed);
            l.write_obs(&self.world, &mut obs[j * dim..(j + 1) * dim]);
            if let Some(i) = infos.as_deref_mut() {
                i.push(l.info());
            }
        }
        Ok(())
    }

    /// One lane's action components, e.g. `[theta, v]`, as an error message lists them.
    fn action_names(&self) -> String {
        let names: Vec<String> = self
            .world
            .action_layout()
            .into_iter()
            .map(|(n, _, _)| n)
            .collect();
        format!("[{}]", names.join(", "))
    }

    /// Steps every lane with `actions` (one lane's [`World::action_layout`] per lane, row-major:
    /// `[theta, v]` in the paper's model).
    pub fn step(
        &mut self,
        actions: &[f32],
        out: &mut StepBatch,
        want_info: bool,
    ) -> Result<(), SimError> {
        self.step_lanes(None, actions, out, want_info)
    }

    /// Steps `lanes` (all lanes when `None`) with `actions` (one lane's action per listed lane,
    /// row-major); the other lanes are untouched and `out` follows the listed order. Validates
    /// everything first (lanes, count, finiteness, every stepped lane running): on error nothing
    /// changes.
    pub fn step_lanes(
        &mut self,
        lanes: Option<&[u32]>,
        actions: &[f32],
        out: &mut StepBatch,
        want_info: bool,
    ) -> Result<(), SimError> {
        let chosen = self.resolve_lanes(lanes)?;
        let n = chosen.len();
        let per = self.world.action_dim();
        if actions.len() != per * n {
            return Err(SimError::invalid(
                "actions",
                format!(
                    "expected {per} values ({}) per stepped lane, {} for {n} lanes, got {}",
                    self.action_names(),
                    per * n,
                    actions.len()
                ),
            ));
        }
        for (j, (a, &lane)) in actions.chunks_exact(per).zip(&chosen).enumerate() {
            if let Err(e) = self.world.check_action(a) {
                // The length is right here, so the error names a component.
                let i = e.index.unwrap_or(0);
                return Err(SimError::invalid(
                    format!("actions[{}]", j * per + i),
                    format!("{} of lane {lane} {}", e.component, e.problem),
                ));
            }
        }
        for &i in &chosen {
            match self.lanes[i].status() {
                LaneStatus::Running => {}
                LaneStatus::Fresh => {
                    return Err(SimError::FailedPrecondition(format!(
                        "lane {i} has not been reset: call Reset before Step"
                    )));
                }
                LaneStatus::Done => {
                    return Err(SimError::FailedPrecondition(format!(
                        "lane {i} has finished its episode and autoreset is disabled: reset it before stepping"
                    )));
                }
            }
        }
        let dim = self.world.obs_dim();
        out.obs.resize(n * dim, 0.0);
        out.rewards.clear();
        out.terminated.clear();
        out.truncated.clear();
        out.finished.clear();
        out.infos.clear();
        let w = &*self.world;
        for (j, (&i, a)) in chosen.iter().zip(actions.chunks_exact(per)).enumerate() {
            let l = &mut self.lanes[i];
            let r = l.step(w, a);
            out.rewards.push(r.reward);
            out.terminated.push(r.terminated);
            out.truncated.push(r.truncated);
            let slot = &mut out.obs[j * dim..(j + 1) * dim];
            l.write_obs(w, slot);
            if r.terminated || r.truncated {
                let seed = l.seed();
                let mut fin = Finished {
                    lane: i as u32,
                    final_obs: slot.to_vec(),
                    metrics: l.metrics(w),
                    seed,
                    next_seed: seed,
                    final_info: want_info.then(|| l.info()),
                };
                if self.autoreset == Autoreset::SameStep {
                    fin.next_seed = next_episode_seed(seed);
                    l.reset(w, fin.next_seed);
                    l.write_obs(w, slot);
                }
                out.finished.push(fin);
            }
            if want_info {
                out.infos.push(l.info());
            }
        }
        Ok(())
    }
}
