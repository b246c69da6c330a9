//! The TD3 agent of TD3-TDCTM (SPEC §5): actor, twin critics, their targets, two Adams, the
//! target computation with its terminated/truncated mask, delayed policy updates and Polyak
//! averaging.
//!
//! An update runs on [`Shards`]: the minibatch is split into one shard per thread, each thread
//! computes its shard's target, loss and gradient on its own handles to the networks, and the
//! fused optimiser pass (with the Polyak step on policy-delay updates) then sums the shards'
//! gradients and updates each range of the parameters on its own thread.

use std::sync::Mutex;

use rand_chacha::ChaCha8Rng;
use tch::Tensor;

use crate::adam::Adam;
use crate::config::{Td3Config, Tricks};
use crate::nets::{Actor, Grad, InputLayout, TwinCritic};
use crate::replay::Batch;
use crate::shards::{Shards, lock, row_ranges};

/// The losses of one update.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UpdateStats {
    /// Σ over both critics of the mean squared TD error.
    pub critic_loss: f64,
    /// −mean Q1(s, π(s)), when this update also updated the actor.
    pub actor_loss: Option<f64>,
}

/// Maps the actor's `[-1, 1]²` output to `[θ, v]`: `θ = π(a₀+1)`, `v = v_max(a₁+1)/2` (SPEC §5).
pub fn to_env_action(a: [f32; 2], v_max: f32) -> [f32; 2] {
    [
        std::f32::consts::PI * (a[0] + 1.0),
        v_max * (a[1] + 1.0) / 2.0,
    ]
}

/// One shard thread's handles on the four networks (aliases: the agent's in-place updates are
/// seen through them) and its gradient buffers.
#[derive(Debug)]
struct Replica {
    actor: Actor,
    actor_target: Actor,
    critic: TwinCritic,
    critic_target: TwinCritic,
    actor_grad: Grad,
    critic_grad: Grad,
}

/// Actor, critics, targets and optimisers.
#[derive(Debug)]
pub struct Agent {
    /// Network input layout.
    pub layout: InputLayout,
    /// Hyper-parameters.
    pub cfg: Td3Config,
    /// Trick switches.
    pub tricks: Tricks,
    /// π.
    pub actor: Actor,
    /// π'.
    pub actor_target: Actor,
    /// Q1, Q2.
    pub critic: TwinCritic,
    /// Q1', Q2'.
    pub critic_target: TwinCritic,
    /// Actor optimiser.
    pub actor_opt: Adam,
    /// Critic optimiser.
    pub critic_opt: Adam,
    /// Critic updates so far (the policy delay counts these).
    pub updates: u64,
    /// The update's threads.
    shards: Shards,
    /// One [`Replica`] per shard.
    replicas: Vec<Mutex<Replica>>,
}

impl Agent {
    /// A fresh agent; initial weights drawn from `rng` (actor first, then the critics); the targets
    /// start as exact copies.
    pub fn new(k: usize, cfg: &Td3Config, tricks: Tricks, rng: &mut ChaCha8Rng) -> Self {
        let layout = InputLayout {
            k,
            information_enhancement: tricks.information_enhancement,
            dimension_spread: tricks.dimension_spread,
        };
        let actor = Actor::new(layout, cfg.hidden, rng);
        let critic = TwinCritic::new(layout, cfg.hidden, rng);
        let actor_target = actor.deep_clone();
        let critic_target = critic.deep_clone();
        let mut agent = Self {
            actor_opt: Adam::new(actor.params.flat(), cfg.actor_lr),
            critic_opt: Adam::new(critic.params.flat(), cfg.critic_lr),
            layout,
            cfg: cfg.clone(),
            tricks,
            actor,
            actor_target,
            critic,
            critic_target,
            updates: 0,
            shards: Shards::new(1),
            replicas: Vec::new(),
        };
        agent.set_threads(1);
        agent
    }

