//! The policy-only file a run ships (`policy.safetensors`): the actor, its input layout and a
//! probe for other implementations; and loading an actor to act with, from it or from a full
//! checkpoint.

use std::path::Path;

use anyhow::Context;
use rand::RngExt;
use serde::{Deserialize, Serialize};

use super::state::{State, learner_state};
use super::{STREAM_INIT, rng};
use crate::checkpoint::{self, Tensors};
use crate::config::TrainConfig;
use uavdc_learner::backend::Named;
use uavdc_learner::td3::Agent;
use uavdc_learner::{Backend, Learner};

/// Observations in a policy file's probe (`probe.obs`, `probe.actions`).
const PROBE_ROWS: usize = 16;

/// What a policy-only checkpoint says about itself, beside its tensors.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct PolicyState {
    /// `"uavdc.policy"`.
    format: String,
    /// Version of this layout.
    version: u32,
    config: TrainConfig,
    /// The actor's parameter names, in storage order (each a tensor `actor.<name>`).
    params: Vec<String>,
    /// The observation layout the actor reads (K, and which tricks shape its input).
    k: usize,
    information_enhancement: bool,
    dimension_spread: bool,
    /// The maps from the actor's `[-1, 1]²` to `[θ, v]`.
    v_max: f64,
    /// M, UAVs per lane: the actor outputs `[θ, v(, h)]` for each (absent in files of the
    /// single-UAV trainer: 1).
    #[serde(default = "one_uav")]
    num_uavs: usize,
    /// The actor is shared by the fleet's UAVs (`td3.fleet = "shared"`): it reads each UAV's own
    /// view (the positions rotated so that the UAV's comes first, then the next UAV's, …) and
    /// outputs that UAV's `[θ, v(, h)]`; the joint action is theirs in the fleet's order.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    shared_actor: bool,
    /// `[h_min, h_max]` with altitude control: the map of each UAV's third output (MODEL §8).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    altitude_range: Option<[f64; 2]>,
    episodes: u64,
    updates: u64,
    commit: String,
}

fn one_uav() -> usize {
    1
}

/// Writes the actor of the checkpoint at `checkpoint` to `out` as a policy-only safetensors file:
/// one tensor per parameter (`actor.l1.w`, …, weights `[in, out]`) and, in the metadata, the
/// config and the input layout: enough to act and evaluate, a few hundred KB, no critics,
/// optimiser state or replay buffer. `probe.obs` and `probe.actions` hold 16 observations and
/// the actor's outputs on them (in `[-1, 1]²`), for checking another implementation: computed
/// in `f32`, whatever precision the run trained in (the weights are `f32` either way; a bf16
/// run acts with bf16 products, which round differently by up to about 1 %).
pub fn write_policy(checkpoint: &Path, out: &Path) -> anyhow::Result<()> {
    let (agent, cfg, episodes, updates) = read_actor(checkpoint)?;
    write_policy_of(&cfg, &agent.actor_named(), episodes, updates, out)
}

/// [`write_policy`] of the actor parameters `actor` of a run of `cfg` that had trained
/// `episodes` episodes and `updates` critic updates.
pub(super) fn write_policy_of(
    cfg: &TrainConfig,
    actor: &[Named],
    episodes: u64,
    updates: u64,
    out: &Path,
) -> anyhow::Result<()> {
    let mut agent = acting_agent(cfg, actor)?;
    agent
        .set_precision(crate::config::Precision::F32)
        .map_err(anyhow::Error::msg)?;
    let mut t = Tensors::new();
    let actor = agent.actor_named();
    for p in &actor {
        let shape: Vec<usize> = p.shape.iter().map(|&d| d as usize).collect();
        t.insert(format!("actor.{}", p.name), (p.values.clone(), shape));
    }
    // A probe for other implementations of the policy (the Python client's, say): observations
    // drawn in [0, 1] and this trainer's deterministic actions on them.
    let l = agent.layout();
    let (dim, na) = (l.shape().obs_dim(), l.action_dim());
    let mut g = rng(0, STREAM_INIT);
    let probe: Vec<f32> = (0..PROBE_ROWS * dim).map(|_| g.random::<f32>()).collect();
    let acts = agent.act(&probe, PROBE_ROWS);
    t.insert("probe.obs".into(), (probe, vec![PROBE_ROWS, dim]));
    t.insert("probe.actions".into(), (acts, vec![PROBE_ROWS, na]));
    let meta = PolicyState {
        format: "uavdc.policy".into(),
        version: 1,
        config: TrainConfig {
            envs: Vec::new(),
            ..cfg.clone()
        },
        params: actor.into_iter().map(|p| p.name).collect(),
        k: l.k,
        information_enhancement: l.information_enhancement,
        dimension_spread: l.dimension_spread,
        v_max: cfg.scenario.max_speed,
        num_uavs: l.uavs,
        shared_actor: l.shared_actor,
        altitude_range: l
            .altitude
            .then(|| [cfg.scenario.altitude_min(), cfg.scenario.altitude_max]),
        episodes,
        updates,
        commit: crate::COMMIT.into(),
    };
    checkpoint::write(out, &t, &serde_json::to_string(&meta)?)
}

