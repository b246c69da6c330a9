//! Evaluation by the paper's protocol: a policy flies `n` independent episodes (random starts from
//! seeds `seed, seed+1, …`), all lanes in parallel with autoreset off; mean ± std of the metrics.

use serde::{Deserialize, Serialize};
use uavdc_proto::layout::ObsLayout;
use uavdc_proto::v1 as pb;

use crate::envs::Envs;
use crate::missions::Missions;
use crate::stats::{self, Bootstrap, Estimate};
use uavdc_learner::td3::ActionMap;
use uavdc_learner::{Backend, Learner};

/// A policy that drives lanes: given the stepped lanes and their observations `[n][obs_dim]`,
/// one lane's action each (`[θ, v]` in the paper's model, every UAV's with a fleet).
pub trait Policy {
    /// A short name for reports.
    fn name(&self) -> String;
    /// Actions for `lanes` (global lane indices) from their observations.
    fn actions(&mut self, lanes: &[usize], obs: &[f32]) -> Vec<Vec<f32>>;
    /// A lane starts a new episode (map-aware planners reset their plan).
    fn start_episode(&mut self, _lane: usize, _obs: &[f32]) {}
    /// The evaluation has connected: `described` is its group's Describe reply (the scenario,
    /// the map, the spec), called once before the first episode starts. The planners are built
    /// here; a learned policy needs nothing of it.
    fn bind(&mut self, _described: &pb::DescribeResponse) -> anyhow::Result<()> {
        Ok(())
    }
}

/// The deterministic TD3 policy: π(s), no noise.
#[derive(Debug)]
pub struct Td3Policy {
    /// The trained actor (the fused backend's, or the reference's for a shared fleet actor).
    pub agent: Learner,
    /// How its outputs become the scenario's actions.
    pub map: ActionMap,
}

impl Policy for Td3Policy {
    fn name(&self) -> String {
        "td3".into()
    }

    fn actions(&mut self, lanes: &[usize], obs: &[f32]) -> Vec<Vec<f32>> {
        self.agent
            .act(obs, lanes.len())
            .chunks_exact(self.map.dim())
            .map(|a| self.map.apply(a))
            .collect()
    }
}

/// Mean and sample standard deviation.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MeanStd {
    /// Mean.
    pub mean: f64,
    /// Sample standard deviation (0 for one value).
    pub std: f64,
}

impl MeanStd {
    /// Of `v` (empty: zeros).
    pub fn of(v: &[f64]) -> Self {
        if v.is_empty() {
            return Self::default();
        }
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        let var = if v.len() > 1 {
            v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)
        } else {
            0.0
        };
        Self {
            mean,
            std: var.sqrt(),
        }
    }
}

/// One evaluation episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalEpisode {
    /// Episode seed.
    pub seed: u64,
    /// All nodes served.
    pub completed: bool,
    /// Steps.
    pub steps: u32,
    /// Mission time, s.
    pub completion_time: f64,
    /// Flight energy, J: propulsion while flying plus hovering (the model's bookkeeping).
    pub energy: f64,
    /// Propulsion energy while flying only (hover excluded), J.
    #[serde(default)]
    pub propulsion_energy: f64,
    /// Time spent hovering to collect data, s (completion time less steps × δ_ft).
    #[serde(default)]
    pub hover_time: f64,
    /// LoS service ratio.
    pub los_ratio: f64,
    /// Nodes served.
    pub served: u32,
    /// Return.
    pub episode_return: f64,
    /// The UAV's positions (start first), m, when trajectories were requested (the first UAV's
    /// with a fleet).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub trajectory: Vec<[f64; 2]>,
    /// With a fleet or altitude control, every UAV's `[x, y, h]` (start first), m, when
    /// trajectories were requested.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub uav_trajectories: Vec<Vec<[f64; 3]>>,
}

