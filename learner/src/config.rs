//! The learner's hyper-parameters (MODEL §5) and the four trick switches of TD3-TDCTM; TOML
//! tables `[td3]` and `[tricks]` of a training config.

use serde::{Deserialize, Serialize};

pub use crate::bf16::Precision;

/// TD3 hyper-parameters (MODEL §5 defaults).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Td3Config {
    /// The hidden layers of the actor and of each critic: `400` (two layers of 400 units, the
    /// paper's) or a list of widths, first to last (`[400, 300]`).
    pub hidden: Hidden,
    /// Actor learning rate.
    pub actor_lr: f64,
    /// Critic learning rate.
    pub critic_lr: f64,
    /// Minibatch size.
    pub batch_size: usize,
    /// Replay capacity, transitions.
    pub replay_capacity: usize,
    /// Discount γ.
    pub gamma: f64,
    /// Polyak rate τ.
    pub tau: f64,
    /// Updates start once the buffer holds more than this many transitions.
    pub learning_starts: usize,
    /// Exploration noise std at the first episode (in the actor's [-1, 1] output space).
    pub sigma_start: f64,
    /// Factor applied to σ after every episode.
    pub sigma_decay: f64,
    /// Target-policy smoothing noise std.
    pub target_noise: f64,
    /// Clip of the target-policy noise.
    pub target_noise_clip: f64,
    /// Critic updates per actor (and target) update.
    pub policy_delay: u64,
    /// The precision of the networks' matrix products: `f32`, or `bf16` operands with `f32`
    /// accumulation (on CPUs with native bf16; see [`Precision`]).
    pub precision: Precision,
    /// Which implementation runs the update: `fused` (the fast one) or `reference` (tch's
    /// autograd, slow and plain; f32 only).
    pub backend: BackendKind,
    /// Whether the fused backend's update and actions flush subnormal values to zero
    /// ([`crate::fpenv`]): `true` (the default) is faster by the cost of the subnormals Adam's
    /// moments decay through; `false` computes with them, as the trainer did before this switch
    /// existed (the same bits). Either is bit-identical run to run.
    pub flush_denormals: bool,
    /// LayerNorm after each hidden layer of both critics (before the ReLU), with a learned gain
    /// and bias. Beyond the paper; only the reference backend has it. Left out of a written
    /// config while off, so configs of the paper's algorithm read as before.
    #[serde(skip_serializing_if = "is_false")]
    pub critic_layer_norm: bool,
    /// The weight of a behaviour-cloning term on the actor: the squared distance between π(s)
    /// and a teacher's action on the minibatch rows that have one (a planner's demonstration,
    /// or its label of a state the learner visited). With it the actor's Q term is divided by
    /// the minibatch's mean |Q| (TD3+BC's normalisation, Fujimoto & Gu 2021), for the whole
    /// run, so that the weight means the same at every scale of return; the trainer may lower
    /// it as training goes (`[teacher] bc_decay_episodes`). Beyond the paper; both backends
    /// have it. Left out of a written config while 0.
    #[serde(skip_serializing_if = "is_zero")]
    pub bc_weight: f64,
    /// With `bc_weight`: imitate only where the critic rates the teacher's action above the
    /// actor's, Q1(s, a_teacher) > Q1(s, π(s)) (the Q-filter of Nair et al., ICRA 2018).
    #[serde(skip_serializing_if = "is_false")]
    pub bc_q_filter: bool,
    /// How the behaviour-cloning term measures the gap between π(s) and a teacher's action:
    /// `action` (the actor's outputs, each heading the short way round) or `move` (the moves the
    /// two actions make, per UAV `(v/v_max)(cos θ, sin θ)`; an altitude component as in
    /// `action`). Beyond the paper; both backends have it. Left out of a written config while
    /// `action`.
    #[serde(skip_serializing_if = "BcDistance::is_action")]
    pub bc_distance: BcDistance,
    /// n of n-step returns: the TD target of a transition sums the next n rewards, discounted,
    /// and bootstraps from the state n steps on with γⁿ (fewer where the episode ends first:
    /// γᵏ for the k steps there were). 1 is §5's one-step target. Beyond the paper; reference
    /// backend only. Left out of a written config while 1.
    #[serde(skip_serializing_if = "is_one")]
    pub n_step: u32,
    /// How a fleet (M > 1) is learned: `joint` (§5's algorithm on the fleet's joint observation
    /// and action, the paper's applied to a fleet) or `shared` (one actor shared by every UAV,
    /// acting on the UAV's own view; per-UAV transitions rewarded with the UAV's credit; critics
    /// that see the joint state and the joint action: MODEL §8). With one UAV both are the
    /// paper's. Beyond the paper; both backends have `shared`. Left out of a written config while
    /// `joint`.
    #[serde(skip_serializing_if = "FleetLearner::is_joint")]
    pub fleet: FleetLearner,
    /// Random Fourier features of the UAVs' positions as further inputs of the actor:
    /// `sin(p·W)` and `cos(p·W)` of each row's position values `p` (every UAV's `x/D, y/D`, and
    /// `h/h_max` with altitude control) for a fixed matrix `W` of `features` columns drawn once,
    /// `2π·scale·N(0, 1)` (Tancik et al., NeurIPS 2020). A network of ReLUs fed two coordinates
    /// smooths the sharp turns of a planner's route over the map; these inputs let it draw them.
    /// The critics stay as they are. Beyond the paper; reference backend only. Left out of a
    /// written config while off.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fourier: Option<Fourier>,
}

