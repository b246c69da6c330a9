//! The TD3 agent of TD3-TDCTM (MODEL §5): actor, twin critics, their targets, two Adams, the
//! target computation with its terminated/truncated mask, delayed policy updates and Polyak
//! averaging.
//!
//! An update runs the passes of [`crate::passes`] on [`Shards`], one thread each, in four phases:
//! the target policy's actions (the minibatch's rows split over the threads); the two target
//! critics (one per thread, on the whole minibatch); each critic's loss, whole-minibatch gradient
//! and Adam step on one thread, each parameter stepped as soon as its gradient is final (and
//! the target critic's Polyak step in the same pass on policy-delay updates); and on those
//! updates the actor's loss and gradient through Q1 (rows split again), summed over the shards
//! in order by the actor's fused Adam pass. The critics' results are thus the same on any number
//! of threads, and the actor's equal to rounding.

use std::sync::Mutex;

use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use tch::Tensor;

use crate::adam::Adam;
pub use crate::backend::UpdateStats;
use crate::backend::{Backend, Named, Networks, State, Tensors, entry};
use crate::config::Precision;
use crate::config::{Td3Config, Tricks};
use crate::kernels::Halves;
use crate::nets::{Actor, InputLayout, Shape, TwinCritic, flat_values, initial_weights, to_vec};
use crate::passes::{self, CriticSlices, Dims, Flat, Layers, TargetRule, Workspace};
use crate::replay::Batch;
use crate::shards::{Shards, lock, row_ranges};
use crate::{fpenv, kernels};

/// Maps the actor's `[-1, 1]²` output to `[θ, v]`: `θ = π(a₀+1)`, `v = v_max(a₁+1)/2` (MODEL §5).
pub fn to_env_action(a: [f32; 2], v_max: f32) -> [f32; 2] {
    [
        std::f32::consts::PI * (a[0] + 1.0),
        v_max * (a[1] + 1.0) / 2.0,
    ]
}

/// How the actor's tanh outputs become one lane's environment action: for every UAV
/// [`to_env_action`]'s `[θ, v]` and, with altitude control, `h = h_min + (h_max − h_min)(a₂+1)/2`,
/// clamped to the range (MODEL §5, §8).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ActionMap {
    /// v_max, m/s.
    pub v_max: f32,
    /// M, UAVs per lane.
    pub uavs: usize,
    /// `[h_min, h_max]`, m, with altitude control.
    pub altitude: Option<(f32, f32)>,
}

impl ActionMap {
    /// The paper's model: one UAV at a fixed altitude.
    pub fn paper(v_max: f32) -> Self {
        Self {
            v_max,
            uavs: 1,
            altitude: None,
        }
    }

    /// Components per lane.
    pub fn dim(&self) -> usize {
        self.uavs * (2 + usize::from(self.altitude.is_some()))
    }

    /// Appends the environment actions of the actor outputs `a` (whole lanes, row-major) to
    /// `out`.
    pub fn extend(&self, a: &[f32], out: &mut Vec<f32>) {
        let per = 2 + usize::from(self.altitude.is_some());
        for u in a.chunks_exact(per) {
            out.extend(to_env_action([u[0], u[1]], self.v_max));
            if let Some((lo, hi)) = self.altitude {
                out.push((lo + (hi - lo) * (u[2] + 1.0) / 2.0).clamp(lo, hi));
            }
        }
    }

    /// The environment actions of the actor outputs `a` (whole lanes, row-major).
    pub fn apply(&self, a: &[f32]) -> Vec<f32> {
        let mut out = Vec::with_capacity(a.len());
        self.extend(a, &mut out);
        out
    }
}

/// The actor-space action `a` with exploration's noise (§5): `σ·N(0, 1)` added to each
/// component, drawn from `rng` in the components' order, and the sum clipped to `[-1, 1]`. The
/// trainer explores with it, and a teacher's noisy demonstrations (`[teacher] demo_noise`) are
/// flown with it.
pub fn explore(a: &[f32], sigma: f64, rng: &mut ChaCha8Rng) -> Vec<f32> {
    a.iter()
        .map(|&x| {
            let e: f64 = StandardNormal.sample(rng);
            (f64::from(x) + sigma * e).clamp(-1.0, 1.0) as f32
        })
        .collect()
}

/// Actor, critics, targets and optimisers: the fused backend.
///
/// Every tensor it holds is private and no method hands one out (parameters leave as copies,
/// [`Named`]): the passes borrow their memory as slices ([`Agent::lend`]), which is sound only
/// while nothing else can reach it.
#[derive(Debug)]
pub struct Agent {
    /// Network input layout.
    layout: InputLayout,
    /// Hyper-parameters.
    cfg: Td3Config,
    /// Trick switches.
    tricks: Tricks,
    /// π.
    actor: Actor,
    /// π'.
    actor_target: Actor,
    /// Q1, Q2.
    critic: TwinCritic,
    /// Q1', Q2'.
    critic_target: TwinCritic,
    /// Actor optimiser.
    actor_opt: Adam,
    /// Critic optimiser.
    critic_opt: Adam,
    /// Critic updates so far (the policy delay counts these).
    updates: u64,
    /// The behaviour-cloning term's weight now (`cfg.bc_weight` until the trainer sets it).
    bc_weight: f64,
    /// For each of the actor's outputs, whether it is a heading (the cloning term's gap takes
    /// it the short way round).
    heading: Vec<bool>,
    /// The networks' shapes for the update's passes.
    dims: Dims,
    /// The update's threads.
    shards: Shards,
    /// One workspace per shard.
    workspaces: Vec<Mutex<Workspace>>,
    /// Both critics' gradient (each critic's is computed whole, on one thread).
    critic_grad: Tensor,
    /// One actor gradient per shard, summed by the actor's optimiser.
    actor_grads: Vec<Tensor>,
}