/// Loads the actor of a checkpoint (for evaluation), with its config: a full training
/// checkpoint or a policy-only one ([`write_policy`]; its critics stay as initialised).
pub fn load_actor(path: &Path) -> anyhow::Result<(Learner, TrainConfig)> {
    let (agent, cfg, _, _) = read_actor(path)?;
    Ok((agent, cfg))
}

/// [`load_actor`], and the episodes and critic updates the checkpoint's run had trained.
fn read_actor(path: &Path) -> anyhow::Result<(Learner, TrainConfig, u64, u64)> {
    let (t, state) = checkpoint::read(path)?;
    if let Ok(p) = serde_json::from_str::<PolicyState>(&state)
        && p.format == "uavdc.policy"
    {
        let mut actor = Vec::with_capacity(p.params.len());
        for name in &p.params {
            let (v, shape) = t
                .get(&format!("actor.{name}"))
                .with_context(|| format!("{}: lacks actor.{name}", path.display()))?;
            actor.push(Named {
                name: name.clone(),
                shape: shape.iter().map(|&d| d as i64).collect(),
                values: v.clone(),
            });
        }
        let agent =
            acting_agent(&p.config, &actor).with_context(|| format!("{}", path.display()))?;
        return Ok((agent, p.config, p.episodes, p.updates));
    }
    let s: State = serde_json::from_str(&state).context("checkpoint state")?;
    let c = &s.config;
    // The run's own backend reads its state; its actor then acts on the fused passes.
    let mut learner = Learner::new(c.shape(), &c.td3, c.tricks, &mut rng(c.seed, STREAM_INIT))
        .map_err(|e| anyhow::anyhow!("{}: invalid config: {e}", path.display()))?;
    learner
        .load_state(&learner_state(&t, &s))
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let agent = acting_agent(c, &learner.networks().actor)
        .with_context(|| format!("{}", path.display()))?;
    Ok((agent, s.config, s.episodes, s.updates))
}

/// A learner of `cfg`'s networks that acts with the actor parameters `actor` (its critics
/// unused): the fused backend's, whichever backend trained it (a fleet's shared actor acts on
/// every UAV's own view there too), or the reference's for an actor with Fourier features
/// (`td3.fourier`), which only it has.
pub(super) fn acting_agent(cfg: &TrainConfig, actor: &[Named]) -> anyhow::Result<Learner> {
    let init = &mut rng(cfg.seed, STREAM_INIT);
    let mut agent = if cfg.td3.fourier.is_some() {
        Learner::Reference(Box::new(uavdc_learner::reference::Reference::new(
            cfg.shape(),
            &cfg.td3.hidden.layers(),
            &cfg.td3,
            cfg.tricks,
            init,
        )))
    } else {
        Learner::Fused(Box::new(Agent::new(
            cfg.shape(),
            &cfg.td3,
            cfg.tricks,
            init,
        )))
    };
    agent
        .load_actor(actor)
        .map_err(|e| anyhow::anyhow!("the policy's parameters are not this trainer's: {e}"))?;
    Ok(agent)
}