/// The report of one evaluation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    /// The policy.
    pub policy: String,
    /// Episodes run.
    pub episodes: usize,
    /// Completed / episodes.
    pub completion_rate: f64,
    /// Mission time, s (for an incomplete episode: its time at truncation).
    pub completion_time: MeanStd,
    /// Flight energy, J (flying plus hovering).
    pub energy: MeanStd,
    /// Propulsion energy while flying only, J.
    #[serde(default)]
    pub propulsion_energy: MeanStd,
    /// Share of the mission time spent hovering.
    #[serde(default)]
    pub hover_share: MeanStd,
    /// Steps.
    pub steps: MeanStd,
    /// LoS service ratio, over the episodes that served at least one node (the ratio of an episode
    /// that served none is undefined).
    pub los_ratio: MeanStd,
    /// Return.
    pub episode_return: MeanStd,
    /// Every episode.
    pub per_episode: Vec<EvalEpisode>,
    /// The missions flown (a named set or `custom`); absent in reports written before the sets.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub missions: Option<Missions>,
    /// Against the Oracle on the same missions ([`Paired`]); absent for the Oracle itself and in
    /// reports written without it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub versus_oracle: Option<Paired>,
}

/// How a missed mission enters every mean, ratio and profile: with its time when the step cap
/// ended it.
pub const MISSED_MISSION_RULE: &str =
    "a missed mission enters with its time when the step cap ended it";

/// A policy's evaluation against a reference's (the Oracle's) on the same missions: completion
/// with its Wilson 95 % interval, and the per-mission ratio of completion times, policy over
/// reference, with its interquartile mean (95 % bootstrap interval over the missions), median and
/// mean ([`MISSED_MISSION_RULE`] for missed missions, on either side).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Paired {
    /// The reference policy (`oracle`).
    pub reference: String,
    /// Missions completed.
    pub completed: usize,
    /// Missions flown.
    pub missions: usize,
    /// The completed fraction with its Wilson 95 % interval.
    pub completion: Estimate,
    /// The reference's completed missions.
    pub reference_completed: usize,
    /// Per mission (in seed order), the policy's completion time over the reference's.
    pub ratios: Vec<f64>,
    /// The ratios' interquartile mean with its 95 % bootstrap interval (over the missions: one
    /// policy is one trainer seed, so it says nothing of other seeds).
    pub ratio_iqm: Estimate,
    /// The ratios' median.
    pub ratio_median: f64,
    /// The ratios' mean.
    pub ratio_mean: f64,
    /// How a missed mission enters ([`MISSED_MISSION_RULE`]).
    pub rule: String,
}

impl Paired {
    /// `policy` against `reference`; an error unless both flew the same missions (the same
    /// episode seeds, in the same order).
    pub fn of(policy: &EvalReport, reference: &EvalReport) -> anyhow::Result<Self> {
        let seeds = |r: &EvalReport| r.per_episode.iter().map(|e| e.seed).collect::<Vec<_>>();
        let (a, b) = (seeds(policy), seeds(reference));
        if a != b {
            anyhow::bail!(
                "{} and {} flew different missions (seeds {:?}… against {:?}…): a paired ratio needs the same ones",
                policy.policy,
                reference.policy,
                &a[..a.len().min(3)],
                &b[..b.len().min(3)]
            );
        }
        let ratios: Vec<f64> = policy
            .per_episode
            .iter()
            .zip(&reference.per_episode)
            .map(|(p, r)| p.completion_time / r.completion_time.max(1e-9))
            .collect();
        let completed = policy.per_episode.iter().filter(|e| e.completed).count();
        Ok(Self {
            reference: reference.policy.clone(),
            completed,
            missions: ratios.len(),
            completion: stats::wilson(completed, ratios.len(), 1.96),
            reference_completed: reference.per_episode.iter().filter(|e| e.completed).count(),
            ratio_iqm: stats::iqm_estimate(&stats::Scores::pooled(&ratios), Bootstrap::default()),
            ratio_median: stats::median(&ratios),
            ratio_mean: stats::mean(&ratios),
            ratios,
            rule: MISSED_MISSION_RULE.to_owned(),
        })
    }