// The passes borrow the agent's tensors through `Agent::lend`, the one place that states why
// that is sound; the actor's Adam step (`step_actor`) refers to it.
impl Agent {
    /// A fresh agent; initial weights drawn from `rng` (actor first, then the critics); the targets
    /// start as exact copies.
    pub fn new(
        shape: impl Into<Shape>,
        cfg: &Td3Config,
        tricks: Tricks,
        rng: &mut ChaCha8Rng,
    ) -> Self {
        let shape: Shape = shape.into();
        let layout = InputLayout::of_learner(shape, tricks, cfg.fleet);
        let hidden = cfg.hidden.layers();
        let mut actor = Actor::new(layout, &hidden, rng);
        let mut critic = TwinCritic::new(layout, &hidden, rng);
        // With bf16 products every network keeps a bf16 copy of its weights (the targets too,
        // as copies of these).
        let half = cfg.precision == Precision::Bf16;
        actor.params.keep_half(half);
        critic.params.keep_half(half);
        let actor_target = actor.deep_clone();
        let critic_target = critic.deep_clone();
        let dims = Dims::new(&layout, &cfg.hidden.widths(), shape.obs_dim());
        let numels = (
            actor.params.numel() as usize,
            critic.params.numel() as usize,
        );
        assert_eq!(
            dims.numels(),
            numels,
            "the passes' layout must be the networks'"
        );
        let critic_grad = critic.params.flat().zeros_like();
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
            bc_weight: cfg.bc_weight,
            heading: (0..layout.actor_outputs())
                .map(|j| j % shape.per_uav() == 0)
                .collect(),
            dims,
            shards: Shards::new(1),
            workspaces: Vec::new(),
            critic_grad,
            actor_grads: Vec::new(),
        };
        agent.set_threads(1);
        agent
    }

    /// Runs updates on `n` threads, the caller's among them: row shards of the minibatch, one
    /// critic each (1: on the caller's thread, with its BLAS thread setting). Results are
    /// bit-identical for the same seeds and the same `n`.
    pub fn set_threads(&mut self, n: usize) {
        self.shards = Shards::new(n);
        let n = self.shards.len();
        self.workspaces = (0..n).map(|_| Mutex::default()).collect();
        self.actor_grads = (0..n)
            .map(|_| self.actor.params.flat().zeros_like())
            .collect();
    }

    /// Switches the precision of the networks' products (`cfg.precision`): with bf16, every
    /// network keeps a bf16 copy of its weights from now on. The caller checks that the CPU
    /// supports it ([`Precision::check_supported`]).
    pub fn set_precision(&mut self, p: Precision) {
        self.cfg.precision = p;
        let half = p == Precision::Bf16;
        for n in [
            &mut self.actor.params,
            &mut self.actor_target.params,
            &mut self.critic.params,
            &mut self.critic_target.params,
        ] {
            n.keep_half(half);
        }
    }

    /// Threads an update runs on.
    pub fn threads(&self) -> usize {
        self.shards.len()
    }

    /// The networks' input layout.
    pub fn layout(&self) -> InputLayout {
        self.layout
    }

    /// The hyper-parameters.
    pub fn config(&self) -> &Td3Config {
        &self.cfg
    }

    /// The actor's parameters (names, shapes, values: a copy), as a policy file stores them.
    pub fn actor_named(&self) -> Vec<Named> {
        self.actor.params.named()
    }

    /// Overwrites the actor with `given` (a policy file's parameters: names and shapes must be
    /// this agent's).
    pub fn load_actor(&mut self, given: &[Named]) -> Result<(), String> {
        self.actor.params.load_named("actor", given)
    }

    /// The network state from server observations `[B, 2K+3]`: without trick 1, ζ is dropped.
    pub fn net_input(&self, obs: &Tensor) -> Tensor {
        state(&self.layout, &self.tricks, obs)
    }

    /// π(s) for a row-major batch of observations, in `[-1, 1]^A` (`A` action components per
    /// row), without gradients. A shared fleet actor acts on every UAV's own view of each row
    /// ([`crate::nets::own_views`]): the joint action in the fleet's order.
    pub fn act(&self, obs: &[f32], n: usize) -> Vec<f32> {
        assert_eq!(
            obs.len(),
            n * self.dims.obs,
            "act: {n} observations of {} values",
            self.dims.obs
        );
        let _mode = fpenv::Flush::set(self.cfg.flush_denormals);
        let mut out = vec![0.0f32; self.dims.na * n];
        let mut ws = lock(&self.workspaces[0]);
        let h = self.actor.params.half();
        let rows = self.dims.actor_rows(obs, n);
        Self::lend(&[self.actor.params.flat()], &[], |r, _| {
            passes::act(&self.dims, Flat { f: r[0], h }, &rows, &mut ws, &mut out);
        });
        out
    }

    /// The TD target `y = r + (1 − d)·γ·min(Q1', Q2')(s', clip(π'(s') + clip(ε, ±c), ±1))`, where
    /// `d` is *terminated* (trick 4) or *terminated or truncated* (trick 4 off). `noise` is `ε`
    /// already scaled by the target-noise std, `[B, A]`.
    pub fn target(&self, b: &Batch, noise: &Tensor) -> Tensor {
        let _mode = fpenv::Flush::set(self.cfg.flush_denormals);
        let rows = b.rew.numel();
        let mut y = vec![0.0f32; rows];
        let reads = [
            self.actor_target.params.flat(),
            self.critic_target.params.flat(),
            &b.next_obs,
            noise,
            &b.rew,
            &b.terminated,
            &b.truncated,
        ];
        let mut ws = lock(&self.workspaces[0]);
        let (ha, hc) = (
            self.actor_target.params.half(),
            self.critic_target.params.half(),
        );
        Self::lend(&reads, &[], |r, _| {
            passes::target(
                &self.dims,
                self.target_rule(),
                (Flat { f: r[0], h: ha }, Flat { f: r[1], h: hc }),
                r[2],
                r[3],
                (r[4], r[5], r[6]),
                &mut ws,
                &mut y,
            );
        });
        Tensor::from_slice(&y).view([rows as i64, 1])
    }

    fn target_rule(&self) -> TargetRule {
        TargetRule {
            gamma: self.cfg.gamma as f32,
            noise_clip: self.cfg.target_noise_clip as f32,
            done_or_terminated: self.tricks.done_or_terminated,
        }
    }

    /// One TD3 update on `b`: the critics always; the actor and both targets every
    /// `policy_delay` critic updates.
    pub fn update(&mut self, b: &Batch, noise: &Tensor) -> UpdateStats {
        self.update_marked(b, noise, &mut |_| {})
    }

    /// [`Agent::update`], calling `mark` as each of its phases ends (for a profile: the `prof`
    /// example times them).
    pub fn update_marked(
        &mut self,
        b: &Batch,
        noise: &Tensor,
        mark: &mut dyn FnMut(Phase),
    ) -> UpdateStats {
        // On every thread of the update (the shards take the caller's mode).
        let _mode = fpenv::Flush::set(self.cfg.flush_denormals);
        let ranges = row_ranges(b.rows() as i64, self.shards.len());
        let a2 = self.target_actions(b, noise, &ranges);
        mark(Phase::TargetActions);
        let q = self.target_critics(b, &a2);
        mark(Phase::TargetCritics);
        let y = self.td_targets(b, &q);
        mark(Phase::TdTargets);
        self.updates += 1;
        let delayed = self.updates.is_multiple_of(self.cfg.policy_delay);
        let critic_loss = self.step_critics(b, &y, delayed);
        mark(Phase::Critics);
        let actor_loss = delayed.then(|| self.step_actor(b, &ranges));
        if delayed {
            mark(Phase::Actor);
        }
        UpdateStats {
            critic_loss,
            actor_loss,
        }
    }

    /// Lends the memory of `reads` (shared) and `writes` (unique) to `f` as slices
    /// ([`kernels::with_memory`]). The contract of every pass of the fused backend, stated once:
    /// each tensor lent is the agent's own (a network's flat storage, an Adam moment, a
    /// gradient) or a minibatch's, and no handle to any of them exists outside this crate
    /// (their fields are private, and nothing hands one out), so nothing but `f` reads or
    /// writes them while it runs: a pass holds the agent (mutably when it writes) and the
    /// minibatch borrowed for the whole call.
    #[allow(unsafe_code)]
    fn lend<R>(
        reads: &[&Tensor],
        writes: &[&Tensor],
        f: impl FnOnce(&[&[f32]], Vec<&mut [f32]>) -> R,
    ) -> R {
        // SAFETY: the contract above.
        unsafe { kernels::with_memory(reads, writes, f) }
    }

    /// π'(s') + clipped noise, clipped to the action box: the target policy's actions, the
    /// minibatch's rows split over the threads.
    fn target_actions(&self, b: &Batch, noise: &Tensor, ranges: &[(i64, i64)]) -> Vec<f32> {
        let (d, rule, ws) = (&self.dims, self.target_rule(), &self.workspaces);
        let mut a2 = vec![0.0f32; d.na * b.rows()];
        let h = self.actor_target.params.half();
        let reads = [self.actor_target.params.flat(), &b.next_obs, noise];
        Self::lend(&reads, &[], |r, _| {
            let out = shard_parts(&mut a2, ranges, d.na);
            let actor = Flat { f: r[0], h };
            self.shards.each(&|i| {
                let (mut ws, mut out) = (lock(ws.get(i)?), lock(out.get(i)?));
                let views = d.actor_rows(shard(r[1], ranges[i], d.obs), ranges[i].1 as usize);
                let input = (&views[..], shard(r[2], ranges[i], d.na));
                passes::target_actions(d, rule, actor, input, &mut ws, &mut out);
                Some(())
            });
        });
        a2
    }

    /// Each target critic on the whole minibatch and the target actions, one critic per thread.
    fn target_critics(&self, b: &Batch, a2: &[f32]) -> [Vec<f32>; 2] {
        let (d, ws, n) = (&self.dims, &self.workspaces, self.shards.len());
        let mut q = [vec![0.0f32; b.rows()], vec![0.0f32; b.rows()]];
        let h = self.critic_target.params.half();
        let reads = [self.critic_target.params.flat(), &b.next_obs];
        Self::lend(&reads, &[], |r, _| {
            let critics = passes::critic_nets(d, Flat { f: r[0], h });
            let q: Vec<Mutex<&mut Vec<f32>>> = q.iter_mut().map(Mutex::new).collect();
            self.shards.each(&|i| {
                let mut ws = lock(ws.get(i)?);
                for c in critics_of(i, n) {
                    passes::target_q(d, &critics[c], (r[1], a2), &mut ws, &mut lock(&q[c]));
                }
                Some(())
            });
        });
        q
    }

    /// `y = r + (1 − d)·γ·min(Q1', Q2')`, from the target critics' values.
    fn td_targets(&self, b: &Batch, q: &[Vec<f32>; 2]) -> Vec<f32> {
        let mut y = vec![0.0f32; b.rows()];
        let rule = self.target_rule();
        Self::lend(&[&b.rew, &b.terminated, &b.truncated], &[], |r, _| {
            passes::td_target(rule, (r[0], r[1], r[2]), (&q[0], &q[1]), &mut y);
        });
        y
    }

    /// Each critic's loss, whole-minibatch gradient and Adam step, one critic per thread: the
    /// step reads the gradient on the thread that wrote it. On policy-delay steps (`delayed`)
    /// the target critics move too, in the same pass: the critics do not change between their
    /// step and the actor's, so this equals Polyak after both. Returns the sum of both losses.
    fn step_critics(&mut self, b: &Batch, y: &[f32], delayed: bool) -> f64 {
        let (d, ws, n) = (&self.dims, &self.workspaces, self.shards.len());
        let batch = b.rows();
        let tau = self.cfg.tau as f32;
        let step = self.critic_opt.next_step();
        let (critic, critic_h) = self.critic.params.flat_and_half();
        let (target, target_h) = self.critic_target.params.flat_and_half();
        let writes = [
            critic,
            &self.critic_opt.m,
            &self.critic_opt.v,
            target,
            &self.critic_grad,
        ];
        let shards = &self.shards;
        Self::lend(&[&b.obs, &b.act], &writes, |r, w| {
            let mut w = w.into_iter().map(|w| passes::critic_layers(d, w));
            let mut next = || w.next().expect("five flat tensors");
            let (p, m, v, t, g) = (next(), next(), next(), next(), next());
            let (ph, th) = (
                passes::critic_halves(d, critic_h),
                passes::critic_halves(d, target_h),
            );
            let per_critic: Vec<Mutex<Option<CriticJob<'_>>>> = p
                .into_iter()
                .zip(m)
                .zip(v)
                .zip(t)
                .zip(g)
                .zip(ph.into_iter().zip(th))
                .map(|(((((p, m), v), t), g), (ph, th))| {
                    Mutex::new(Some(CriticJob {
                        c: CriticSlices { p, h: ph, g },
                        m,
                        v,
                        t,
                        th,
                    }))
                })
                .collect();
            let out = shards.each(&|i| {
                let mut ws = lock(ws.get(i)?);
                let losses: Vec<(usize, f64)> = critics_of(i, n)
                    .filter_map(|c| {
                        let job = lock(&per_critic[c]).take()?;
                        let m = job.m.parts();
                        let th: Vec<Option<&mut [u16]>> = match job.th {
                            Some(th) => th.parts().into_iter().map(Some).collect(),
                            None => m.iter().map(|_| None).collect(),
                        };
                        let mut state: Vec<_> = m
                            .into_iter()
                            .zip(job.v.parts())
                            .zip(job.t.parts())
                            .zip(th)
                            .collect();
                        // The step refreshes the critic's bf16 copy and, with its Polyak step,
                        // the target critic's, in its own loop.
                        let mut adam =
                            |i: usize, p: &mut [f32], g: &[f32], h: Option<&mut [u16]>| {
                                let (((m, v), t), th) = &mut state[i];
                                let target = delayed.then_some((&mut **t, tau));
                                let halves = Halves {
                                    params: h,
                                    target: th.as_deref_mut().filter(|_| delayed),
                                };
                                kernels::adam_step(step, (p, m, v), &[g], target, halves);
                            };
                        let input = (r[0], r[1], y);
                        let loss = passes::critic_loss_and_gradient(
                            d, job.c, input, batch, &mut ws, &mut adam,
                        );
                        Some((c, loss))
                    })
                    .collect();
                Some(losses)
            });
            // Summed in critic order, whatever thread ran which.
            let mut losses: Vec<(usize, f64)> = out.into_iter().flatten().flatten().collect();
            losses.sort_by_key(|l| l.0);
            losses.iter().map(|l| l.1).sum::<f64>()
        })
    }

    /// The actor's loss and gradient on row shards, then its Adam step with the Polyak step of
    /// its target (and both bf16 copies) in the same pass. Returns the loss. TD3's `−mean Q1(s,
    /// π(s))`; with the cloning term (`cfg.bc_weight` > 0), TD3+BC's `−mean Q1 / mean |Q1|`
    /// (the divisor a constant) plus the weight times the mean over the labelled rows (those
    /// where Q1(s, a_T) > Q1(s, π(s)) with `cfg.bc_q_filter`) of `|π(s) − a_T|²`, as the
    /// reference backend computes it. Q1 is then evaluated on every shard first (the divisor
    /// and the filter need the whole minibatch's), and again with the gradient.
    fn step_actor(&mut self, b: &Batch, ranges: &[(i64, i64)]) -> f64 {
        let batch = b.rows();
        if self.cfg.bc_weight == 0.0 {
            return self.step_actor_with(b, ranges, Some(-1.0 / batch as f64), None, self.cfg.tau);
        }
        let labels = b
            .teacher
            .as_ref()
            .zip(b.labelled.as_ref())
            .filter(|_| self.bc_weight != 0.0)
            .map(|(t, m)| (to_vec(t), to_vec(m)));
        let filter = labels.is_some() && self.cfg.bc_q_filter;
        let q = self.actor_q(
            b,
            ranges,
            labels.as_ref().filter(|_| filter).map(|l| &l.0[..]),
        );
        let (q_pi, q_teacher): (Vec<f32>, Vec<f32>) = (
            q.iter().flat_map(|(p, _)| p.iter().copied()).collect(),
            q.iter()
                .flat_map(|(_, t)| t.iter().flatten().copied())
                .collect(),
        );
        let mean_abs = q_pi.iter().map(|v| f64::from(v.abs())).sum::<f64>() / batch as f64;
        let scale = f64::from((mean_abs as f32).max(1e-6));
        let q_scale = Some(-1.0 / (batch as f64 * scale));
        let Some((teacher, labelled)) = labels else {
            return self.step_actor_with(b, ranges, q_scale, None, self.cfg.tau);
        };
        let mask: Vec<f32> = (0..batch)
            .map(|r| {
                let better = !filter || q_teacher[r] > q_pi[r];
                if better { labelled[r] } else { 0.0 }
            })
            .collect();
        let count = mask.iter().sum::<f32>().max(1.0);
        let w = self.bc_weight as f32;
        let weights: Vec<f32> = mask.iter().map(|m| w * (m / count)).collect();
        self.step_actor_with(b, ranges, q_scale, Some((&teacher, &weights)), self.cfg.tau)
    }

    /// What the actor's passes read ([`Self::actor_q`], [`Self::step_actor_with`]): the actor's
    /// and the critics' flat parameters, the minibatch's states and actions.
    fn actor_pass_reads<'a>(&'a self, b: &'a Batch) -> [&'a Tensor; 4] {
        [
            self.actor.params.flat(),
            self.critic.params.flat(),
            &b.obs,
            &b.act,
        ]
    }

    /// Q1(s, π(s)) of every row (and Q1(s, a_T) with `teacher` `[B, na]`), shard by shard.
    fn actor_q(
        &self,
        b: &Batch,
        ranges: &[(i64, i64)],
        teacher: Option<&[f32]>,
    ) -> Vec<(Vec<f32>, Option<Vec<f32>>)> {
        let (d, ws) = (&self.dims, &self.workspaces);
        let reads = self.actor_pass_reads(b);
        let (ha, hc) = (self.actor.params.half(), self.critic.params.half());
        let shards = &self.shards;
        Self::lend(&reads, &[], |r, _| {
            let out = shards.each(&|i| {
                let range = *ranges.get(i)?;
                let mut ws = lock(ws.get(i)?);
                let input = (shard(r[2], range, d.obs), shard(r[3], range, d.na));
                let teacher = teacher.map(|t| shard(t, range, d.na));
                let nets = (Flat { f: r[0], h: ha }, Flat { f: r[1], h: hc });
                Some(passes::actor_q(d, nets, input, teacher, &mut ws))
            });
            out.into_iter().flatten().collect()
        })
    }

    /// One Adam step of the actor on the loss of `q_scale` (the Q term's factor, or none) and
    /// `cloning` (the teacher's actions `[B, na]` and each row's weight `[B]`), its target moved
    /// by Polyak's `tau` in the same pass. Returns the loss.
    #[allow(unsafe_code)]
    fn step_actor_with(
        &mut self,
        b: &Batch,
        ranges: &[(i64, i64)],
        q_scale: Option<f64>,
        cloning: Option<(&[f32], &[f32])>,
        tau: f64,
    ) -> f64 {
        let (d, ws) = (&self.dims, &self.workspaces);
        let reads = self.actor_pass_reads(b);
        let (ha, hc) = (self.actor.params.half(), self.critic.params.half());
        let grads: Vec<&Tensor> = self.actor_grads.iter().collect();
        let (shards, heading) = (&self.shards, &self.heading[..]);
        let moves = self.cfg.bc_distance == crate::config::BcDistance::Move;
        let actor_loss = Self::lend(&reads, &grads, |r, grads| {
            let grads: Vec<Mutex<&mut [f32]>> = grads.into_iter().map(Mutex::new).collect();
            let out = shards.each(&|i| {
                // A minibatch smaller than the thread count leaves some threads no rows.
                let range = *ranges.get(i)?;
                let (mut ws, mut g) = (lock(ws.get(i)?), lock(grads.get(i)?));
                let input = (shard(r[2], range, d.obs), shard(r[3], range, d.na));
                let loss = passes::ActorLoss {
                    q_scale,
                    cloning: cloning.map(|(t, w)| passes::Cloning {
                        teacher: shard(t, range, d.na),
                        weights: shard(w, range, 1),
                        heading,
                        moves,
                    }),
                };
                let loss = passes::actor_loss_and_gradient(
                    d,
                    (Flat { f: r[0], h: ha }, Flat { f: r[1], h: hc }),
                    input,
                    &loss,
                    &mut g,
                    &mut ws,
                );
                Some(loss)
            });
            out.into_iter().flatten().sum::<f64>()
        });
        // The bf16 copies of the actor and its target follow in the same pass.
        let (actor, params) = self.actor.params.flat_and_half();
        let (target, target_h) = self.actor_target.params.flat_and_half();
        // SAFETY: `Agent::lend`'s contract: the actor, its target and the gradients are the
        // agent's own, borrowed mutably for the step.
        unsafe {
            self.actor_opt.update(
                &self.shards,
                actor,
                &self.actor_grads[..ranges.len()],
                Some((target, tau)),
                Halves {
                    params,
                    target: target_h,
                },
            );
        }
        actor_loss
    }
}

