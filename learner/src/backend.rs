//! What a learner backend offers the trainer: act, the TD target, an update, and its networks'
//! parameters in and out (in the fused layout: weights `[in, out]`, the twin critics stacked on a
//! leading dimension of 2).
//!
//! Two backends implement it: [`crate::td3::Agent`], the fused one (the trainer's), and
//! [`crate::reference::Reference`], the same algorithm on tch's autograd for any list of hidden
//! layers.

use tch::Tensor;

use crate::replay::Batch;

/// The losses of one update.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UpdateStats {
    /// Σ over both critics of the mean squared TD error.
    pub critic_loss: f64,
    /// −mean Q1(s, π(s)), when this update also updated the actor.
    pub actor_loss: Option<f64>,
}

/// One named parameter: its shape and values (row-major).
#[derive(Clone, Debug, PartialEq)]
pub struct Named {
    /// `spread.w`, `l1.w`, …, `out.b`.
    pub name: String,
    /// Its shape.
    pub shape: Vec<i64>,
    /// Its values.
    pub values: Vec<f32>,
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

/// A TD3 learner.
pub trait Backend {
    /// π(s) for a row-major batch of `n` server observations, in `[-1, 1]²`, without gradients.
    fn act(&self, obs: &[f32], n: usize) -> Vec<f32>;

    /// The TD target `[B, 1]` of a minibatch, with the target-policy noise `noise` (`[B, 2]`,
    /// scaled by its std, not yet clipped).
    fn target(&self, b: &Batch, noise: &Tensor) -> Tensor;

    /// One update: the critics always; the actor and the targets every `policy_delay` updates.
    fn update(&mut self, b: &Batch, noise: &Tensor) -> UpdateStats;

    /// Critic updates so far.
    fn updates(&self) -> u64;

    /// The parameters of every network.
    fn networks(&self) -> Networks;

    /// Overwrites every network's parameters (names and shapes must match).
    fn load_networks(&mut self, n: &Networks) -> Result<(), String>;
}

/// Checks that `given` has the names and shapes of `want` and returns its values, concatenated.
pub(crate) fn flat_values(
    what: &str,
    want: &[(String, Vec<i64>)],
    given: &[Named],
) -> Result<Vec<f32>, String> {
    let names = |v: &mut dyn Iterator<Item = (&String, &Vec<i64>)>| {
        v.map(|(n, s)| format!("{n}{s:?}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let same = want.len() == given.len()
        && want.iter().zip(given).all(|((n, s), g)| {
            *n == g.name && *s == g.shape && g.values.len() as i64 == s.iter().product::<i64>()
        });
    if !same {
        return Err(format!(
            "{what}: expected parameters {}, got {}",
            names(&mut want.iter().map(|(n, s)| (n, s))),
            names(&mut given.iter().map(|g| (&g.name, &g.shape)))
        ));
    }
    Ok(given
        .iter()
        .flat_map(|g| g.values.iter().copied())
        .collect())
}