    /// Three lines for `trainer eval`.
    pub fn table(&self) -> String {
        format!(
            "  completed            {}/{} ({:.1}%; 95% interval {:.1}–{:.1}%); the {}: {}/{}\n  time / {}'s      IQM {} (95% bootstrap over the missions), median {:.3}, mean {:.3}\n                       ({})\n",
            self.completed,
            self.missions,
            100.0 * self.completion.point,
            100.0 * self.completion.lo,
            100.0 * self.completion.hi,
            self.reference,
            self.reference_completed,
            self.missions,
            self.reference,
            self.ratio_iqm.show(3),
            self.ratio_median,
            self.ratio_mean,
            self.rule
        )
    }
}

impl EvalReport {
    fn from_episodes(policy: String, eps: Vec<EvalEpisode>) -> Self {
        let col = |f: fn(&EvalEpisode) -> f64| MeanStd::of(&eps.iter().map(f).collect::<Vec<_>>());
        Self {
            policy,
            episodes: eps.len(),
            completion_rate: eps.iter().filter(|e| e.completed).count() as f64
                / eps.len().max(1) as f64,
            completion_time: col(|e| e.completion_time),
            energy: col(|e| e.energy),
            propulsion_energy: col(|e| e.propulsion_energy),
            hover_share: col(|e| e.hover_time / e.completion_time.max(1e-9)),
            steps: col(|e| f64::from(e.steps)),
            los_ratio: MeanStd::of(
                &eps.iter()
                    .filter(|e| e.served > 0)
                    .map(|e| e.los_ratio)
                    .collect::<Vec<_>>(),
            ),
            episode_return: col(|e| e.episode_return),
            per_episode: eps,
            missions: None,
            versus_oracle: None,
        }
    }

    /// The human-readable table printed by `trainer eval`.
    pub fn table(&self) -> String {
        let m = |x: MeanStd| format!("{:.2} ± {:.2}", x.mean, x.std);
        format!(
            "policy {} over {} episodes\n  completion rate      {}/{} ({:.0}%)\n  completion time [s]  {}\n  flight energy [kJ]   {} (flying only: {}; hovering {:.1}% of the time)\n  steps                {}\n  LoS service ratio    {}\n  return               {}\n",
            self.policy,
            self.episodes,
            (self.completion_rate * self.episodes as f64).round(),
            self.episodes,
            100.0 * self.completion_rate,
            m(self.completion_time),
            m(MeanStd {
                mean: self.energy.mean / 1e3,
                std: self.energy.std / 1e3
            }),
            m(MeanStd {
                mean: self.propulsion_energy.mean / 1e3,
                std: self.propulsion_energy.std / 1e3
            }),
            100.0 * self.hover_share.mean,
            m(self.steps),
            m(self.los_ratio),
            m(self.episode_return),
        )
    }
}