    /// Runs updates on `n` threads, one minibatch shard each (1: on the caller's thread, with its
    /// libtorch thread setting). Results are bit-identical for the same seeds and the same `n`.
    pub fn set_threads(&mut self, n: usize) {
        self.shards = Shards::new(n);
        self.replicas = (0..self.shards.len())
            .map(|_| {
                Mutex::new(Replica {
                    actor: self.actor.alias(),
                    actor_target: self.actor_target.alias(),
                    critic: self.critic.alias(),
                    critic_target: self.critic_target.alias(),
                    actor_grad: self.actor.params.grad_buffer(),
                    critic_grad: self.critic.params.grad_buffer(),
                })
            })
            .collect();
    }

    /// Threads an update runs on.
    pub fn threads(&self) -> usize {
        self.shards.len()
    }

    /// The network state from server observations `[B, 2K+3]`: without trick 1, ζ is dropped.
    pub fn state(&self, obs: &Tensor) -> Tensor {
        state(&self.layout, &self.tricks, obs)
    }

    /// π(s) for a row-major batch of observations, in `[-1, 1]²`, without gradients.
    pub fn act(&self, obs: &[f32], n: usize) -> Vec<f32> {
        let o = Tensor::from_slice(obs).view([n as i64, -1]);
        tch::no_grad(|| crate::nets::to_vec(&self.actor.forward(&self.state(&o))))
    }

    /// The TD target `y = r + (1 − d)·γ·min(Q1', Q2')(s', clip(π'(s') + clip(ε, ±c), ±1))`, where
    /// `d` is *terminated* (trick 4) or *terminated or truncated* (trick 4 off). `noise` is `ε`
    /// already scaled by the target-noise std, `[B, 2]`.
    pub fn target(&self, b: &Batch, noise: &Tensor) -> Tensor {
        target(
            &self.actor_target,
            &self.critic_target,
            (&self.cfg, &self.tricks),
            b,
            noise,
        )
    }

    /// One TD3 update on `b`: the critics always; the actor and both targets every
    /// `policy_delay` critic updates.
    pub fn update(&mut self, b: &Batch, noise: &Tensor) -> UpdateStats {
        let rows = b.obs.size()[0];
        let parts: Vec<Mutex<(Batch, Tensor)>> = row_ranges(rows, self.shards.len())
            .into_iter()
            .map(|(lo, n)| Mutex::new((b.rows(lo, n), noise.narrow(0, lo, n))))
            .collect();
        let (cfg, tricks, layout, replicas) =
            (&self.cfg, &self.tricks, &self.layout, &self.replicas);
        let out = self.shards.each(&|i| {
            let part = lock(parts.get(i)?);
            let (b, noise) = &*part;
            let r = lock(&replicas[i]);
            let y = target(&r.actor_target, &r.critic_target, (cfg, tricks), b, noise);
            let s = state(layout, tricks, &b.obs);
            let g = &r.critic_grad;
            let loss = r.critic.loss_and_gradient_into(&s, &b.act, &y, rows, g);
            Some((loss, g.flat()))
        });
        let (critic_loss, grads) = sum_losses(out);
        self.updates += 1;
        // On policy-delay steps the targets move too, each in its optimiser's pass: the critics
        // do not change between their step and the actor's, so this equals Polyak after both.
        let delayed = self.updates.is_multiple_of(self.cfg.policy_delay);
        let tau = self.cfg.tau;
        self.critic_opt.update(
            &self.shards,
            self.critic.params.flat(),
            &grads,
            delayed.then(|| (self.critic_target.params.flat(), tau)),
        );
        let mut stats = UpdateStats {
            critic_loss,
            actor_loss: None,
        };
        if delayed {
            let out = self.shards.each(&|i| {
                let part = lock(parts.get(i)?);
                let r = lock(&replicas[i]);
                let s = state(layout, tricks, &part.0.obs);
                let g = &r.actor_grad;
                let loss = r.actor.loss_and_gradient_into(&r.critic, &s, rows, g);
                Some((loss, g.flat()))
            });
            let (actor_loss, grads) = sum_losses(out);
            self.actor_opt.update(
                &self.shards,
                self.actor.params.flat(),
                &grads,
                Some((self.actor_target.params.flat(), tau)),
            );
            stats.actor_loss = Some(actor_loss);
        }
        stats
    }
}

