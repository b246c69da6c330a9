//! The TD3 agent of TD3-TDCTM (SPEC §5): actor, twin critics, their targets, two Adams, the
//! target computation with its terminated/truncated mask, delayed policy updates and Polyak
//! averaging.

use rand_chacha::ChaCha8Rng;
use tch::Tensor;

use crate::adam::Adam;
use crate::config::{Td3Config, Tricks};
use crate::nets::{Actor, InputLayout, TwinCritic};
use crate::replay::Batch;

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
        Self {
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
        }
    }

    /// The network state from server observations `[B, 2K+3]`: without trick 1, ζ is dropped.
    pub fn state(&self, obs: &Tensor) -> Tensor {
        if self.tricks.information_enhancement {
            obs.shallow_clone()
        } else {
            obs.narrow(1, 0, self.layout.state_dim() as i64)
        }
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
        tch::no_grad(|| {
            let s2 = self.state(&b.next_obs);
            let c = self.cfg.target_noise_clip;
            let a2 = (self.actor_target.forward(&s2) + noise.clamp(-c, c)).clamp(-1.0, 1.0);
            let q2 = self.critic_target.forward(&s2, &a2).amin(0, false);
            let done = if self.tricks.done_or_terminated {
                b.terminated.shallow_clone()
            } else {
                (&b.terminated + &b.truncated).clamp_max(1.0)
            };
            &b.rew + (1.0 - done) * q2 * self.cfg.gamma
        })
    }

    /// One TD3 update on `b`: the critics always; the actor and both targets every
    /// `policy_delay` critic updates.
    pub fn update(&mut self, b: &Batch, noise: &Tensor) -> UpdateStats {
        let y = self.target(b, noise);
        let s = self.state(&b.obs);
        let (critic_loss, grad) = self.critic.loss_and_gradient(&s, &b.act, &y);
        self.critic_opt.update(self.critic.params.flat(), grad);
        self.updates += 1;
        let mut stats = UpdateStats {
            critic_loss: critic_loss.double_value(&[]),
            actor_loss: None,
        };
        if self.updates.is_multiple_of(self.cfg.policy_delay) {
            let (actor_loss, grad) = self.actor.loss_and_gradient(&self.critic, &s);
            self.actor_opt.update(self.actor.params.flat(), grad);
            stats.actor_loss = Some(actor_loss.double_value(&[]));
            self.polyak(self.cfg.tau);
        }
        stats
    }

    /// `θ' ← (1 − τ)θ' + τθ` for both targets (`lerp`, exact at τ = 1).
    pub fn polyak(&mut self, tau: f64) {
        tch::no_grad(|| {
            let _ = self
                .actor_target
                .params
                .flat()
                .shallow_clone()
                .lerp_(self.actor.params.flat(), tau);
            let _ = self
                .critic_target
                .params
                .flat()
                .shallow_clone()
                .lerp_(self.critic.params.flat(), tau);
        });
    }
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
        a.polyak(1.0);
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
