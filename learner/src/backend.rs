//! What a learner backend offers the trainer: act, the TD target, an update (which draws its
//! own target-policy noise), its networks' parameters in and out (weights `[in, out]`, the twin
//! critics stacked on a leading dimension of 2), and its whole state — networks, optimisers,
//! counters — as named tensors for a checkpoint, each backend in its own format.
//!
//! Two backends implement it: [`crate::td3::Agent`], the fused one (the trainer's), and
//! [`crate::reference::Reference`], the same algorithm on tch's autograd for any list of hidden
//! layers, and with what only it has (LayerNorm in the critics). Neither is built from the
//! other: each draws its own initial weights (the same ones, from the same generator).

use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use tch::Tensor;

pub use crate::nets::{Named, Tensors};
use crate::replay::Batch;

/// A learner's whole state: its tensors (networks, targets, optimiser moments, in the backend's
/// own names) and its counters.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct State {
    /// Every tensor of the learner.
    pub tensors: Tensors,
    /// Critic updates so far (the policy delay counts these).
    pub updates: u64,
    /// Adam steps of the actor's optimiser.
    pub actor_step: u64,
    /// Adam steps of the critics' optimiser.
    pub critic_step: u64,
}

/// The tensor `name` of `t`, checked to hold `want` values.
pub(crate) fn entry<'a>(t: &'a Tensors, name: &str, want: usize) -> Result<&'a [f32], String> {
    let (v, _) = t
        .get(name)
        .ok_or_else(|| format!("the learner state lacks {name}"))?;
    if v.len() != want {
        return Err(format!(
            "{name}: expected {want} values, got {} (was the state made with other networks?)",
            v.len()
        ));
    }
    Ok(v)
}

/// TD3's target-policy noise for `rows` actions of `na` components: standard normal draws from
/// `rng` (row-major, as `f64`), scaled by `std`. Both backends draw it so, after the minibatch's
/// sample from the same generator.
pub fn target_noise(rng: &mut ChaCha8Rng, rows: usize, na: usize, std: f64) -> Tensor {
    let noise: Vec<f32> = (0..rows * na)
        .map(|_| {
            let e: f64 = StandardNormal.sample(rng);
            (e * std) as f32
        })
        .collect();
    Tensor::from_slice(&noise).view([rows as i64, na as i64])
}

/// The losses of one update.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UpdateStats {
    /// Σ over both critics of the mean squared TD error.
    pub critic_loss: f64,
    /// −mean Q1(s, π(s)), when this update also updated the actor.
    pub actor_loss: Option<f64>,
}

/// The four networks of TD3, each as its named parameters in storage order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Networks {
    /// π.
    pub actor: Vec<Named>,
    /// π'.
    pub actor_target: Vec<Named>,
    /// Q1 and Q2, stacked.
    pub critic: Vec<Named>,
    /// Q1' and Q2', stacked.
    pub critic_target: Vec<Named>,
}

/// A TD3 learner: what the trainer needs of one.
pub trait Backend {
    /// π(s) for a row-major batch of `n` server observations, in `[-1, 1]²`, without gradients.
    fn act(&self, obs: &[f32], n: usize) -> Vec<f32>;

    /// The TD target `[B, 1]` of a minibatch, with the target-policy noise `noise` (`[B, 2]`,
    /// scaled by its std, not yet clipped).
    fn target(&self, b: &Batch, noise: &Tensor) -> Tensor;

    /// One update with the given target-policy noise (`[B, A]`, scaled, not yet clipped): the
    /// critics always; the actor and the targets every `policy_delay` updates.
    fn update_with_noise(&mut self, b: &Batch, noise: &Tensor) -> UpdateStats;

    /// The target-policy noise's std and the action's components.
    fn noise_shape(&self) -> (f64, usize);

    /// One update of a minibatch sampled from `rng`, drawing the target-policy noise from the
    /// same generator ([`target_noise`]).
    fn update(&mut self, b: &Batch, rng: &mut ChaCha8Rng) -> UpdateStats {
        let (std, na) = self.noise_shape();
        let noise = target_noise(rng, b.rows(), na, std);
        self.update_with_noise(b, &noise)
    }

    /// Critic updates so far.
    fn updates(&self) -> u64;

    /// The parameters of every network.
    fn networks(&self) -> Networks;

    /// Overwrites every network's parameters (names and shapes must match).
    fn load_networks(&mut self, n: &Networks) -> Result<(), String>;

    /// Everything the learner holds, for a checkpoint.
    fn state(&self) -> State;

    /// Restores what [`Backend::state`] returned for a learner of the same config. Every tensor
    /// is checked before any is written: an error (naming the tensor) changes nothing.
    fn load_state(&mut self, s: &State) -> Result<(), String>;

    /// The behaviour-cloning term's weight from the next update on (`td3.bc_weight` until
    /// set; the trainer's schedule lowers it).
    fn set_bc_weight(&mut self, w: f64);

    /// One step of the actor alone towards the teacher's actions on `b`'s labelled rows (the
    /// behaviour-cloning term without the Q term; the critics untouched), its target set to it:
    /// the cloning loss, or `None` (nothing changed) when `b` carries no labels.
    fn imitation_step(&mut self, b: &Batch) -> Option<f64>;

    /// Draws the actor's weights afresh from `rng`, as a new learner draws them, sets its target
    /// to them and clears the actor's optimiser (the critics untouched).
    fn reset_actor(&mut self, rng: &mut ChaCha8Rng);
}