/// The actor's random Fourier features ([`Td3Config::fourier`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fourier {
    /// The columns of `W`: the actor gains `2·features` inputs.
    pub features: usize,
    /// The standard deviation of `W`'s frequencies, in cycles per area side.
    pub scale: f64,
}

impl Fourier {
    /// The most columns `W` may have.
    pub const MAX_FEATURES: usize = 4096;

    /// What is wrong with these features (none: 1 ..= [`Self::MAX_FEATURES`] columns, a
    /// finite positive scale).
    pub fn problem(&self) -> Option<String> {
        if !(1..=Self::MAX_FEATURES).contains(&self.features) {
            return Some(format!(
                "features must be 1 to {}, not {}",
                Self::MAX_FEATURES,
                self.features
            ));
        }
        if !(self.scale.is_finite() && self.scale > 0.0) {
            return Some(format!("scale must be finite and > 0, not {}", self.scale));
        }
        None
    }
}

/// How a fleet is learned ([`Td3Config::fleet`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FleetLearner {
    /// One actor for the joint action, one critic of the joint state and action (§5 as it is).
    #[default]
    Joint,
    /// One actor shared by every UAV on its own view (own position first), centralised critics.
    Shared,
}

impl FleetLearner {
    fn is_joint(&self) -> bool {
        *self == Self::Joint
    }
}

/// The behaviour-cloning term's distance ([`Td3Config::bc_distance`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BcDistance {
    /// `|π(s) − a_T|²` over the actor's outputs, each heading's gap the short way round.
    #[default]
    Action,
    /// `|m(π(s)) − m(a_T)|²` with `m` a UAV's move `(v/v_max)(cos θ, sin θ)` in place of its
    /// heading and speed (altitude components as with `Action`): no wrap, and a heading counts
    /// in proportion to the speed flown along it, so a hover's heading counts for nothing.
    Move,
}

impl BcDistance {
    fn is_action(&self) -> bool {
        *self == Self::Action
    }
}

fn is_one(n: &u32) -> bool {
    *n == 1
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

fn is_false(b: &bool) -> bool {
    !*b
}

/// The learner's implementation ([`crate::select::Learner`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BackendKind {
    /// [`crate::td3::Agent`]: hand-written passes on the BLAS, sharded over threads.
    #[default]
    Fused,
    /// [`crate::reference::Reference`]: tch's modules and autograd.
    Reference,
}

/// The networks' hidden layers, as a config writes them: one width for the paper's two layers of
/// that width, or a list with one width per layer. It is written back as it was read, so a run's
/// recorded config (and the experiments' job keys) stay as they were.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
#[serde(untagged)]
pub enum Hidden {
    /// Two hidden layers of this many units.
    Width(i64),
    /// One hidden layer per entry, first to last.
    Layers(Vec<i64>),
}