/// The phases of one fused update, in order ([`Agent::update_marked`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// π'(s') with clipped noise, on row shards.
    TargetActions,
    /// Q1'(s', a') and Q2'(s', a'), one critic per thread.
    TargetCritics,
    /// The TD target from them.
    TdTargets,
    /// Both critics' losses, gradients and Adam steps (with the target critics' Polyak step on
    /// policy-delay updates).
    Critics,
    /// The actor's loss, gradient and Adam step with its target's Polyak step (policy-delay
    /// updates only).
    Actor,
}

/// What one critic's loss, gradient and Adam step write: its parameters, bf16 copy and gradient
/// (for the pass), its Adam moments, its target's parameters and their bf16 copy.
struct CriticJob<'a> {
    c: CriticSlices<'a>,
    m: Layers<&'a mut [f32]>,
    v: Layers<&'a mut [f32]>,
    t: Layers<&'a mut [f32]>,
    th: Option<Layers<&'a mut [u16]>>,
}

/// The critics (0: Q1, 1: Q2) that thread `i` of `n` runs.
fn critics_of(i: usize, n: usize) -> impl Iterator<Item = usize> {
    (0..2).filter(move |c| c % n == i)
}

/// Each range's rows of a row-major buffer of `w` values per row, one lock each.
fn shard_parts<'a>(t: &'a mut [f32], ranges: &[(i64, i64)], w: usize) -> Vec<Mutex<&'a mut [f32]>> {
    let mut rest = t;
    ranges
        .iter()
        .map(|&(_, n)| {
            let (a, b) = std::mem::take(&mut rest).split_at_mut(n as usize * w);
            rest = b;
            Mutex::new(a)
        })
        .collect()
}