/// Evaluations of several policies on the same episodes, one row each, fastest first: completion,
/// time, energy (flying plus hovering, and flying only), the share of time hovering, steps, LoS
/// ratio, and each one's time against the first row's.
pub fn comparison(reports: &[&EvalReport]) -> String {
    let mut rows: Vec<&EvalReport> = reports.to_vec();
    let reference = rows.first().map_or(0.0, |r| r.completion_time.mean);
    rows.sort_by(|a, b| a.completion_time.mean.total_cmp(&b.completion_time.mean));
    let pm = |x: MeanStd, scale: f64| format!("{:.2} ± {:.2}", x.mean / scale, x.std / scale);
    let mut s = format!(
        "{:<8} {:>9} {:>20} {:>18} {:>18} {:>6} {:>13} {:>6} {:>8} {:>26}\n",
        "policy",
        "completed",
        "completion time [s]",
        "flight energy [kJ]",
        "flying only [kJ]",
        "hover",
        "steps",
        "LoS",
        "vs first",
        "over Oracle: IQM [95%]"
    );
    for r in rows {
        let done = (r.completion_rate * r.episodes as f64).round();
        s.push_str(&format!(
            "{:<8} {:>9} {:>20} {:>18} {:>18} {:>5.1}% {:>13} {:>6.3} {:>+7.1}% {:>26}\n",
            r.policy,
            format!("{done}/{}", r.episodes),
            pm(r.completion_time, 1.0),
            pm(r.energy, 1e3),
            pm(r.propulsion_energy, 1e3),
            100.0 * r.hover_share.mean,
            format!("{:.1} ± {:.1}", r.steps.mean, r.steps.std),
            r.los_ratio.mean,
            100.0 * (r.completion_time.mean / reference.max(1e-9) - 1.0),
            r.versus_oracle
                .as_ref()
                .map_or_else(|| "–".to_owned(), |p| p.ratio_iqm.show(3)),
        ));
    }
    s
}

/// Runs `policy` on `episodes` episodes of `scenario` seeded `seed..seed+episodes`.
pub fn evaluate(
    envs: &Envs,
    scenario: pb::Scenario,
    policy: &mut dyn Policy,
    episodes: u32,
    seed: u64,
    trajectories: bool,
) -> anyhow::Result<EvalReport> {
    let (mut pool, obs) = envs.connect(
        scenario,
        crate::envs::fresh_lanes(seed, u64::from(episodes)),
        pb::AutoresetMode::AutoresetDisabled,
    )?;
    let dim = pool.obs_dim();
    let reply = envs.rt.block_on(pool.describe())?;
    policy.bind(&reply)?;
    let layout = ObsLayout::from_spec(&pool.spec)?;
    let described = reply
        .scenario
        .ok_or_else(|| anyhow::anyhow!("Describe carried no scenario"))?;
    let area = described
        .area_side
        .ok_or_else(|| anyhow::anyhow!("Describe carried no area side"))?;
    let flight_time = described
        .flight_time
        .ok_or_else(|| anyhow::anyhow!("Describe carried no flight time"))?;
    // Hover power P(0) = P0 + P1 (MODEL §3).
    let hover_power = described
        .propulsion
        .and_then(|p| Some(p.blade_power? + p.induced_power?))
        .ok_or_else(|| anyhow::anyhow!("Describe carried no propulsion parameters"))?;
    let n = episodes as usize;
    let mut current = obs;
    let mut active: Vec<usize> = (0..n).collect();
    let mut done: Vec<Option<EvalEpisode>> = vec![None; n];
    // Positions are read back from the observation, each UAV's fields found by name in the
    // spec (MODEL §4, §8).
    let uavs = layout.uavs.len();
    let fixed_h = described.altitude.unwrap_or(0.0);
    let h_max = described.altitude_max.unwrap_or(fixed_h);
    let fleet = uavs > 1 || described.altitude_control.unwrap_or(false);
    let read = |o: &[f32]| -> Vec<[f64; 3]> {
        layout
            .uavs
            .iter()
            .enumerate()
            .map(|(m, u)| {
                let [x, y] = layout.position(o, m, area);
                [x, y, u.h.map_or(fixed_h, |i| f64::from(o[i]) * h_max)]
            })
            .collect()
    };
    let mut paths: Vec<Vec<Vec<[f64; 3]>>> = vec![Vec::new(); n];
    for (i, o) in current.chunks_exact(dim).enumerate() {
        policy.start_episode(i, o);
        if trajectories {
            paths[i].push(read(o));
        }
    }
    while !active.is_empty() {
        let acts = policy.actions(&active, &current);
        let out = envs.rt.block_on(pool.step(&active, &acts))?;
        if trajectories {
            for (j, &lane) in active.iter().enumerate() {
                paths[lane].push(read(&out.obs[j * dim..(j + 1) * dim]));
            }
        }
        for f in &out.finished {
            let m = &f.metrics;
            let hover_time = (m.completion_time - f64::from(m.steps) * flight_time).max(0.0);
            done[f.lane] = Some(EvalEpisode {
                seed: seed + f.lane as u64,
                completed: m.completed,
                steps: m.steps,
                completion_time: m.completion_time,
                energy: m.flight_energy,
                propulsion_energy: m.flight_energy - hover_power * hover_time,
                hover_time,
                los_ratio: m.los_service_ratio,
                served: m.served,
                episode_return: m.episode_return,
                trajectory: paths[f.lane].iter().map(|p| [p[0][0], p[0][1]]).collect(),
                uav_trajectories: if fleet {
                    (0..uavs)
                        .map(|u| paths[f.lane].iter().map(|p| p[u]).collect())
                        .collect()
                } else {
                    Vec::new()
                },
            });
            paths[f.lane].clear();
        }
        (active, current) = still_flying(&active, &out.obs, dim, |j| done[active[j]].is_none());
    }
    envs.rt.block_on(pool.close());
    let eps = done.into_iter().flatten().collect();
    let mut report = EvalReport::from_episodes(policy.name(), eps);
    report.missions = Some(Missions::of(seed, episodes));
    Ok(report)
}