impl Hidden {
    /// The layers' widths, first to last.
    pub fn layers(&self) -> Vec<i64> {
        match self {
            Self::Width(w) => vec![*w, *w],
            Self::Layers(v) => v.clone(),
        }
    }

    /// The layers' widths as unit counts, for the passes ([`crate::passes::Dims`]); meaningful
    /// for layers without a [`problem`](Self::problem).
    pub fn widths(&self) -> Vec<usize> {
        self.layers().into_iter().map(|w| w as usize).collect()
    }

    /// What is wrong with these layers for a network (none: at least one layer, at most
    /// [`Self::MAX_LAYERS`], each of 1 ..= [`Self::MAX_WIDTH`] units).
    pub fn problem(&self) -> Option<String> {
        let v = self.layers();
        if v.is_empty() || v.len() > Self::MAX_LAYERS {
            return Some(format!(
                "must list 1 to {} layers, not {}",
                Self::MAX_LAYERS,
                v.len()
            ));
        }
        v.iter()
            .position(|w| !(1..=Self::MAX_WIDTH).contains(w))
            .map(|i| {
                format!(
                    "layer {} has {} units: each must have 1 to {}",
                    i + 1,
                    v[i],
                    Self::MAX_WIDTH
                )
            })
    }

    /// The most hidden layers a network may have.
    pub const MAX_LAYERS: usize = 16;
    /// The most units a hidden layer may have.
    pub const MAX_WIDTH: i64 = 1 << 16;
}

impl From<i64> for Hidden {
    fn from(w: i64) -> Self {
        Self::Width(w)
    }
}

impl std::fmt::Display for Hidden {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Width(w) => write!(f, "{w}"),
            Self::Layers(v) => write!(f, "{v:?}"),
        }
    }
}

impl<'de> Deserialize<'de> for Hidden {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visit;
        impl<'de> serde::de::Visitor<'de> for Visit {
            type Value = Hidden;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a width (two hidden layers of it) or a list of widths, one per layer")
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<Hidden, E> {
                Ok(Hidden::Width(v))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<Hidden, E> {
                i64::try_from(v)
                    .map(Hidden::Width)
                    .map_err(|_| E::custom(format!("{v} units is too many")))
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut a: A) -> Result<Hidden, A::Error> {
                let mut v = Vec::new();
                while let Some(w) = a.next_element::<i64>()? {
                    v.push(w);
                }
                Ok(Hidden::Layers(v))
            }
        }
        d.deserialize_any(Visit)
    }
}

impl Default for Td3Config {
    fn default() -> Self {
        Self {
            hidden: Hidden::Width(400),
            actor_lr: 1e-4,
            critic_lr: 1e-4,
            batch_size: 256,
            replay_capacity: 100_000,
            gamma: 0.99,
            tau: 0.005,
            learning_starts: 2000,
            sigma_start: 0.6,
            sigma_decay: 0.999,
            target_noise: 0.2,
            target_noise_clip: 0.5,
            policy_delay: 2,
            precision: Precision::F32,
            backend: BackendKind::Fused,
            flush_denormals: true,
            critic_layer_norm: false,
            bc_weight: 0.0,
            bc_q_filter: false,
            bc_distance: BcDistance::Action,
            n_step: 1,
            fleet: FleetLearner::Joint,
            fourier: None,
        }
    }
}

/// The four tricks of TD3-TDCTM (MODEL §5), each a switch for the ablation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Tricks {
    /// 1. ζ is part of the state.
    pub information_enhancement: bool,
    /// 2. The dense reward (off: only N_re at completion).
    pub reward_shaping: bool,
    /// 3. `[x/D, y/D, ζ']` passes a dense ReLU layer of 2K units before the networks.
    pub dimension_spread: bool,
    /// 4. The target masks terminated only (off: truncation too).
    pub done_or_terminated: bool,
}

impl Default for Tricks {
    fn default() -> Self {
        Self {
            information_enhancement: true,
            reward_shaping: true,
            dimension_spread: true,
            done_or_terminated: true,
        }
    }
}