/// Rows `[lo, lo + n)` of a row-major batch field of `w` values per row.
fn shard(t: &[f32], (lo, n): (i64, i64), w: usize) -> &[f32] {
    &t[lo as usize * w..(lo + n) as usize * w]
}

/// The fused backend.
impl Backend for Agent {
    fn act(&self, obs: &[f32], n: usize) -> Vec<f32> {
        Agent::act(self, obs, n)
    }

    fn target(&self, b: &Batch, noise: &Tensor) -> Tensor {
        Agent::target(self, b, noise)
    }

    fn update_with_noise(&mut self, b: &Batch, noise: &Tensor) -> UpdateStats {
        Agent::update(self, b, noise)
    }

    fn noise_shape(&self) -> (f64, usize) {
        (self.cfg.target_noise, self.layout.action_dim())
    }

    fn set_bc_weight(&mut self, w: f64) {
        self.bc_weight = w;
    }

    fn imitation_step(&mut self, b: &Batch) -> Option<f64> {
        let (teacher, labelled) = (to_vec(b.teacher.as_ref()?), to_vec(b.labelled.as_ref()?));
        let _mode = fpenv::Flush::set(self.cfg.flush_denormals);
        let count = labelled.iter().sum::<f32>().max(1.0);
        let weights: Vec<f32> = labelled.iter().map(|m| m / count).collect();
        let ranges = row_ranges(b.rows() as i64, self.shards.len());
        // The target set to the actor: Polyak's step with τ = 1 copies exactly.
        Some(self.step_actor_with(b, &ranges, None, Some((&teacher, &weights)), 1.0))
    }