/// The lanes of `active` still flying after a step (`flying(j)` for the j-th of them, in
/// order) and their observations, from the step's observations `obs` (`dim` values per stepped
/// lane).
pub(crate) fn still_flying(
    active: &[usize],
    obs: &[f32],
    dim: usize,
    flying: impl Fn(usize) -> bool,
) -> (Vec<usize>, Vec<f32>) {
    let keep: Vec<usize> = (0..active.len()).filter(|&j| flying(j)).collect();
    let current = keep
        .iter()
        .flat_map(|&j| obs[j * dim..(j + 1) * dim].to_vec())
        .collect();
    (keep.iter().map(|&j| active[j]).collect(), current)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn episode(seed: u64, completed: bool, time: f64) -> EvalEpisode {
        EvalEpisode {
            seed,
            completed,
            steps: 10,
            completion_time: time,
            energy: 0.0,
            propulsion_energy: 0.0,
            hover_time: 0.0,
            los_ratio: 1.0,
            served: 3,
            episode_return: 0.0,
            trajectory: Vec::new(),
            uav_trajectories: Vec::new(),
        }
    }

    /// The ratio is per mission, on the same missions only; a missed mission enters with its
    /// time at the cap.
    #[test]
    fn the_paired_ratio_needs_the_same_missions() {
        let policy = EvalReport::from_episodes(
            "td3".into(),
            vec![
                episode(7, true, 120.0),
                episode(8, false, 500.0),
                episode(9, true, 90.0),
            ],
        );
        let oracle = EvalReport::from_episodes(
            "oracle".into(),
            vec![
                episode(7, true, 100.0),
                episode(8, true, 250.0),
                episode(9, true, 100.0),
            ],
        );
        let p = Paired::of(&policy, &oracle).unwrap();
        assert_eq!(p.ratios, vec![1.2, 2.0, 0.9]);
        assert_eq!((p.completed, p.missions, p.reference_completed), (2, 3, 3));
        assert_eq!(p.ratio_median, 1.2);
        assert!((p.completion.point - 2.0 / 3.0).abs() < 1e-12);
        // Other missions (another seed, or another order) are refused.
        let mut shifted = oracle.clone();
        shifted.per_episode[2].seed = 10;
        let e = Paired::of(&policy, &shifted).unwrap_err();
        assert!(format!("{e}").contains("different missions"), "{e}");
        let mut reordered = oracle.clone();
        reordered.per_episode.swap(0, 1);
        assert!(Paired::of(&policy, &reordered).is_err());
    }
}