/// The network state from server observations `[B, 2K+3]`: without trick 1, ζ is dropped.
fn state(layout: &InputLayout, tricks: &Tricks, obs: &Tensor) -> Tensor {
    if tricks.information_enhancement {
        obs.shallow_clone()
    } else {
        obs.narrow(1, 0, layout.state_dim() as i64)
    }
}

/// [`Agent::target`] on the given target networks (row by row: a shard's rows give its part).
fn target(
    actor_target: &Actor,
    critic_target: &TwinCritic,
    (cfg, tricks): (&Td3Config, &Tricks),
    b: &Batch,
    noise: &Tensor,
) -> Tensor {
    tch::no_grad(|| {
        let s2 = state(&actor_target.layout, tricks, &b.next_obs);
        let c = cfg.target_noise_clip;
        let a2 = (actor_target.forward(&s2) + noise.clamp(-c, c)).clamp(-1.0, 1.0);
        let q2 = critic_target.forward(&s2, &a2).amin(0, false);
        let done = if tricks.done_or_terminated {
            b.terminated.shallow_clone()
        } else {
            (&b.terminated + &b.truncated).clamp_max(1.0)
        };
        &b.rew + (1.0 - done) * q2 * cfg.gamma
    })
}

/// The shards' summed loss and their gradients, in shard order.
fn sum_losses(out: Vec<Option<(Tensor, Tensor)>>) -> (f64, Vec<Tensor>) {
    let (losses, grads): (Vec<_>, Vec<_>) = out.into_iter().flatten().unzip();
    (losses.iter().map(|l| l.double_value(&[])).sum(), grads)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nets::to_vec;
    use crate::replay::Replay;
    use rand::SeedableRng;
    use tch::Kind;

    fn small() -> Td3Config {
        Td3Config {
            hidden: 16,
            batch_size: 8,
            ..Td3Config::default()
        }
    }

    fn batch(k: usize, terminated: f32, truncated: f32) -> Batch {
        let dim = 2 * k + 3;
        let mut r = Replay::new(4, dim);
        for i in 0..4 {
            let o: Vec<f32> = (0..dim).map(|j| ((i * 7 + j) % 5) as f32 / 5.0).collect();
            r.push(&o, [0.1, -0.2], 0.5, &o, terminated > 0.0, truncated > 0.0);
        }
        r.sample(8, &mut ChaCha8Rng::seed_from_u64(0))
    }

    fn zero_noise() -> Tensor {
        Tensor::zeros([8, 2], (Kind::Float, tch::Device::Cpu))
    }

    #[test]
    fn target_masks_terminated_only_unless_the_trick_is_off() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let on = Agent::new(3, &small(), Tricks::default(), &mut rng);
        let off = Agent::new(
            3,
            &small(),
            Tricks {
                done_or_terminated: false,
                ..Tricks::default()
            },
            &mut ChaCha8Rng::seed_from_u64(3),
        );
        // Terminated: y = r for both.
        for a in [&on, &off] {
            let y = to_vec(&a.target(&batch(3, 1.0, 0.0), &zero_noise()));
            assert!(y.iter().all(|v| *v == 0.5), "{y:?}");
        }
        // Truncated: bootstrapped with the trick, cut without it.
        let y_on = to_vec(&on.target(&batch(3, 0.0, 1.0), &zero_noise()));
        assert!(y_on.iter().all(|v| *v != 0.5), "{y_on:?}");
        let y_off = to_vec(&off.target(&batch(3, 0.0, 1.0), &zero_noise()));
        assert!(y_off.iter().all(|v| *v == 0.5), "{y_off:?}");
        // Neither: identical weights give identical bootstrapped targets.
        assert_eq!(
            to_vec(&on.target(&batch(3, 0.0, 0.0), &zero_noise())),
            to_vec(&off.target(&batch(3, 0.0, 0.0), &zero_noise()))
        );
    }

    #[test]
    fn target_noise_is_clipped() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let a = Agent::new(3, &small(), Tricks::default(), &mut rng);
        let b = batch(3, 0.0, 0.0);
        let clip = Tensor::full([8, 2], 0.5, (Kind::Float, tch::Device::Cpu));
        let huge = Tensor::full([8, 2], 1e6, (Kind::Float, tch::Device::Cpu));
        assert_eq!(to_vec(&a.target(&b, &clip)), to_vec(&a.target(&b, &huge)));
        let small_noise = Tensor::full([8, 2], 0.1, (Kind::Float, tch::Device::Cpu));
        assert_ne!(
            to_vec(&a.target(&b, &small_noise)),
            to_vec(&a.target(&b, &huge))
        );
    }

    #[test]
    fn polyak_with_tau_one_copies_exactly_and_updates_move_the_nets() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut a = Agent::new(3, &small(), Tricks::default(), &mut rng);
        assert_eq!(
            to_vec(a.actor.params.flat()),
            to_vec(a.actor_target.params.flat())
        );
        let before = to_vec(a.critic.params.flat());
        for _ in 0..4 {
            a.update(&batch(3, 0.0, 0.0), &zero_noise());
        }
        assert_ne!(before, to_vec(a.critic.params.flat()));
        assert_ne!(
            to_vec(a.critic.params.flat()),
            to_vec(a.critic_target.params.flat())
        );
        // Two more updates with τ = 1: the second is a policy-delay step, whose Polyak pass copies.
        a.cfg.tau = 1.0;
        for _ in 0..2 {
            a.update(&batch(3, 0.0, 0.0), &zero_noise());
        }
        assert_eq!(
            to_vec(a.critic.params.flat()),
            to_vec(a.critic_target.params.flat())
        );
        assert_eq!(
            to_vec(a.actor.params.flat()),
            to_vec(a.actor_target.params.flat())
        );
    }

    /// Regression: toggling `requires_grad` on the critic's leaf during the actor update left its
    /// views unable to pass gradients, so the critic silently stopped training after the first
    /// actor update.
    #[test]
    fn the_critic_keeps_training_after_an_actor_update() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let mut a = Agent::new(3, &small(), Tricks::default(), &mut rng);
        for _ in 0..2 {
            a.update(&batch(3, 0.0, 0.0), &zero_noise());
        }
        for _ in 0..3 {
            let before = to_vec(a.critic.params.flat());
            a.update(&batch(3, 0.0, 0.0), &zero_noise());
            assert_ne!(before, to_vec(a.critic.params.flat()));
        }
    }

    /// A replay of varied transitions (unlike [`batch`]'s repeated rows).
    fn varied_replay(k: usize, seed: u64) -> Replay {
        use rand::RngExt;
        let dim = 2 * k + 3;
        let mut g = ChaCha8Rng::seed_from_u64(seed);
        let mut r = Replay::new(64, dim);
        for i in 0..64 {
            let o: Vec<f32> = (0..dim).map(|_| g.random::<f32>()).collect();
            let o2: Vec<f32> = (0..dim).map(|_| g.random::<f32>()).collect();
            let a = [g.random::<f32>() * 2.0 - 1.0, g.random::<f32>() * 2.0 - 1.0];
            r.push(&o, a, g.random::<f32>(), &o2, i % 9 == 0, i % 7 == 0);
        }
        r
    }

    #[test]
    fn updates_on_two_threads_are_bit_identical_run_to_run_and_close_to_one_thread() {
        let cfg = Td3Config {
            hidden: 32,
            batch_size: 16,
            ..Td3Config::default()
        };
        let replay = varied_replay(3, 11);
        let run = |threads: usize| {
            let mut a = Agent::new(
                3,
                &cfg,
                Tricks::default(),
                &mut ChaCha8Rng::seed_from_u64(9),
            );
            a.set_threads(threads);
            assert_eq!(a.threads(), threads);
            let mut g = ChaCha8Rng::seed_from_u64(1);
            let noise = Tensor::full([16, 2], 0.05, (Kind::Float, tch::Device::Cpu));
            let mut losses = Vec::new();
            for _ in 0..6 {
                let st = a.update(&replay.sample(16, &mut g), &noise);
                losses.push((st.critic_loss, st.actor_loss));
            }
            let nets = [
                a.critic.params.flat(),
                a.actor.params.flat(),
                a.critic_target.params.flat(),
                a.actor_target.params.flat(),
            ]
            .map(to_vec);
            (nets, losses)
        };
        let (one, two) = (run(1), run(2));
        assert_eq!(two, run(2), "two threads must give the same bits every run");
        for (x, y) in one.0.iter().zip(&two.0) {
            let err = x.iter().zip(y).fold(0f32, |m, (a, b)| m.max((a - b).abs()));
            assert!(err < 1e-5, "one vs two threads differ by {err}");
        }
        for (x, y) in one.1.iter().zip(&two.1) {
            assert!(
                (x.0 - y.0).abs() <= 1e-5 * x.0.abs().max(1.0),
                "{x:?} vs {y:?}"
            );
        }
    }

    #[test]
    fn targets_move_by_polyak_on_policy_delay_updates_only() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut a = Agent::new(3, &small(), Tricks::default(), &mut rng);
        let targets = |a: &Agent| {
            (
                a.critic_target.params.flat().copy(),
                a.actor_target.params.flat().copy(),
            )
        };
        let (c0, a0) = targets(&a);
        a.update(&batch(3, 0.0, 0.0), &zero_noise());
        let (c1, a1) = targets(&a);
        assert_eq!((to_vec(&c0), to_vec(&a0)), (to_vec(&c1), to_vec(&a1)));
        a.update(&batch(3, 0.0, 0.0), &zero_noise());
        let tau = a.cfg.tau;
        for (before, now, online) in [
            (&c1, a.critic_target.params.flat(), a.critic.params.flat()),
            (&a1, a.actor_target.params.flat(), a.actor.params.flat()),
        ] {
            let want = before.lerp(online, tau);
            let err = (now - &want).abs().max().double_value(&[]);
            assert!(err < 1e-7, "{err}");
            assert_ne!(to_vec(before), to_vec(now));
        }
    }

    #[test]
    fn the_actor_updates_every_policy_delay_updates() {
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let mut a = Agent::new(3, &small(), Tricks::default(), &mut rng);
        let stats: Vec<_> = (0..4)
            .map(|_| a.update(&batch(3, 0.0, 0.0), &zero_noise()))
            .collect();
        assert!(stats[0].actor_loss.is_none() && stats[1].actor_loss.is_some());
        assert!(stats[2].actor_loss.is_none() && stats[3].actor_loss.is_some());
        assert_eq!((a.critic_opt.step, a.actor_opt.step), (4, 2));
    }

    #[test]
    fn tricks_change_the_state_and_the_input_layer() {
        let mk = |t: Tricks| Agent::new(5, &small(), t, &mut ChaCha8Rng::seed_from_u64(0));
        let full = mk(Tricks::default());
        let no_info = mk(Tricks {
            information_enhancement: false,
            ..Tricks::default()
        });
        let no_spread = mk(Tricks {
            dimension_spread: false,
            ..Tricks::default()
        });
        assert_eq!(full.layout.state_dim(), 13);
        assert_eq!(no_info.layout.state_dim(), 12);
        let obs = Tensor::rand([4, 13], (Kind::Float, tch::Device::Cpu));
        assert_eq!(no_info.state(&obs).size(), [4, 12]);
        assert_eq!(full.state(&obs).size(), [4, 13]);
        // Spread: a 3 → 2K layer feeds [b, c, spread] (4K) to the first hidden layer.
        assert_eq!(full.actor.params.names()[0], "spread.w");
        assert_eq!(full.layout.feature_dim(), 20);
        assert_eq!(no_spread.actor.params.names()[0], "l1.w");
        assert_eq!(no_spread.layout.feature_dim(), 13);
        assert_eq!(no_info.layout.low_dim(), 2);
        assert_eq!(
            to_vec(&no_info.actor.forward(&no_info.state(&obs))).len(),
            8
        );
        assert_eq!(to_vec(&no_spread.actor.forward(&obs)).len(), 8);
    }

    #[test]
    fn action_mapping_covers_the_action_box() {
        assert_eq!(to_env_action([-1.0, -1.0], 20.0), [0.0, 0.0]);
        assert_eq!(
            to_env_action([1.0, 1.0], 20.0),
            [std::f32::consts::TAU, 20.0]
        );
        assert_eq!(
            to_env_action([0.0, 0.0], 20.0),
            [std::f32::consts::PI, 10.0]
        );
    }
}