    fn reset_actor(&mut self, rng: &mut ChaCha8Rng) {
        let (actor, _) = initial_weights(self.layout, &self.cfg.hidden.layers(), rng);
        let loaded = self.actor.params.load_named("actor", &actor);
        let copied = self.actor_target.params.load_named("actor_target", &actor);
        assert!(
            loaded.is_ok() && copied.is_ok(),
            "the initial weights have the actor's layout"
        );
        self.actor_opt = Adam::new(self.actor.params.flat(), self.cfg.actor_lr);
    }

    fn updates(&self) -> u64 {
        self.updates
    }

    fn networks(&self) -> Networks {
        Networks {
            actor: self.actor.params.named(),
            actor_target: self.actor_target.params.named(),
            critic: self.critic.params.named(),
            critic_target: self.critic_target.params.named(),
        }
    }

    fn load_networks(&mut self, n: &Networks) -> Result<(), String> {
        // Every network is checked before any is written.
        for (what, p, given) in [
            ("actor", &self.actor.params, &n.actor),
            ("actor_target", &self.actor_target.params, &n.actor_target),
            ("critic", &self.critic.params, &n.critic),
            (
                "critic_target",
                &self.critic_target.params,
                &n.critic_target,
            ),
        ] {
            flat_values(what, &p.layout(), given)?;
        }
        self.actor.params.load_named("actor", &n.actor)?;
        self.actor_target
            .params
            .load_named("actor_target", &n.actor_target)?;
        self.critic.params.load_named("critic", &n.critic)?;
        self.critic_target
            .params
            .load_named("critic_target", &n.critic_target)
    }

    /// The four networks' flat storages (`actor`, `actor_target`, `critic`, `critic_target`)
    /// and both Adams' moments (`adam.actor.m`, …), each one-dimensional.
    fn state(&self) -> State {
        let mut tensors = Tensors::new();
        for (name, p) in self.state_tensors() {
            let v = to_vec(p);
            let n = v.len();
            tensors.insert(name.to_owned(), (v, vec![n]));
        }
        State {
            tensors,
            updates: self.updates,
            actor_step: self.actor_opt.step,
            critic_step: self.critic_opt.step,
        }
    }

    fn load_state(&mut self, s: &State) -> Result<(), String> {
        let mut values = Vec::new();
        for (name, p) in self.state_tensors() {
            values.push(entry(&s.tensors, name, p.numel())?);
        }
        let [actor, actor_target, critic, critic_target, am, av, cm, cv] = values[..] else {
            unreachable!("state_tensors lists eight tensors")
        };
        for (p, v) in [
            (&mut self.actor.params, actor),
            (&mut self.actor_target.params, actor_target),
            (&mut self.critic.params, critic),
            (&mut self.critic_target.params, critic_target),
        ] {
            p.load(v)?;
        }
        tch::no_grad(|| {
            for (m, v) in [
                (&mut self.actor_opt.m, am),
                (&mut self.actor_opt.v, av),
                (&mut self.critic_opt.m, cm),
                (&mut self.critic_opt.v, cv),
            ] {
                m.copy_(&Tensor::from_slice(v));
            }
        });
        self.actor_opt.step = s.actor_step;
        self.critic_opt.step = s.critic_step;
        self.updates = s.updates;
        Ok(())
    }
}

impl Agent {
    /// The tensors of [`Backend::state`], by name, in a fixed order.
    fn state_tensors(&self) -> [(&'static str, &Tensor); 8] {
        [
            ("actor", self.actor.params.flat()),
            ("actor_target", self.actor_target.params.flat()),
            ("critic", self.critic.params.flat()),
            ("critic_target", self.critic_target.params.flat()),
            ("adam.actor.m", &self.actor_opt.m),
            ("adam.actor.v", &self.actor_opt.v),
            ("adam.critic.m", &self.critic_opt.m),
            ("adam.critic.v", &self.critic_opt.v),
        ]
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nets::to_vec;
    use crate::replay::Replay;
    use rand::SeedableRng;
    use tch::Kind;

    fn small() -> Td3Config {
        Td3Config {
            hidden: 16.into(),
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

    /// The four networks' values and the losses after `updates` updates of `cfg`'s networks on
    /// `threads` threads (initial weights from seed 9, minibatches drawn with seed 1).
    type Trained = ([Vec<f32>; 4], Vec<(f64, Option<f64>)>);

    fn trained(cfg: &Td3Config, threads: usize, updates: usize) -> Trained {
        let replay = varied_replay(3, 11);
        let mut a = Agent::new(3, cfg, Tricks::default(), &mut ChaCha8Rng::seed_from_u64(9));
        a.set_threads(threads);
        assert_eq!(a.threads(), threads);
        let mut g = ChaCha8Rng::seed_from_u64(1);
        let rows = cfg.batch_size;
        let noise = Tensor::full([rows as i64, 2], 0.05, (Kind::Float, tch::Device::Cpu));
        let losses = (0..updates)
            .map(|_| {
                let st = a.update(&replay.sample(rows, &mut g), &noise);
                (st.critic_loss, st.actor_loss)
            })
            .collect();
        let nets = [
            a.critic.params.flat(),
            a.actor.params.flat(),
            a.critic_target.params.flat(),
            a.actor_target.params.flat(),
        ]
        .map(to_vec);
        (nets, losses)
    }

    /// The largest difference between two runs' networks.
    fn largest_difference(x: &Trained, y: &Trained) -> f32 {
        let pairs = x.0.iter().zip(&y.0).flat_map(|(a, b)| a.iter().zip(b));
        pairs.fold(0f32, |m, (a, b)| m.max((a - b).abs()))
    }

    #[test]
    fn minibatches_smaller_than_or_uneven_over_the_threads_update_alike() {
        for (batch, threads) in [(1usize, 2usize), (7, 3)] {
            let cfg = Td3Config {
                hidden: 16.into(),
                batch_size: batch,
                ..Td3Config::default()
            };
            let err = largest_difference(&trained(&cfg, 1, 4), &trained(&cfg, threads, 4));
            assert!(
                err < 1e-5,
                "batch {batch} on {threads} threads differs by {err}"
            );
        }
    }

    /// bf16 updates: the same bits run to run on two threads, one thread or two, at the
    /// trainer's widths; the weights' bf16 copies follow every optimiser and Polyak step; and
    /// six updates (three of the actor) stay within bf16's rounding of the f32 updates.
    #[test]
    fn bf16_updates_are_bit_identical_run_to_run_and_track_the_f32_updates() {
        let f32_cfg = Td3Config {
            hidden: 64.into(),
            batch_size: 32,
            ..Td3Config::default()
        };
        let cfg = Td3Config {
            precision: Precision::Bf16,
            ..f32_cfg.clone()
        };
        for threads in [1, 2] {
            let a = trained(&cfg, threads, 6);
            assert_eq!(a, trained(&cfg, threads, 6), "bf16 on {threads} threads");
        }
        let (half, full) = (trained(&cfg, 2, 6), trained(&f32_cfg, 2, 6));
        assert!(half != full, "bf16 products changed nothing");
        // Adam's steps are normalised (a weight moves by about lr each step, whatever its
        // gradient), so where a gradient is near zero its rounding decides the step: compare
        // the whole move of each network instead, which the bf16 updates make in the f32
        // updates' direction (measured: cosines above 0.998).
        let start = trained(&cfg, 2, 0);
        for (i, ((h, f), s)) in half.0.iter().zip(&full.0).zip(&start.0).enumerate() {
            let (dh, df): (Vec<f64>, Vec<f64>) = h
                .iter()
                .zip(f)
                .zip(s)
                .map(|((h, f), s)| (f64::from(h - s), f64::from(f - s)))
                .unzip();
            let dot: f64 = dh.iter().zip(&df).map(|(a, b)| a * b).sum();
            let norm = |v: &[f64]| v.iter().map(|a| a * a).sum::<f64>().sqrt();
            let cos = dot / (norm(&dh) * norm(&df));
            assert!(
                cos > 0.99,
                "network {i}: the bf16 move is at {cos} cosine of the f32 one"
            );
        }
        for (h, f) in half.1.iter().zip(&full.1) {
            assert!((h.0 - f.0).abs() <= 0.02 * f.0.abs(), "{h:?} vs {f:?}");
        }
        // The copies hold the bf16 of the stepped weights, the targets' included.
        let replay = varied_replay(3, 11);
        let mut a = Agent::new(
            3,
            &cfg,
            Tricks::default(),
            &mut ChaCha8Rng::seed_from_u64(9),
        );
        let noise = Tensor::zeros([32, 2], (Kind::Float, tch::Device::Cpu));
        let mut g = ChaCha8Rng::seed_from_u64(2);
        for _ in 0..4 {
            a.update(&replay.sample(32, &mut g), &noise);
        }
        for p in [
            &a.actor.params,
            &a.critic.params,
            &a.actor_target.params,
            &a.critic_target.params,
        ] {
            let want: Vec<u16> = to_vec(p.flat())
                .iter()
                .map(|v| crate::bf16::from_f32(*v))
                .collect();
            assert_eq!(p.half().expect("a bf16 copy"), &want[..]);
        }
        // f32 agents keep no copies.
        let a = Agent::new(
            3,
            &f32_cfg,
            Tricks::default(),
            &mut ChaCha8Rng::seed_from_u64(9),
        );
        assert!(a.actor.params.half().is_none() && a.critic_target.params.half().is_none());
    }

    #[test]
    fn updates_on_two_threads_are_bit_identical_run_to_run_and_close_to_one_thread() {
        let cfg = Td3Config {
            hidden: 32.into(),
            batch_size: 16,
            ..Td3Config::default()
        };
        let (one, two) = (trained(&cfg, 1, 6), trained(&cfg, 2, 6));
        assert_eq!(
            two,
            trained(&cfg, 2, 6),
            "two threads must give the same bits every run"
        );
        let err = largest_difference(&one, &two);
        assert!(err < 1e-5, "one vs two threads differ by {err}");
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
        assert_eq!(no_info.net_input(&obs).size(), [4, 12]);
        assert_eq!(full.net_input(&obs).size(), [4, 13]);
        // Spread: a 3 → 2K layer feeds [b, c, spread] (4K) to the first hidden layer.
        assert_eq!(full.actor.params.names()[0], "spread.w");
        assert_eq!(full.layout.feature_dim(), 20);
        assert_eq!(no_spread.actor.params.names()[0], "l1.w");
        assert_eq!(no_spread.layout.feature_dim(), 13);
        assert_eq!(no_info.layout.low_dim(), 2);
        let obs = to_vec(&obs);
        assert_eq!(no_info.act(&obs, 4).len(), 8);
        assert_eq!(no_spread.act(&obs, 4).len(), 8);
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

    /// The fused backend's state round trips exactly, and one that does not fit is refused
    /// whole, naming the tensor.
    #[test]
    fn the_state_round_trips_and_a_state_that_does_not_fit_changes_nothing() {
        let c = small();
        let mut a = Agent::new(4, &c, Tricks::default(), &mut ChaCha8Rng::seed_from_u64(1));
        let r = varied_replay(4, 3);
        let mut g = ChaCha8Rng::seed_from_u64(4);
        for _ in 0..3 {
            let b = r.sample(c.batch_size, &mut g);
            Backend::update(&mut a, &b, &mut g);
        }
        let saved = Backend::state(&a);
        let mut b = Agent::new(4, &c, Tricks::default(), &mut ChaCha8Rng::seed_from_u64(2));
        b.load_state(&saved).unwrap();
        assert_eq!(Backend::state(&b), saved);
        let mut cut = saved.clone();
        cut.tensors.get_mut("adam.critic.v").unwrap().0.truncate(5);
        let before = Backend::state(&a);
        let e = a.load_state(&cut).unwrap_err();
        assert!(e.starts_with("adam.critic.v: expected"), "{e}");
        assert_eq!(Backend::state(&a), before);
    }
}
