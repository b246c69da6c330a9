//! The reference backend: TD3-TDCTM written with tch's tensors and autograd, the way CleanRL's
//! `td3_continuous_action.py` writes TD3, for any list of hidden layers.
//!
//! It is slow and plain on purpose: each network is a list of dense layers, the losses are
//! autograd's, Adam is PyTorch's single-tensor rule written out. It is the algorithm's definition:
//! the fused backend ([`crate::td3::Agent`]) computes the same update with hand-written passes,
//! and the tests hold the two equal on the same weights and minibatches.
//!
//! It stands on its own: it draws its initial weights itself (the fused backend's, from the same
//! generator: [`crate::nets::initial_weights`]), owns its state ([`Backend::state`], in its own
//! names) and can have what the fused backend has not: LayerNorm after each hidden layer of the
//! critics (`td3.critic_layer_norm`) and n-step returns (`td3.n_step`, the TD target's
//! discount per transition). The behaviour-cloning term on the actor towards a teacher's
//! actions (`td3.bc_weight`, `td3.bc_q_filter`) was written here first; the fused backend now
//! computes it too, held equal by the tests.
//!
//! Where the algorithm lives, for a reader who wants to change it:
//! - the networks: `Mlp::new` and `Mlp::forward`;
//! - the TD target: [`Backend::target`] for [`Reference`];
//! - the losses and the update: [`Backend::update_with_noise`] for [`Reference`], the actor's
//!   loss in `Reference::actor_loss`;
//! - the optimiser: `Adam::step`; the targets' update: `polyak`.

use rand_chacha::ChaCha8Rng;
use tch::{Kind, Tensor};

use crate::backend::{Backend, Named, Networks, State, Tensors, UpdateStats, entry};
use crate::config::{BcDistance, Td3Config, Tricks};
use crate::nets::{InputLayout, Shape, flat_values, fourier_matrix, initial_weights};
use crate::replay::Batch;

/// LayerNorm's ε (PyTorch's default).
const LAYER_NORM_EPS: f64 = 1e-5;

/// A parameter, zero until loaded, with gradients.
fn leaf(shape: &[i64]) -> Tensor {
    Tensor::zeros(shape, (Kind::Float, tch::Device::Cpu)).set_requires_grad(true)
}

/// A dense layer `y = x·w + b`, `w` `[in, out]`.
#[derive(Debug)]
struct Dense {
    w: Tensor,
    b: Tensor,
}

impl Dense {
    fn new(inputs: i64, outputs: i64) -> Self {
        Self {
            w: leaf(&[inputs, outputs]),
            b: leaf(&[outputs]),
        }
    }

    fn forward(&self, x: &Tensor) -> Tensor {
        x.matmul(&self.w) + &self.b
    }
}

/// LayerNorm over a layer's units with a gain and a bias (`nn.LayerNorm(n)`: gain 1, bias 0).
#[derive(Debug)]
struct Norm {
    g: Tensor,
    b: Tensor,
}

impl Norm {
    fn new(n: i64) -> Self {
        let g = Tensor::ones([n], (Kind::Float, tch::Device::Cpu)).set_requires_grad(true);
        Self { g, b: leaf(&[n]) }
    }

    fn forward(&self, x: &Tensor) -> Tensor {
        let n = self.g.size()[0];
        x.layer_norm([n], Some(&self.g), Some(&self.b), LAYER_NORM_EPS, false)
    }
}

/// An actor or one critic: the optional dimension-spread layer, the hidden layers (each
/// optionally followed by a LayerNorm), the output.
#[derive(Debug)]
struct Mlp {
    spread: Option<Dense>,
    layers: Vec<Dense>,
    /// One per hidden layer, or none.
    norms: Vec<Norm>,
    /// The actor's fixed Fourier-feature matrix `[position_dim, features]` (`td3.fourier`),
    /// no gradient: stored and loaded with the parameters, never stepped.
    fourier: Option<Tensor>,
}

impl Mlp {
    /// `extra` inputs (the critic's action) join the features before the first hidden layer;
    /// `fourier` columns of Fourier features (0: none) follow them. The dense layers (and the
    /// Fourier matrix) are zero until loaded ([`Reference::new`] loads the initial weights).
    fn new(
        layout: &InputLayout,
        hidden: &[i64],
        extra: i64,
        outputs: i64,
        norm: bool,
        fourier: usize,
    ) -> Self {
        let spread = layout
            .dimension_spread
            .then(|| Dense::new(layout.low_dim() as i64, 2 * layout.k as i64));
        let fourier = (fourier > 0).then(|| {
            Tensor::zeros(
                [layout.position_dim() as i64, fourier as i64],
                (Kind::Float, tch::Device::Cpu),
            )
        });
        let width = fourier.as_ref().map_or(0, |w| 2 * w.size()[1]);
        let mut widths = vec![layout.feature_dim() as i64 + extra + width];
        widths.extend_from_slice(hidden);
        widths.push(outputs);
        let layers = widths.windows(2).map(|w| Dense::new(w[0], w[1])).collect();
        let norms = if norm {
            hidden.iter().map(|&n| Norm::new(n)).collect()
        } else {
            Vec::new()
        };
        Self {
            spread,
            layers,
            norms,
            fourier,
        }
    }

    /// `[b, c, relu(spread(low))]` (trick 3) or the state itself, then `sin(p·W)` and
    /// `cos(p·W)` with the Fourier features (`p` the state's position values), then `extra`.
    fn features(&self, layout: &InputLayout, s: &Tensor, extra: Option<&Tensor>) -> Tensor {
        let mut parts = match &self.spread {
            Some(sp) => {
                let (bc, low) = layout.split(s);
                vec![bc, sp.forward(&low).relu()]
            }
            None => vec![s.shallow_clone()],
        };
        if let Some(w) = &self.fourier {
            let p = s.narrow(1, 2 * layout.k as i64, layout.position_dim() as i64);
            let z = p.matmul(w);
            parts.extend([z.sin(), z.cos()]);
        }
        parts.extend(extra.map(Tensor::shallow_clone));
        Tensor::cat(&parts, 1)
    }

    /// The hidden layers (dense, LayerNorm when on, ReLU), then the output layer (no activation).
    fn forward(&self, layout: &InputLayout, s: &Tensor, extra: Option<&Tensor>) -> Tensor {
        let mut x = self.features(layout, s, extra);
        let last = self.layers.len() - 1;
        for (i, l) in self.layers.iter().enumerate() {
            x = l.forward(&x);
            if i < last {
                if let Some(n) = self.norms.get(i) {
                    x = n.forward(&x);
                }
                x = x.relu();
            }
        }
        x
    }

    /// The dense layers' parameters: `spread.*`, `l1.*` … `out.*` (the fused layout's).
    fn dense(&self) -> Vec<(String, &Tensor)> {
        let mut v = Vec::new();
        if let Some(sp) = &self.spread {
            v.extend([
                ("spread.w".to_owned(), &sp.w),
                ("spread.b".to_owned(), &sp.b),
            ]);
        }
        let n = self.layers.len();
        for (i, d) in self.layers.iter().enumerate() {
            let l = if i + 1 == n {
                "out".to_owned()
            } else {
                format!("l{}", i + 1)
            };
            v.extend([(format!("{l}.w"), &d.w), (format!("{l}.b"), &d.b)]);
        }
        v
    }

    /// Every parameter with its name, in storage order: the dense layers', then the LayerNorms'
    /// (`ln1.g`, `ln1.b`, …).
    fn named(&self) -> Vec<(String, &Tensor)> {
        let mut v = self.dense();
        for (i, n) in self.norms.iter().enumerate() {
            v.extend([
                (format!("ln{}.g", i + 1), &n.g),
                (format!("ln{}.b", i + 1), &n.b),
            ]);
        }
        v
    }

    /// What a network's state holds: its parameters ([`Self::named`]), then the fixed Fourier
    /// matrix (`fourier.w`) when it has one.
    fn stored(&self) -> Vec<(String, &Tensor)> {
        let mut v = self.named();
        v.extend(self.fourier.iter().map(|w| ("fourier.w".to_owned(), w)));
        v
    }

    /// The parameters the optimiser steps and Polyak averages (not the Fourier matrix).
    fn parameters(&self) -> Vec<&Tensor> {
        self.named().into_iter().map(|(_, p)| p).collect()
    }

    fn names(&self) -> Vec<String> {
        self.named().into_iter().map(|(n, _)| n).collect()
    }

    /// A copy with its own storage (a target network).
    fn deep_clone(&self) -> Self {
        let copy = |t: &Tensor| t.detach().copy().set_requires_grad(true);
        let dense = |d: &Dense| Dense {
            w: copy(&d.w),
            b: copy(&d.b),
        };
        Self {
            spread: self.spread.as_ref().map(dense),
            layers: self.layers.iter().map(dense).collect(),
            norms: self
                .norms
                .iter()
                .map(|n| Norm {
                    g: copy(&n.g),
                    b: copy(&n.b),
                })
                .collect(),
            fourier: self.fourier.as_ref().map(|w| w.detach().copy()),
        }
    }
}

/// PyTorch's single-tensor Adam on a list of parameters, with the state a checkpoint can save.
#[derive(Debug)]
struct Adam {
    lr: f64,
    betas: (f64, f64),
    eps: f64,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    step: i32,
}

impl Adam {
    fn new(params: &[&Tensor], lr: f64) -> Self {
        Self {
            lr,
            betas: (0.9, 0.999),
            eps: 1e-8,
            m: params.iter().map(|p| p.detach().zeros_like()).collect(),
            v: params.iter().map(|p| p.detach().zeros_like()).collect(),
            step: 0,
        }
    }

    /// `loss.backward(); optimizer.step()` for `params` (gradients of `loss` by autograd).
    fn step(&mut self, loss: &Tensor, params: &[&Tensor]) {
        let grads = Tensor::run_backward(&[loss], params, false, false);
        self.step += 1;
        let (b1, b2) = self.betas;
        let bc1 = 1.0 - b1.powi(self.step);
        let bc2 = 1.0 - b2.powi(self.step);
        tch::no_grad(|| {
            for (i, (p, g)) in params.iter().zip(&grads).enumerate() {
                let _ = self.m[i].lerp_(g, 1.0 - b1);
                let _ = self.v[i].g_mul_scalar_(b2).addcmul_(g, &(g * (1.0 - b2)));
                let denom = self.v[i].sqrt() / bc2.sqrt() + self.eps;
                let mut p = p.shallow_clone();
                let _ = p.addcdiv_(&(&self.m[i] * (-self.lr / bc1)), &denom);
            }
        });
    }
}

/// `target ← τ·online + (1 − τ)·target`, parameter by parameter.
fn polyak(online: &Mlp, target: &Mlp, tau: f64) {
    tch::no_grad(|| {
        for (p, t) in online.parameters().into_iter().zip(target.parameters()) {
            let mut t = t.shallow_clone();
            let _ = t.lerp_(p, tau);
        }
    });
}

/// `[1, A]` for `shape`'s actions: 1 at each UAV's heading component (`[θ, v(, h)]` per UAV).
fn heading_mask(shape: Shape) -> Tensor {
    let (na, per) = (shape.action_dim(), shape.per_uav());
    let mask: Vec<f32> = (0..na).map(|j| f32::from(u8::from(j % per == 0))).collect();
    Tensor::from_slice(&mask).view([1, na as i64])
}

/// A tensor's values, row-major.
fn values(t: &Tensor) -> Vec<f32> {
    Vec::<f32>::try_from(t.detach().reshape(-1)).unwrap_or_default()
}

/// Copies `v` into the parameter `p` (no autograd).
fn write(p: &Tensor, v: &[f32]) {
    tch::no_grad(|| {
        let mut p = p.shallow_clone();
        p.copy_(&Tensor::from_slice(v).view(p.size().as_slice()));
    });
}

/// TD3-TDCTM on tch's autograd.
#[derive(Debug)]
pub struct Reference {
    layout: InputLayout,
    cfg: Td3Config,
    tricks: Tricks,
    actor: Mlp,
    actor_target: Mlp,
    q1: Mlp,
    q2: Mlp,
    q1_target: Mlp,
    q2_target: Mlp,
    actor_opt: Adam,
    critic_opt: Adam,
    updates: u64,
    /// The behaviour-cloning term's weight now (`cfg.bc_weight` until the trainer sets it).
    bc_weight: f64,
    /// `[1, A]`: 1 at each UAV's heading component, 0 elsewhere ([`Reference::action_gap`]).
    heading: Tensor,
}

impl Reference {
    /// A fresh learner for `shape` (K nodes, or K nodes and a fleet) with the hidden layers
    /// `hidden` (any number, any widths), LayerNorm in the critics when
    /// `cfg.critic_layer_norm`; the dense layers' weights drawn from `rng` as the fused backend
    /// draws them ([`initial_weights`]: PyTorch's `nn.Linear` initialisation), so both backends
    /// start from the same bits; targets start as copies.
    pub fn new(
        shape: impl Into<Shape>,
        hidden: &[i64],
        cfg: &Td3Config,
        tricks: Tricks,
        rng: &mut ChaCha8Rng,
    ) -> Self {
        let shape: Shape = shape.into();
        let layout = InputLayout {
            fourier: cfg.fourier.map_or(0, |f| f.features),
            ..InputLayout::of_learner(shape, tricks, cfg.fleet)
        };
        let na = layout.action_dim() as i64;
        let norm = cfg.critic_layer_norm;
        let outputs = layout.actor_outputs() as i64;
        let actor = Mlp::new(&layout, hidden, 0, outputs, false, layout.fourier);
        let q1 = Mlp::new(&layout, hidden, na, 1, norm, 0);
        let q2 = Mlp::new(&layout, hidden, na, 1, norm, 0);
        let (a0, c0) = initial_weights(layout, hidden, rng);
        for ((_, p), w) in actor.dense().into_iter().zip(&a0) {
            write(p, &w.values);
        }
        // The Fourier matrix is drawn after every network's weights (the actor's first layer
        // is wider with it; without it nothing more is drawn).
        if let (Some(w), Some(f)) = (&actor.fourier, cfg.fourier) {
            write(w, &fourier_matrix(&layout, f.scale, rng).values);
        }
        for (((_, p1), (_, p2)), w) in q1.dense().into_iter().zip(q2.dense()).zip(&c0) {
            let half = w.values.len() / 2;
            write(p1, &w.values[..half]);
            write(p2, &w.values[half..]);
        }
        let actor_opt = Adam::new(&actor.parameters(), cfg.actor_lr);
        let critic_params: Vec<&Tensor> =
            q1.parameters().into_iter().chain(q2.parameters()).collect();
        let critic_opt = Adam::new(&critic_params, cfg.critic_lr);
        Self {
            layout,
            cfg: cfg.clone(),
            tricks,
            actor_target: actor.deep_clone(),
            q1_target: q1.deep_clone(),
            q2_target: q2.deep_clone(),
            actor,
            q1,
            q2,
            actor_opt,
            critic_opt,
            updates: 0,
            bc_weight: cfg.bc_weight,
            heading: heading_mask(layout.shape()),
        }
    }

    /// The network state from server observations: without trick 1, ζ is dropped.
    fn net_input(&self, obs: &Tensor) -> Tensor {
        obs.narrow(1, 0, self.layout.state_dim() as i64)
    }

    fn pi(&self, net: &Mlp, s: &Tensor) -> Tensor {
        net.forward(&self.layout, s, None).tanh()
    }

    /// The joint action of the states `s` (network inputs): π(s), or with a shared actor
    /// `[π(view_0), …, π(view_{M−1})]`, where view_r is `s` with the UAVs' positions rotated by r
    /// ([`crate::nets::own_views`]). For a lane's observation that is every UAV's action in the
    /// fleet's order; for UAV m's own view it is the fleet's action as m sees it (its own
    /// first).
    fn joint_pi(&self, net: &Mlp, s: &Tensor) -> Tensor {
        if !self.layout.shared_actor {
            return self.pi(net, s);
        }
        let parts: Vec<Tensor> = (0..self.layout.uavs)
            .map(|r| self.pi(net, &self.rotated(s, r)))
            .collect();
        Tensor::cat(&parts, 1)
    }

    /// The states `s` with the UAVs' positions rotated by `r`: UAV r's first
    /// ([`crate::nets::view_columns`]).
    fn rotated(&self, s: &Tensor, r: usize) -> Tensor {
        if r == 0 {
            return s.shallow_clone();
        }
        let width = s.size()[1] as usize;
        let columns: Vec<i64> = crate::nets::view_columns(self.layout.shape(), width, r)
            .into_iter()
            .map(|c| c as i64)
            .collect();
        s.index_select(1, &Tensor::from_slice(&columns).to_device(s.device()))
    }

    /// The actor's action for the first UAV of each row of `s`, and the other UAVs' actions as
    /// `b` holds them (MADDPG's actor update), when the actor is shared; π(s) otherwise.
    fn own_pi(&self, b: &Batch, s: &Tensor) -> Tensor {
        let pi = self.pi(&self.actor, s);
        if !self.layout.shared_actor {
            return pi;
        }
        let d = self.layout.actor_outputs() as i64;
        let na = self.layout.action_dim() as i64;
        Tensor::cat(&[pi, b.act.narrow(1, d, na - d)], 1)
    }

    /// The layout of the networks' inputs.
    pub fn layout(&self) -> InputLayout {
        self.layout
    }

    /// Overwrites the actor and its target with `given` (names and shapes must match; nothing
    /// is written otherwise), for acting with a policy file's actor.
    pub fn load_actor(&mut self, given: &[Named]) -> Result<(), String> {
        flat_values("actor", &layout_of(&self.actor, false), given)?;
        load_single(&self.actor, given);
        load_single(&self.actor_target, given);
        Ok(())
    }

    fn q(&self, net: &Mlp, s: &Tensor, a: &Tensor) -> Tensor {
        net.forward(&self.layout, s, Some(a))
    }

    /// The actor's loss on the minibatch `b` (its states `s`): TD3's −mean Q1(s, π(s)) or, with
    /// behaviour cloning (`cfg.bc_weight` > 0), TD3+BC's −mean Q1(s, π(s)) / mean |Q1| (the
    /// divisor held constant) plus the weight times the mean over the rows with a teacher's
    /// action a_T (those where Q1(s, a_T) > Q1(s, π(s)) with `cfg.bc_q_filter`) of
    /// |π(s) − a_T|².
    fn actor_loss(&self, b: &Batch, s: &Tensor) -> Tensor {
        let pi = self.own_pi(b, s);
        let q = self.q(&self.q1, s, &pi);
        if self.cfg.bc_weight == 0.0 {
            return -q.mean(Kind::Float);
        }
        let scale = q.abs().mean(Kind::Float).detach().clamp_min(1e-6);
        let rl = -q.mean(Kind::Float) / scale;
        let (Some(teacher), Some(labelled)) = (&b.teacher, &b.labelled) else {
            return rl;
        };
        if self.bc_weight == 0.0 {
            return rl;
        }
        let mask = if self.cfg.bc_q_filter {
            let better = tch::no_grad(|| {
                self.q(&self.q1, s, teacher)
                    .gt_tensor(&q.detach())
                    .to_kind(Kind::Float)
            });
            labelled * better
        } else {
            labelled.shallow_clone()
        };
        let own = pi.narrow(1, 0, self.layout.actor_outputs() as i64);
        let sq = self.cloning_gap(&own, teacher);
        let bc = (sq * &mask).sum(Kind::Float) / mask.sum(Kind::Float).clamp_min(1.0);
        rl + self.bc_weight * bc
    }

    /// The cloning term's squared distance `[B, 1]` between the actor's outputs `a` and the
    /// teacher's actions `b` (their first components, as many as `a` has), as
    /// `cfg.bc_distance` measures it.
    fn cloning_gap(&self, a: &Tensor, b: &Tensor) -> Tensor {
        match self.cfg.bc_distance {
            BcDistance::Action => {
                self.action_gap(a, b)
                    .square()
                    .sum_dim_intlist(1, true, Kind::Float)
            }
            BcDistance::Move => {
                let w = a.size()[1];
                let per = self.layout.shape().per_uav() as i64;
                let pick = |keep: &dyn Fn(i64) -> bool| {
                    let idx: Vec<i64> = (0..w).filter(|&j| keep(j % per)).collect();
                    Tensor::from_slice(&idx).to_device(a.device())
                };
                let (heads, speeds, rest) =
                    (pick(&|j| j == 0), pick(&|j| j == 1), pick(&|j| j > 1));
                let b = b.narrow(1, 0, w);
                // A UAV's move over v_max·δ: (v/v_max)(cos θ, sin θ), θ = π(a₀ + 1), v/v_max = (a₁ + 1)/2.
                let moves = |x: &Tensor| {
                    let theta = (x.index_select(1, &heads) + 1.0) * std::f64::consts::PI;
                    let v = (x.index_select(1, &speeds) + 1.0) * 0.5;
                    (&v * theta.cos(), v * theta.sin())
                };
                let ((ax, ay), (bx, by)) = (moves(a), moves(&b));
                let d = Tensor::cat(
                    &[
                        ax - bx,
                        ay - by,
                        a.index_select(1, &rest) - b.index_select(1, &rest),
                    ],
                    1,
                );
                d.square().sum_dim_intlist(1, true, Kind::Float)
            }
        }
    }

    /// `a − b` for actions in the actor's space, each UAV's heading component taken the short
    /// way round: `a₀ = −1` and `a₀ = 1` are the same heading (θ = 0 and 2π, §5's map), so its
    /// difference is brought into `[−1, 1]` (period 2). `a` may be a shared actor's own action
    /// (the first UAV's components of `b`).
    fn action_gap(&self, a: &Tensor, b: &Tensor) -> Tensor {
        let w = a.size()[1];
        let d = a - b.narrow(1, 0, w);
        let wrap = (&d / 2.0).round() * 2.0 * self.heading.narrow(1, 0, w);
        d - wrap
    }

    /// One Adam step of the actor on `loss`.
    fn step_actor(&mut self, loss: &Tensor) {
        let params: Vec<Tensor> = self
            .actor
            .parameters()
            .into_iter()
            .map(Tensor::shallow_clone)
            .collect();
        self.actor_opt
            .step(loss, &params.iter().collect::<Vec<_>>());
    }

    fn critic_parameters(&self) -> Vec<&Tensor> {
        self.q1
            .parameters()
            .into_iter()
            .chain(self.q2.parameters())
            .collect()
    }

    /// Every tensor of [`Backend::state`] by name, in a fixed order: each network's parameters
    /// (`actor.l1.w`, …, `q2_target.out.b`), then each Adam's moments, per parameter
    /// (`adam.actor.m.l1.w`, …, `adam.critic.v.q2.out.b`).
    fn state_tensors(&self) -> Vec<(String, &Tensor)> {
        let mut v = Vec::new();
        for (net, m) in [
            ("actor", &self.actor),
            ("actor_target", &self.actor_target),
            ("q1", &self.q1),
            ("q2", &self.q2),
            ("q1_target", &self.q1_target),
            ("q2_target", &self.q2_target),
        ] {
            v.extend(
                m.stored()
                    .into_iter()
                    .map(|(n, p)| (format!("{net}.{n}"), p)),
            );
        }
        let actor_names = self.actor.names();
        let critic_names: Vec<String> = [("q1", &self.q1), ("q2", &self.q2)]
            .into_iter()
            .flat_map(|(q, m)| m.names().into_iter().map(move |n| format!("{q}.{n}")))
            .collect();
        for (opt, names, adam) in [
            ("actor", &actor_names, &self.actor_opt),
            ("critic", &critic_names, &self.critic_opt),
        ] {
            for (moment, ts) in [("m", &adam.m), ("v", &adam.v)] {
                v.extend(
                    names
                        .iter()
                        .zip(ts)
                        .map(|(n, t)| (format!("adam.{opt}.{moment}.{n}"), t)),
                );
            }
        }
        v
    }
}

/// The reference as the definition the fused passes are tested against (`passes.rs`'s tests):
/// its networks' values, and autograd's gradients laid out as the fused backend stores its
/// parameters.
#[cfg(test)]
impl Reference {
    /// A reference holding the fused layout's `actor` and `critic` parameters (the targets the
    /// same), for the networks of `layout` with the hidden layers `hidden`.
    pub(crate) fn holding(
        layout: InputLayout,
        hidden: &[i64],
        actor: Vec<Named>,
        critic: Vec<Named>,
    ) -> Self {
        let tricks = Tricks {
            information_enhancement: layout.information_enhancement,
            dimension_spread: layout.dimension_spread,
            ..Tricks::default()
        };
        let mut rng = <ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
        let mut r = Self::new(
            layout.shape(),
            hidden,
            &Td3Config::default(),
            tricks,
            &mut rng,
        );
        r.load_networks(&Networks {
            actor_target: actor.clone(),
            actor,
            critic_target: critic.clone(),
            critic,
        })
        .expect("the fused layout's parameters");
        r
    }

    /// π(s) for server observations `[B, obs_dim]`, on the tape.
    pub(crate) fn policy(&self, obs: &Tensor) -> Tensor {
        self.pi(&self.actor, &self.net_input(obs))
    }

    /// `[Q1, Q2]` as `[2, B, 1]` for server observations and actions, on the tape.
    pub(crate) fn critics(&self, obs: &Tensor, a: &Tensor) -> Tensor {
        let s = self.net_input(obs);
        Tensor::stack(&[self.q(&self.q1, &s, a), self.q(&self.q2, &s, a)], 0)
    }

    /// `d loss / d actor`, flat in the fused actor's storage order.
    pub(crate) fn actor_gradient(&self, loss: &Tensor) -> Tensor {
        let grads = Tensor::run_backward(&[loss], &self.actor.parameters(), false, false);
        Tensor::cat(&grads.iter().map(|g| g.reshape(-1)).collect::<Vec<_>>(), 0)
    }

    /// `d loss / d (Q1, Q2)`, flat in the fused critics' storage order (per parameter, Q1's
    /// block then Q2's).
    pub(crate) fn critic_gradient(&self, loss: &Tensor) -> Tensor {
        let (p1, p2) = (self.q1.parameters(), self.q2.parameters());
        let n = p1.len();
        let params: Vec<&Tensor> = p1.into_iter().chain(p2).collect();
        let g = Tensor::run_backward(&[loss], &params, false, false);
        let flat: Vec<Tensor> = (0..n)
            .flat_map(|i| [g[i].reshape(-1), g[n + i].reshape(-1)])
            .collect();
        Tensor::cat(&flat, 0)
    }
}

/// Q1 and Q2 of one layer stacked as the fused critic stores them: `[2, …]`, biases (and
/// LayerNorm parameters) `[2, 1, n]`.
fn stack(q1: &Mlp, q2: &Mlp) -> Vec<Named> {
    q1.named()
        .into_iter()
        .zip(q2.parameters())
        .map(|((name, a), b)| {
            let t = Tensor::stack(&[a.detach(), b.detach()], 0);
            let t = if t.dim() == 2 { t.unsqueeze(1) } else { t };
            Named {
                name,
                shape: t.size(),
                values: values(&t),
            }
        })
        .collect()
}

fn single(net: &Mlp) -> Vec<Named> {
    net.stored()
        .into_iter()
        .map(|(name, p)| Named {
            name,
            shape: p.size(),
            values: values(p),
        })
        .collect()
}

/// The names and shapes `net`'s parameters have in [`Networks`]: their own, or stacked for a
/// pair of critics (`[2, …]`, a vector `[2, 1, n]`).
fn layout_of(net: &Mlp, stacked: bool) -> Vec<(String, Vec<i64>)> {
    net.stored()
        .into_iter()
        .map(|(n, p)| {
            if !stacked {
                return (n, p.size());
            }
            let mut s = vec![2];
            if p.dim() == 1 {
                s.push(1);
            }
            s.extend(p.size());
            (n, s)
        })
        .collect()
}

fn load_single(net: &Mlp, given: &[Named]) {
    for ((_, p), g) in net.stored().into_iter().zip(given) {
        write(p, &g.values);
    }
}

fn load_stacked(q1: &Mlp, q2: &Mlp, given: &[Named]) {
    for (g, (a, b)) in given
        .iter()
        .zip(q1.parameters().into_iter().zip(q2.parameters()))
    {
        let half = g.values.len() / 2;
        write(a, &g.values[..half]);
        write(b, &g.values[half..]);
    }
}

impl Backend for Reference {
    fn act(&self, obs: &[f32], n: usize) -> Vec<f32> {
        let o = Tensor::from_slice(obs).view([n as i64, -1]);
        let a = tch::no_grad(|| self.joint_pi(&self.actor, &self.net_input(&o)));
        values(&a)
    }

    fn target(&self, b: &Batch, noise: &Tensor) -> Tensor {
        tch::no_grad(|| {
            let s2 = self.net_input(&b.next_obs);
            let c = self.cfg.target_noise_clip;
            let a2 = (self.joint_pi(&self.actor_target, &s2) + noise.clamp(-c, c)).clamp(-1.0, 1.0);
            let q = self
                .q(&self.q1_target, &s2, &a2)
                .minimum(&self.q(&self.q2_target, &s2, &a2));
            let done = if self.tricks.done_or_terminated {
                b.terminated.shallow_clone()
            } else {
                (&b.terminated + &b.truncated).clamp_max(1.0)
            };
            match (&b.discount, self.cfg.n_step) {
                // n-step returns: each row's own γᵏ.
                (Some(g), n) if n > 1 => &b.rew + (1.0 - done) * g * q,
                _ => &b.rew + (1.0 - done) * self.cfg.gamma * q,
            }
        })
    }

    fn update_with_noise(&mut self, b: &Batch, noise: &Tensor) -> UpdateStats {
        let y = self.target(b, noise);
        let s = self.net_input(&b.obs);
        let q1 = self.q(&self.q1, &s, &b.act);
        let q2 = self.q(&self.q2, &s, &b.act);
        let critic_loss =
            q1.mse_loss(&y, tch::Reduction::Mean) + q2.mse_loss(&y, tch::Reduction::Mean);
        let params: Vec<Tensor> = self
            .critic_parameters()
            .into_iter()
            .map(Tensor::shallow_clone)
            .collect();
        self.critic_opt
            .step(&critic_loss, &params.iter().collect::<Vec<_>>());
        self.updates += 1;
        let mut stats = UpdateStats {
            critic_loss: critic_loss.double_value(&[]),
            actor_loss: None,
        };
        if self.updates.is_multiple_of(self.cfg.policy_delay) {
            let actor_loss = self.actor_loss(b, &s);
            self.step_actor(&actor_loss);
            stats.actor_loss = Some(actor_loss.double_value(&[]));
            let tau = self.cfg.tau;
            polyak(&self.q1, &self.q1_target, tau);
            polyak(&self.q2, &self.q2_target, tau);
            polyak(&self.actor, &self.actor_target, tau);
        }
        stats
    }

    fn noise_shape(&self) -> (f64, usize) {
        (self.cfg.target_noise, self.layout.action_dim())
    }

    fn set_bc_weight(&mut self, w: f64) {
        self.bc_weight = w;
    }

    fn imitation_step(&mut self, b: &Batch) -> Option<f64> {
        let (teacher, labelled) = (b.teacher.as_ref()?, b.labelled.as_ref()?);
        let s = self.net_input(&b.obs);
        let pi = self.pi(&self.actor, &s);
        let sq = self.cloning_gap(&pi, teacher);
        let loss = (sq * labelled).sum(Kind::Float) / labelled.sum(Kind::Float).clamp_min(1.0);
        self.step_actor(&loss);
        polyak(&self.actor, &self.actor_target, 1.0);
        Some(loss.double_value(&[]))
    }

    fn reset_actor(&mut self, rng: &mut ChaCha8Rng) {
        let layers = &self.actor.layers;
        let hidden: Vec<i64> = layers[..layers.len() - 1]
            .iter()
            .map(|d| d.w.size()[1])
            .collect();
        let (a0, _) = initial_weights(self.layout, &hidden, rng);
        for ((_, p), w) in self.actor.dense().into_iter().zip(&a0) {
            write(p, &w.values);
        }
        polyak(&self.actor, &self.actor_target, 1.0);
        self.actor_opt = Adam::new(&self.actor.parameters(), self.cfg.actor_lr);
    }

    fn updates(&self) -> u64 {
        self.updates
    }

    fn networks(&self) -> Networks {
        Networks {
            actor: single(&self.actor),
            actor_target: single(&self.actor_target),
            critic: stack(&self.q1, &self.q2),
            critic_target: stack(&self.q1_target, &self.q2_target),
        }
    }

    fn load_networks(&mut self, n: &Networks) -> Result<(), String> {
        // Every network is checked before any is written.
        flat_values("actor", &layout_of(&self.actor, false), &n.actor)?;
        flat_values(
            "actor_target",
            &layout_of(&self.actor, false),
            &n.actor_target,
        )?;
        flat_values("critic", &layout_of(&self.q1, true), &n.critic)?;
        flat_values(
            "critic_target",
            &layout_of(&self.q1, true),
            &n.critic_target,
        )?;
        load_single(&self.actor, &n.actor);
        load_single(&self.actor_target, &n.actor_target);
        load_stacked(&self.q1, &self.q2, &n.critic);
        load_stacked(&self.q1_target, &self.q2_target, &n.critic_target);
        Ok(())
    }

    fn state(&self) -> State {
        let mut tensors = Tensors::new();
        for (name, t) in self.state_tensors() {
            let shape = t.size().iter().map(|&d| d as usize).collect();
            tensors.insert(name, (values(t), shape));
        }
        State {
            tensors,
            updates: self.updates,
            actor_step: self.actor_opt.step as u64,
            critic_step: self.critic_opt.step as u64,
        }
    }

    fn load_state(&mut self, s: &State) -> Result<(), String> {
        let steps = |n: u64, what: &str| {
            i32::try_from(n)
                .map_err(|_| format!("{what}: {n} Adam steps is more than this backend counts"))
        };
        let (actor_step, critic_step) = (
            steps(s.actor_step, "actor")?,
            steps(s.critic_step, "critic")?,
        );
        let named = self.state_tensors();
        let mut checked = Vec::with_capacity(named.len());
        for (name, t) in &named {
            checked.push(entry(&s.tensors, name, t.numel())?);
        }
        for ((_, t), v) in named.iter().zip(checked) {
            write(t, v);
        }
        self.actor_opt.step = actor_step;
        self.critic_opt.step = critic_step;
        self.updates = s.updates;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::FleetLearner;
    use crate::config::Hidden;
    use crate::replay::Replay;
    use crate::td3::Agent;
    use rand::{RngExt, SeedableRng};

    fn cfg() -> Td3Config {
        Td3Config {
            hidden: 24.into(),
            batch_size: 16,
            // Large enough that a few updates move every parameter visibly.
            actor_lr: 1e-3,
            critic_lr: 1e-3,
            ..Td3Config::default()
        }
    }

    /// A replay of varied transitions (some terminated, some truncated) and its minibatches.
    fn replay(shape: Shape) -> Replay {
        let (dim, na) = (shape.obs_dim(), shape.action_dim());
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut r = Replay::with_action_dim(64, dim, na);
        for i in 0..64 {
            let o: Vec<f32> = (0..dim).map(|_| rng.random::<f32>()).collect();
            let o2: Vec<f32> = (0..dim).map(|_| rng.random::<f32>()).collect();
            let a: Vec<f32> = (0..na).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect();
            r.push(
                &o,
                &a,
                rng.random::<f32>() - 0.5,
                &o2,
                i % 7 == 0,
                i % 5 == 0,
            );
        }
        r
    }

    fn noise(rng: &mut ChaCha8Rng, rows: i64, na: usize) -> Tensor {
        let v: Vec<f32> = (0..rows * na as i64)
            .map(|_| (rng.random::<f32>() - 0.5) * 1.6)
            .collect();
        Tensor::from_slice(&v).view([rows, na as i64])
    }

    fn flat(n: &[Named]) -> Vec<f64> {
        n.iter()
            .flat_map(|p| p.values.iter().map(|&v| f64::from(v)))
            .collect()
    }

    fn cosine(a: &[f64], b: &[f64]) -> f64 {
        let dot: f64 = a.iter().zip(b).map(|(x, y)| x * y).sum();
        let na: f64 = a.iter().map(|x| x * x).sum::<f64>().sqrt();
        let nb: f64 = b.iter().map(|x| x * x).sum::<f64>().sqrt();
        dot / (na * nb)
    }

    fn max_diff(a: &[f32], b: &[f32]) -> f32 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    }

    #[test]
    fn the_reference_equals_the_fused_backend_on_the_same_weights_and_batches() {
        let all_off = Tricks {
            information_enhancement: false,
            reward_shaping: false,
            dimension_spread: false,
            done_or_terminated: false,
        };
        // The paper's shape, and a fleet of three with altitude control (nine action values),
        // learned jointly and by an actor shared by its UAVs.
        let fleet = Shape {
            k: 4,
            uavs: 3,
            altitude: true,
        };
        // The paper's two equal layers, three unequal ones, and one.
        let layers = [
            Hidden::Width(24),
            Hidden::Layers(vec![16, 24, 8]),
            Hidden::Layers(vec![12]),
        ];
        let mut cases = Vec::new();
        let learners = [FleetLearner::Joint, FleetLearner::Shared];
        for (shape, fleets) in [(Shape::from(4), &learners[..1]), (fleet, &learners[..])] {
            for &learner in fleets {
                for tricks in [Tricks::default(), all_off] {
                    for hidden in &layers {
                        cases.push((shape, learner, tricks, hidden.clone()));
                    }
                }
            }
        }
        for (shape, learner, tricks, hidden) in cases {
            let c = Td3Config {
                hidden,
                fleet: learner,
                ..cfg()
            };
            let na = shape.action_dim();
            let mut fused = Agent::new(shape, &c, tricks, &mut ChaCha8Rng::seed_from_u64(1));
            assert_eq!(fused.layout().shared_actor, learner == FleetLearner::Shared);
            if learner == FleetLearner::Shared {
                // Each shard acts on its own rows' views.
                fused.set_threads(2);
            }
            let mut reference = Reference::new(
                shape,
                &c.hidden.layers(),
                &c,
                tricks,
                &mut ChaCha8Rng::seed_from_u64(2),
            );
            assert_ne!(
                reference.networks(),
                fused.networks(),
                "different seeds, different weights"
            );
            reference.load_networks(&fused.networks()).unwrap();
            assert_eq!(
                reference.networks(),
                fused.networks(),
                "{tricks:?}: parameters in and out"
            );
            let before = fused.networks();

            let r = replay(shape);
            let (mut brng, mut nrng) = (ChaCha8Rng::seed_from_u64(3), ChaCha8Rng::seed_from_u64(4));
            let b = r.sample(c.batch_size, &mut brng);
            let obs: Vec<f32> = Vec::<f32>::try_from(b.obs.reshape(-1)).unwrap();
            let (fa, ra) = (
                fused.act(&obs, c.batch_size),
                Backend::act(&reference, &obs, c.batch_size),
            );
            assert!(
                max_diff(&fa, &ra) < 1e-5,
                "{tricks:?}: act differs by {}",
                max_diff(&fa, &ra)
            );
            let n = noise(&mut nrng, c.batch_size as i64, na);
            let fy = Vec::<f32>::try_from(fused.target(&b, &n).reshape(-1)).unwrap();
            let ry = Vec::<f32>::try_from(Backend::target(&reference, &b, &n).reshape(-1)).unwrap();
            assert!(
                max_diff(&fy, &ry) < 1e-5,
                "{tricks:?}: target differs by {}",
                max_diff(&fy, &ry)
            );

            for u in 0..6 {
                let b = r.sample(c.batch_size, &mut brng);
                let n = noise(&mut nrng, c.batch_size as i64, na);
                let (fs, rs) = (
                    fused.update(&b, &n),
                    Backend::update_with_noise(&mut reference, &b, &n),
                );
                let close = |x: f64, y: f64| (x - y).abs() <= 1e-4 * x.abs().max(1e-3);
                assert!(
                    close(fs.critic_loss, rs.critic_loss),
                    "{tricks:?} update {u}: {fs:?} {rs:?}"
                );
                assert_eq!(
                    fs.actor_loss.is_some(),
                    rs.actor_loss.is_some(),
                    "update {u}"
                );
                if let (Some(x), Some(y)) = (fs.actor_loss, rs.actor_loss) {
                    assert!(close(x, y), "{tricks:?} update {u}: {fs:?} {rs:?}");
                }
            }
            assert_eq!(Backend::updates(&fused), Backend::updates(&reference));
            // Every network moved the same way: the moves agree in direction and size.
            moved_alike(&before, &fused.networks(), &reference.networks(), &tricks);
        }
    }

    /// Asserts that every network moved from `before` to `f` (the fused backend's) and to `r`
    /// (the reference's) alike: in direction (cosine > 0.999) and size (within 1 %).
    fn moved_alike(before: &Networks, f: &Networks, r: &Networks, case: &dyn std::fmt::Debug) {
        for (name, b0, f1, r1) in [
            ("actor", &before.actor, &f.actor, &r.actor),
            (
                "actor_target",
                &before.actor_target,
                &f.actor_target,
                &r.actor_target,
            ),
            ("critic", &before.critic, &f.critic, &r.critic),
            (
                "critic_target",
                &before.critic_target,
                &f.critic_target,
                &r.critic_target,
            ),
        ] {
            let b0 = flat(b0);
            let df: Vec<f64> = flat(f1).iter().zip(&b0).map(|(x, y)| x - y).collect();
            let dr: Vec<f64> = flat(r1).iter().zip(&b0).map(|(x, y)| x - y).collect();
            let (nf, nr) = (
                df.iter().map(|x| x * x).sum::<f64>().sqrt(),
                dr.iter().map(|x| x * x).sum::<f64>().sqrt(),
            );
            assert!(nf > 0.0, "{case:?}: {name} did not move");
            let cos = cosine(&df, &dr);
            assert!(cos > 0.999, "{case:?}: {name} moves differ, cosine {cos}");
            assert!(
                (nf - nr).abs() < 1e-2 * nf,
                "{case:?}: {name} moved {nf} against {nr}"
            );
        }
    }

    /// The behaviour-cloning term on the fused backend computes the reference's: TD3+BC's
    /// update with and without the Q filter (a weight lowered part-way), with the gap of the
    /// actions and of their moves, the actor's imitation steps, and the actor drawn afresh, on the paper's shape (one thread) and on a fleet of
    /// three with altitude control, joint and shared (two threads).
    #[test]
    fn the_fused_backend_clones_as_the_reference_does() {
        let fleet = Shape {
            k: 4,
            uavs: 3,
            altitude: true,
        };
        for (shape, learner) in [
            (Shape::from(4), FleetLearner::Joint),
            (fleet, FleetLearner::Joint),
            (fleet, FleetLearner::Shared),
        ] {
            for (q_filter, distance) in [
                (false, BcDistance::Action),
                (true, BcDistance::Action),
                (false, BcDistance::Move),
            ] {
                let case = (shape, learner, q_filter, distance);
                let c = Td3Config {
                    hidden: Hidden::Layers(vec![16, 24]),
                    fleet: learner,
                    bc_weight: if q_filter { 2.0 } else { 50.0 },
                    bc_q_filter: q_filter,
                    bc_distance: distance,
                    ..cfg()
                };
                let (dim, na) = (shape.obs_dim(), shape.action_dim());
                // Half the transitions labelled, with teachers' headings anywhere in [-1, 1]
                // (so that some gaps wrap).
                let mut rng = ChaCha8Rng::seed_from_u64(21);
                let mut data = Replay::with_action_dim(64, dim, na).with_labels();
                let mut draw = |n: usize, lo: f32| -> Vec<f32> {
                    (0..n)
                        .map(|_| lo + rng.random::<f32>() * (1.0 - lo))
                        .collect()
                };
                for i in 0..64 {
                    let (o, o2, a, t) = (
                        draw(dim, 0.0),
                        draw(dim, 0.0),
                        draw(na, -1.0),
                        draw(na, -1.0),
                    );
                    let r = draw(1, -1.0)[0];
                    data.push_labelled(
                        &o,
                        &a,
                        r,
                        &o2,
                        i % 7 == 0,
                        false,
                        (i % 2 == 0).then_some(&t[..]),
                    );
                }
                let mut fused = Agent::new(
                    shape,
                    &c,
                    Tricks::default(),
                    &mut ChaCha8Rng::seed_from_u64(1),
                );
                // The fleet on two row shards (a shard's rows offset into the minibatch).
                if shape.uavs > 1 {
                    fused.set_threads(2);
                }
                let mut reference = Reference::new(
                    shape,
                    &c.hidden.layers(),
                    &c,
                    Tricks::default(),
                    &mut ChaCha8Rng::seed_from_u64(2),
                );
                reference.load_networks(&fused.networks()).unwrap();
                let before = fused.networks();
                let (mut brng, mut nrng) =
                    (ChaCha8Rng::seed_from_u64(3), ChaCha8Rng::seed_from_u64(4));
                let close = |x: f64, y: f64| (x - y).abs() <= 1e-4 * x.abs().max(1e-3);
                for u in 0..6 {
                    if u == 4 {
                        fused.set_bc_weight(c.bc_weight / 4.0);
                        reference.set_bc_weight(c.bc_weight / 4.0);
                    }
                    let b = data.sample(c.batch_size, &mut brng);
                    let n = noise(&mut nrng, c.batch_size as i64, na);
                    let (fs, rs) = (
                        fused.update(&b, &n),
                        Backend::update_with_noise(&mut reference, &b, &n),
                    );
                    assert!(
                        close(fs.critic_loss, rs.critic_loss),
                        "{case:?} update {u}: {fs:?} {rs:?}"
                    );
                    let (x, y) = (fs.actor_loss, rs.actor_loss);
                    assert_eq!(x.is_some(), y.is_some(), "{case:?} update {u}");
                    if let (Some(x), Some(y)) = (x, y) {
                        assert!(close(x, y), "{case:?} update {u}: {fs:?} {rs:?}");
                    }
                }
                moved_alike(&before, &fused.networks(), &reference.networks(), &case);

                // The actor alone towards the labels; its target set to it.
                for _ in 0..3 {
                    let b = data.sample(c.batch_size, &mut brng);
                    let (x, y) = (
                        fused.imitation_step(&b).unwrap(),
                        reference.imitation_step(&b).unwrap(),
                    );
                    assert!(close(x, y), "{case:?} imitation: {x} against {y}");
                }
                let (f, r) = (fused.networks(), reference.networks());
                assert_eq!(f.actor_target, f.actor, "{case:?}");
                let (fa, ra) = (flat(&f.actor), flat(&r.actor));
                let gap = fa
                    .iter()
                    .zip(&ra)
                    .map(|(x, y)| (x - y).abs())
                    .fold(0.0, f64::max);
                assert!(gap < 1e-5, "{case:?}: the imitating actors differ by {gap}");
                // A minibatch without labels has nothing to clone.
                let plain = replay(shape).sample(c.batch_size, &mut brng);
                assert_eq!(fused.imitation_step(&plain), None, "{case:?}");

                // Drawn afresh from the same generator: the same actor, a fresh optimiser.
                fused.reset_actor(&mut ChaCha8Rng::seed_from_u64(8));
                reference.reset_actor(&mut ChaCha8Rng::seed_from_u64(8));
                let (f2, r2) = (fused.networks(), reference.networks());
                assert_eq!(f2.actor, r2.actor, "{case:?}");
                assert_eq!(f2.actor_target, f2.actor, "{case:?}");
                assert_eq!(f2.critic, f.critic, "{case:?}: the critics untouched");
                // A step after it moves both alike (Adam's first step after a reset is not the
                // one a kept optimiser would take).
                let b = data.sample(c.batch_size, &mut brng);
                let (x, y) = (
                    fused.imitation_step(&b).unwrap(),
                    reference.imitation_step(&b).unwrap(),
                );
                assert!(close(x, y), "{case:?} after the reset: {x} against {y}");
                let (fa, ra) = (
                    flat(&fused.networks().actor),
                    flat(&reference.networks().actor),
                );
                let gap = fa
                    .iter()
                    .zip(&ra)
                    .map(|(x, y)| (x - y).abs())
                    .fold(0.0, f64::max);
                assert!(
                    gap < 1e-5,
                    "{case:?}: after the reset the actors differ by {gap}"
                );
            }
        }
    }

    #[test]
    fn the_reference_takes_any_list_of_hidden_layers_and_fits_a_minibatch() {
        let k = 3;
        let c = Td3Config {
            policy_delay: 1,
            ..cfg()
        };
        let mut r = Reference::new(
            k,
            &[8, 12, 6],
            &c,
            Tricks::default(),
            &mut ChaCha8Rng::seed_from_u64(5),
        );
        let names: Vec<(String, Vec<i64>)> = r
            .networks()
            .actor
            .into_iter()
            .map(|p| (p.name, p.shape))
            .collect();
        let lo = 3;
        assert_eq!(
            names,
            [
                ("spread.w", vec![lo, 2 * k as i64]),
                ("spread.b", vec![2 * k as i64]),
                ("l1.w", vec![4 * k as i64, 8]),
                ("l1.b", vec![8]),
                ("l2.w", vec![8, 12]),
                ("l2.b", vec![12]),
                ("l3.w", vec![12, 6]),
                ("l3.b", vec![6]),
                ("out.w", vec![6, 2]),
                ("out.b", vec![2]),
            ]
            .map(|(n, s)| (n.to_owned(), s))
        );
        assert_eq!(r.networks().critic[2].shape, vec![2, 4 * k as i64 + 2, 8]);
        // The critics fit one fixed minibatch (its target moves slowly with the targets).
        let b = replay(Shape::from(k)).sample(c.batch_size, &mut ChaCha8Rng::seed_from_u64(6));
        let n = Tensor::zeros([c.batch_size as i64, 2], (Kind::Float, tch::Device::Cpu));
        let first = Backend::update_with_noise(&mut r, &b, &n).critic_loss;
        let mut last = first;
        for _ in 0..300 {
            last = Backend::update_with_noise(&mut r, &b, &n).critic_loss;
        }
        assert!(
            last.is_finite() && last < 0.2 * first,
            "critic loss {first} → {last}"
        );
        // Another architecture's parameters are refused, naming the network.
        let other = Reference::new(
            k,
            &[8],
            &c,
            Tricks::default(),
            &mut ChaCha8Rng::seed_from_u64(5),
        );
        let e = r.load_networks(&other.networks()).unwrap_err();
        assert!(e.starts_with("actor: expected parameters"), "{e}");
    }

    /// Both backends draw the same initial weights from the same generator, without one being
    /// built from the other.
    #[test]
    fn both_backends_start_from_the_same_bits() {
        for tricks in [
            Tricks::default(),
            Tricks {
                dimension_spread: false,
                ..Tricks::default()
            },
        ] {
            let c = cfg();
            let fused = Agent::new(4, &c, tricks, &mut ChaCha8Rng::seed_from_u64(9));
            let reference = Reference::new(
                4,
                &c.hidden.layers(),
                &c,
                tricks,
                &mut ChaCha8Rng::seed_from_u64(9),
            );
            assert_eq!(reference.networks(), fused.networks(), "{tricks:?}");
        }
    }

    /// LayerNorm in the critics: its parameters are in the networks and the state, it learns,
    /// and a state round trip is exact; a state that does not fit is refused whole.
    #[test]
    fn layer_norm_critics_train_and_their_state_round_trips() {
        let c = Td3Config {
            critic_layer_norm: true,
            policy_delay: 1,
            ..cfg()
        };
        let shape = Shape::from(3);
        let new = |seed| {
            Reference::new(
                shape,
                &[8, 12],
                &c,
                Tricks::default(),
                &mut ChaCha8Rng::seed_from_u64(seed),
            )
        };
        let mut r = new(5);
        let names: Vec<String> = r.networks().critic.into_iter().map(|p| p.name).collect();
        assert_eq!(
            names[names.len() - 4..],
            ["ln1.g", "ln1.b", "ln2.g", "ln2.b"].map(String::from)
        );
        assert!(!r.networks().actor.iter().any(|p| p.name.starts_with("ln")));
        let crit = r.networks().critic;
        assert_eq!(crit[crit.len() - 4].shape, [2, 1, 8]);
        let data = replay(shape);
        let mut brng = ChaCha8Rng::seed_from_u64(6);
        let first = {
            let b = data.sample(c.batch_size, &mut brng);
            Backend::update(&mut r, &b, &mut brng).critic_loss
        };
        for _ in 0..40 {
            let b = data.sample(c.batch_size, &mut brng);
            Backend::update(&mut r, &b, &mut brng);
        }
        let gain = r.state().tensors["q1.ln1.g"].0.clone();
        assert!(gain.iter().any(|g| (g - 1.0).abs() > 1e-4), "{gain:?}");
        // Another learner takes the state and then updates exactly as this one does.
        let saved = r.state();
        let mut other = new(7);
        assert_ne!(other.state(), saved);
        other.load_state(&saved).unwrap();
        assert_eq!(other.state(), saved);
        let b = data.sample(c.batch_size, &mut brng);
        let (mut g1, mut g2) = (brng.clone(), brng.clone());
        let (x, y) = (
            Backend::update(&mut r, &b, &mut g1),
            Backend::update(&mut other, &b, &mut g2),
        );
        assert_eq!(x.critic_loss.to_bits(), y.critic_loss.to_bits());
        assert!(first.is_finite() && x.critic_loss.is_finite());
        assert_eq!(r.state(), other.state());
        // A state without LayerNorm (or cut short) is refused, naming the tensor, and nothing
        // changes.
        let plain = Reference::new(
            shape,
            &[8, 12],
            &Td3Config {
                critic_layer_norm: false,
                ..c.clone()
            },
            Tricks::default(),
            &mut ChaCha8Rng::seed_from_u64(5),
        )
        .state();
        let before = r.state();
        let e = r.load_state(&plain).unwrap_err();
        assert!(e.contains("lacks q1.ln1.g"), "{e}");
        let mut cut = before.clone();
        cut.tensors
            .get_mut("adam.critic.v.q2.out.b")
            .unwrap()
            .0
            .pop();
        let e = r.load_state(&cut).unwrap_err();
        assert!(
            e.contains("adam.critic.v.q2.out.b: expected 1 values, got 0"),
            "{e}"
        );
        assert_eq!(r.state(), before);
    }

    /// The gap to a teacher's action takes each heading the short way round (−1 and 1 are
    /// one heading), and nothing else.
    #[test]
    fn the_heading_gap_wraps_and_the_speed_gap_does_not() {
        let r = Reference::new(
            Shape::from(3),
            &[8],
            &cfg(),
            Tricks::default(),
            &mut ChaCha8Rng::seed_from_u64(1),
        );
        let a = Tensor::from_slice(&[0.95_f32, 0.95, -0.2, -0.9]).view([2, 2]);
        let b = Tensor::from_slice(&[-0.95_f32, -0.95, 0.3, 0.9]).view([2, 2]);
        let gap = crate::nets::to_vec(&r.action_gap(&a, &b));
        let want = [-0.1_f32, 1.9, -0.5, -1.8];
        for (g, w) in gap.iter().zip(want) {
            assert!((g - w).abs() < 1e-6, "{gap:?}");
        }
    }

    /// The move distance compares where the two actions go: headings −1 and 1 are one move, a
    /// hover's heading counts for nothing, full speed at right angles is √2 apart, and an
    /// altitude component counts as its plain gap.
    #[test]
    fn the_move_distance_compares_where_the_actions_go() {
        let c = Td3Config {
            bc_distance: BcDistance::Move,
            ..cfg()
        };
        let r = Reference::new(
            Shape::from(3),
            &[8],
            &c,
            Tricks::default(),
            &mut ChaCha8Rng::seed_from_u64(1),
        );
        // Rows: the same move written with a₀ = −1 and 1; two hovers (a₁ = −1) with opposite
        // headings; full speed east against full speed north; half speed against full, east.
        let a = Tensor::from_slice(&[-1.0_f32, 1.0, 0.3, -1.0, -1.0, 1.0, -1.0, 0.0]).view([4, 2]);
        let b = Tensor::from_slice(&[1.0_f32, 1.0, -0.7, -1.0, -0.5, 1.0, -1.0, 1.0]).view([4, 2]);
        let sq = crate::nets::to_vec(&r.cloning_gap(&a, &b));
        let want = [0.0_f32, 0.0, 2.0, 0.25];
        for (g, w) in sq.iter().zip(want) {
            assert!((g - w).abs() < 1e-6, "{sq:?}");
        }
        // With altitude control the third component adds its squared gap.
        let alt = Shape {
            k: 3,
            uavs: 1,
            altitude: true,
        };
        let r = Reference::new(
            alt,
            &[8],
            &c,
            Tricks::default(),
            &mut ChaCha8Rng::seed_from_u64(1),
        );
        let a = Tensor::from_slice(&[0.2_f32, -1.0, 0.5]).view([1, 3]);
        let b = Tensor::from_slice(&[-0.6_f32, -1.0, -0.1]).view([1, 3]);
        let sq = crate::nets::to_vec(&r.cloning_gap(&a, &b));
        assert!((sq[0] - 0.36).abs() < 1e-6, "{sq:?}");
    }

    /// Behaviour cloning pulls the actor to the teacher's actions on the labelled rows, and
    /// only there; the Q-filter drops the rows where the critic rates the teacher's action
    /// lower; with the weight set to 0 the loss is TD3+BC's normalised Q term alone.
    #[test]
    fn behaviour_cloning_pulls_the_actor_to_the_teacher_on_labelled_rows() {
        let shape = Shape::from(3);
        let (dim, na) = (shape.obs_dim(), shape.action_dim());
        let teacher = [0.6_f32, -0.4];
        // Half the states have the teacher's label; the others a label of the opposite sign
        // that they do not have (labelled 0).
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut data = Replay::with_action_dim(64, dim, na).with_labels();
        let mut states = Vec::new();
        for i in 0..64_u32 {
            let o: Vec<f32> = (0..dim).map(|_| rng.random::<f32>()).collect();
            let a: Vec<f32> = (0..na).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect();
            let labelled = i.is_multiple_of(2);
            data.push_labelled(
                &o,
                &a,
                0.0,
                &o,
                false,
                false,
                labelled.then_some(&teacher[..]),
            );
            states.push((o, labelled));
        }
        let c = Td3Config {
            bc_weight: 50.0,
            policy_delay: 1,
            ..cfg()
        };
        let mut r = Reference::new(
            shape,
            &[16, 16],
            &c,
            Tricks::default(),
            &mut ChaCha8Rng::seed_from_u64(4),
        );
        let mut brng = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..300 {
            let b = data.sample(32, &mut brng);
            assert!(b.has_labels());
            Backend::update(&mut r, &b, &mut brng);
        }
        let dist = |o: &[f32]| {
            let a = r.act(o, 1);
            ((a[0] - teacher[0]).powi(2) + (a[1] - teacher[1]).powi(2)).sqrt()
        };
        let labelled: Vec<f32> = states.iter().filter(|s| s.1).map(|s| dist(&s.0)).collect();
        let worst = labelled.iter().copied().fold(0.0_f32, f32::max);
        assert!(
            worst < 0.15,
            "labelled states' distance to the teacher: {worst}"
        );

        // The loss: TD3+BC's normalised Q term plus the weight times the squared distance on
        // the labelled rows; the filter keeps only rows where Q1(s, a_T) > Q1(s, π(s)).
        let b = data.sample(32, &mut brng);
        let s0 = r.net_input(&b.obs);
        let pi = r.pi(&r.actor, &s0);
        let q = r.q(&r.q1, &s0, &pi);
        let rl = -q.mean(Kind::Float) / q.abs().mean(Kind::Float);
        let t = b.teacher.as_ref().unwrap();
        let m = b.labelled.as_ref().unwrap();
        let sq = r
            .action_gap(&pi, t)
            .square()
            .sum_dim_intlist(1, true, Kind::Float);
        let bc = (&sq * m).sum(Kind::Float) / m.sum(Kind::Float);
        let want = (&rl + &bc * 50.0).double_value(&[]);
        assert!(
            (r.actor_loss(&b, &s0).double_value(&[]) - want).abs() < 1e-4 * want.abs().max(1.0)
        );
        r.set_bc_weight(0.0);
        assert!((r.actor_loss(&b, &s0).double_value(&[]) - rl.double_value(&[])).abs() < 1e-5);
        r.set_bc_weight(50.0);
        let mut filtered = Reference::new(
            shape,
            &[16, 16],
            &Td3Config {
                bc_q_filter: true,
                ..c.clone()
            },
            Tricks::default(),
            &mut ChaCha8Rng::seed_from_u64(4),
        );
        filtered.load_state(&r.state()).unwrap();
        let better = r.q(&r.q1, &s0, t).gt_tensor(&q).to_kind(Kind::Float);
        let fm = m * &better;
        let fbc = (&sq * &fm).sum(Kind::Float) / fm.sum(Kind::Float).clamp_min(1.0);
        let want = (&rl + &fbc * 50.0).double_value(&[]);
        let got = filtered.actor_loss(&b, &s0).double_value(&[]);
        assert!(
            (got - want).abs() < 1e-4 * want.abs().max(1.0),
            "{got} {want}"
        );
    }

    /// With n-step returns each row bootstraps with its own discount (γᵏ, from the batch), and
    /// terminated rows not at all; with n = 1 the target is §5's, γ for every row.
    #[test]
    fn n_step_targets_bootstrap_with_each_rows_discount() {
        let shape = Shape::from(3);
        let (dim, na) = (shape.obs_dim(), shape.action_dim());
        let mut data = Replay::with_action_dim(8, dim, na).with_discounts();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for i in 0..8_u8 {
            let o: Vec<f32> = (0..dim).map(|_| rng.random::<f32>()).collect();
            let g = [0.99_f32, 0.9801, 0.970299][usize::from(i % 3)];
            data.push_discounted(&o, [0.1, -0.2], 1.0, &o, i == 5, false, None, Some(g));
        }
        let new = |n_step| {
            Reference::new(
                shape,
                &[8],
                &Td3Config { n_step, ..cfg() },
                Tricks::default(),
                &mut ChaCha8Rng::seed_from_u64(3),
            )
        };
        let (one, three) = (new(1), new(3));
        let b = data.sample(16, &mut rng);
        let noise = Tensor::zeros([16, na as i64], (Kind::Float, tch::Device::Cpu));
        let (y1, y3) = (
            crate::nets::to_vec(&one.target(&b, &noise)),
            crate::nets::to_vec(&three.target(&b, &noise)),
        );
        let (g, term) = (
            crate::nets::to_vec(b.discount.as_ref().unwrap()),
            crate::nets::to_vec(&b.terminated),
        );
        assert!(term.contains(&1.0) && term.contains(&0.0), "{term:?}");
        for r in 0..16 {
            // Both learners have the same weights: the same Q'(s', a'), recovered from y1.
            let q = (y1[r] - 1.0) / 0.99;
            let want = if term[r] == 1.0 { 1.0 } else { 1.0 + g[r] * q };
            assert!(
                (y3[r] - want).abs() < 1e-4,
                "row {r}: {} against {want}",
                y3[r]
            );
        }
    }

    /// The actor alone steps towards the teacher: its cloning loss falls, its target follows it,
    /// and the critics do not move.
    #[test]
    fn reset_actor_draws_it_afresh_and_leaves_the_critics() {
        let shape = Shape::from(3);
        let (dim, na) = (shape.obs_dim(), shape.action_dim());
        let c = cfg();
        let mut r = Reference::new(
            shape,
            &[16, 8],
            &c,
            Tricks::default(),
            &mut ChaCha8Rng::seed_from_u64(9),
        );
        let mut data = Replay::with_action_dim(8, dim, na).with_labels();
        for i in 0..8 {
            let o = vec![i as f32 / 8.0; dim];
            data.push_labelled(&o, [0.0, 0.0], 0.0, &o, false, false, Some(&[0.5, -0.5]));
        }
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..5 {
            r.imitation_step(&data.sample(8, &mut rng)).unwrap();
        }
        let before = r.networks();
        r.reset_actor(&mut ChaCha8Rng::seed_from_u64(4));
        let after = r.networks();
        let fresh = Reference::new(
            shape,
            &[16, 8],
            &c,
            Tricks::default(),
            &mut ChaCha8Rng::seed_from_u64(4),
        );
        assert_ne!(after.actor, before.actor);
        assert_eq!(after.actor, fresh.networks().actor);
        assert_eq!(after.actor_target, after.actor);
        assert_eq!(after.critic, before.critic);
        assert_eq!(after.critic_target, before.critic_target);
        // Its optimiser starts again: the next step is a fresh learner's first.
        let b = data.sample(8, &mut rng);
        let mut fresh = fresh;
        assert_eq!(r.imitation_step(&b), fresh.imitation_step(&b));
        assert_eq!(r.networks().actor, fresh.networks().actor);
    }

    fn shared(seed: u64, shape: Shape) -> Reference {
        let c = Td3Config {
            fleet: FleetLearner::Shared,
            policy_delay: 1,
            ..cfg()
        };
        Reference::new(
            shape,
            &[16, 8],
            &c,
            Tricks::default(),
            &mut ChaCha8Rng::seed_from_u64(seed),
        )
    }

    /// A shared fleet actor is one UAV's (its own view in, its own action out); acting on a
    /// lane's observation gives every UAV's action on its own view, in the fleet's order, and on
    /// a UAV's view the fleet's action as that UAV sees it. The critics see the joint action.
    #[test]
    fn a_shared_actor_acts_on_each_uavs_own_view() {
        let shape = Shape {
            k: 3,
            uavs: 3,
            altitude: true,
        };
        let (dim, d, na) = (shape.obs_dim(), shape.per_uav(), shape.action_dim());
        let r = shared(2, shape);
        let nets = r.networks();
        let out = nets.actor.iter().find(|p| p.name == "out.w").unwrap();
        assert_eq!(out.shape[1], d as i64);
        let l1 = nets.critic.iter().find(|p| p.name == "l1.w").unwrap();
        assert_eq!(
            l1.shape[1],
            (InputLayout::new(shape, true, true).feature_dim() + na) as i64
        );
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let obs: Vec<f32> = (0..4 * dim).map(|_| rng.random::<f32>()).collect();
        let joint = r.act(&obs, 4);
        let views = crate::nets::own_views(shape, &obs, 4);
        for l in 0..4 {
            let a = &joint[l * na..(l + 1) * na];
            for m in 0..3 {
                let row = l * 3 + m;
                let v = &views[row * dim..(row + 1) * dim];
                // UAV m's view: its position first, then m + 1's (mod M).
                let p0 = 2 * shape.k;
                assert_eq!(
                    v[p0..p0 + d],
                    obs[l * dim + p0 + m * d..l * dim + p0 + (m + 1) * d]
                );
                let next = (m + 1) % 3;
                let from = l * dim + p0 + next * d;
                assert_eq!(v[p0 + d..p0 + 2 * d], obs[from..from + d]);
                // (To rounding: one row's products sum in another order than four rows'.)
                let want = crate::nets::own_action(shape, a, m);
                for (x, w) in r.act(v, 1).iter().zip(&want) {
                    assert!((x - w).abs() < 1e-6, "UAV {m}: {x} against {w}");
                }
            }
        }
        // The joint learner's actor outputs the joint action.
        let joint_learner = Reference::new(
            shape,
            &[16, 8],
            &cfg(),
            Tricks::default(),
            &mut ChaCha8Rng::seed_from_u64(2),
        );
        let out = joint_learner.networks().actor;
        assert_eq!(
            out.iter().find(|p| p.name == "out.w").unwrap().shape[1],
            na as i64
        );
    }

    /// With one UAV the shared learner is the paper's: the same weights, targets and updates.
    #[test]
    fn a_shared_learner_of_one_uav_is_the_papers() {
        let shape = Shape::from(3);
        let data = replay(shape);
        let mut a = shared(4, shape);
        let mut b = Reference::new(
            shape,
            &[16, 8],
            &Td3Config {
                policy_delay: 1,
                ..cfg()
            },
            Tricks::default(),
            &mut ChaCha8Rng::seed_from_u64(4),
        );
        assert_eq!(a.state(), b.state());
        let mut g = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..3 {
            let batch = data.sample(16, &mut g);
            let (mut g1, mut g2) = (g.clone(), g.clone());
            let (x, y) = (
                Backend::update(&mut a, &batch, &mut g1),
                Backend::update(&mut b, &batch, &mut g2),
            );
            assert_eq!(x, y);
            g = g1;
        }
        assert_eq!(a.state(), b.state());
    }

    /// The shared learner's TD target takes every UAV's next action from the target actor on
    /// its own view (the stored view rotated), and its actor update moves only the first UAV's
    /// action (the others' as stored, MADDPG's rule); it trains, and its state round-trips.
    #[test]
    fn a_shared_learner_trains_from_own_views_and_its_state_round_trips() {
        let shape = Shape {
            k: 3,
            uavs: 2,
            altitude: false,
        };
        let (dim, na) = (shape.obs_dim(), shape.action_dim());
        let data = replay(shape);
        let mut r = shared(6, shape);
        let mut g = ChaCha8Rng::seed_from_u64(7);
        let b = data.sample(16, &mut g);
        // The target by hand: both UAVs' target actions on their own next views, noise-free.
        let zero = Tensor::zeros([16, na as i64], (Kind::Float, tch::Device::Cpu));
        let y = values(&r.target(&b, &zero));
        let next = b.next_obs.shallow_clone();
        let next = values(&next);
        let mut act = Vec::new();
        for row in next.chunks_exact(dim) {
            act.extend(r.act(row, 1));
        }
        // Acting on a stored view gives the fleet's action as that UAV sees it: its own first.
        let a2 = Tensor::from_slice(&act).view([16, na as i64]);
        let s2 = r.net_input(&b.next_obs);
        let q = tch::no_grad(|| {
            r.q(&r.q1_target, &s2, &a2)
                .minimum(&r.q(&r.q2_target, &s2, &a2))
        });
        let done = if r.tricks.done_or_terminated {
            b.terminated.shallow_clone()
        } else {
            (&b.terminated + &b.truncated).clamp_max(1.0)
        };
        let want = values(&(&b.rew + (1.0 - done) * r.cfg.gamma * q));
        for (x, w) in y.iter().zip(&want) {
            assert!((x - w).abs() < 1e-6, "{x} against {w}");
        }
        let first = Backend::update(&mut r, &b, &mut g).critic_loss;
        for _ in 0..60 {
            let b = data.sample(16, &mut g);
            Backend::update(&mut r, &b, &mut g);
        }
        let last = Backend::update(&mut r, &b, &mut g).critic_loss;
        assert!(last < first, "{first} -> {last}");
        let saved = r.state();
        let mut other = shared(8, shape);
        other.load_state(&saved).unwrap();
        let (mut g1, mut g2) = (g.clone(), g.clone());
        assert_eq!(
            Backend::update(&mut r, &b, &mut g1),
            Backend::update(&mut other, &b, &mut g2)
        );
        assert_eq!(r.state(), other.state());
        // A joint learner's state is not a shared one's (the actor's output layer differs).
        let joint = Reference::new(
            shape,
            &[16, 8],
            &cfg(),
            Tricks::default(),
            &mut ChaCha8Rng::seed_from_u64(6),
        );
        let e = r.load_state(&joint.state()).unwrap_err();
        assert!(e.contains("actor.out.w"), "{e}");
    }

    /// The actor's Fourier features (`td3.fourier`): `fourier.w` is drawn at `2π·scale·N(0, 1)`,
    /// the actor reads `[b, c, spread, sin(p·W), cos(p·W)]` (p the positions), nothing steps W
    /// (updates, imitation, a reset), the critics read as without it, and a state round trip is
    /// exact. The fused backend refuses it, and a bad one names the field.
    #[test]
    fn fourier_features_are_fixed_inputs_of_the_actor() {
        use crate::config::{BackendKind, Fourier};
        let f = Fourier {
            features: 6,
            scale: 2.0,
        };
        let c = Td3Config {
            fourier: Some(f),
            policy_delay: 1,
            backend: BackendKind::Reference,
            ..cfg()
        };
        let shape = Shape::from(3);
        let new = |c: &Td3Config, seed| {
            Reference::new(
                shape,
                &[8, 12],
                c,
                Tricks::default(),
                &mut ChaCha8Rng::seed_from_u64(seed),
            )
        };
        let mut r = new(&c, 5);
        let get = |n: &[Named], name: &str| {
            let p = n.iter().find(|p| p.name == name).unwrap();
            Tensor::from_slice(&p.values).view(p.shape.as_slice())
        };
        let n = r.networks();
        let names: Vec<&str> = n.actor.iter().map(|p| p.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "spread.w",
                "spread.b",
                "l1.w",
                "l1.b",
                "l2.w",
                "l2.b",
                "out.w",
                "out.b",
                "fourier.w"
            ]
        );
        let w0 = n.actor.last().unwrap().clone();
        assert_eq!(w0.shape, [2, 6]);
        // l1 reads 4K + 2·features; the critics' first layer 4K + A, as without the features.
        assert_eq!(n.actor[2].shape, [12 + 12, 8]);
        assert_eq!(n.critic[2].shape, new(&cfg(), 5).networks().critic[2].shape);
        assert!(!n.critic.iter().any(|p| p.name.starts_with("fourier")));
        // The actor by hand.
        let mut g = ChaCha8Rng::seed_from_u64(3);
        let obs: Vec<f32> = (0..5 * shape.obs_dim())
            .map(|_| g.random::<f32>())
            .collect();
        let o = Tensor::from_slice(&obs).view([5, -1]);
        let lin = |x: &Tensor, l: &str| {
            x.matmul(&get(&n.actor, &format!("{l}.w"))) + get(&n.actor, &format!("{l}.b"))
        };
        let z = o.narrow(1, 6, 2).matmul(&get(&n.actor, "fourier.w"));
        let x = Tensor::cat(
            &[
                o.narrow(1, 0, 6),
                lin(&o.narrow(1, 6, 3), "spread").relu(),
                z.sin(),
                z.cos(),
            ],
            1,
        );
        let want = values(&lin(&lin(&lin(&x, "l1").relu(), "l2").relu(), "out").tanh());
        let got = r.act(&obs, 5);
        assert!(max_diff(&got, &want) < 1e-6, "{got:?} {want:?}");
        // W's entries: 2π·scale·N(0, 1).
        let many = InputLayout {
            fourier: 500,
            ..r.layout()
        };
        let m = fourier_matrix(&many, 2.0, &mut ChaCha8Rng::seed_from_u64(1));
        let sd = (m.values.iter().map(|v| f64::from(*v).powi(2)).sum::<f64>() / 1000.0).sqrt();
        let want_sd = std::f64::consts::TAU * 2.0;
        assert!((sd / want_sd - 1.0).abs() < 0.1, "{sd} against {want_sd}");
        // Updates, imitation steps and a reset move the actor, never W.
        let data = replay(shape);
        let mut brng = ChaCha8Rng::seed_from_u64(6);
        for _ in 0..10 {
            let b = data.sample(c.batch_size, &mut brng);
            Backend::update(&mut r, &b, &mut brng);
        }
        let after = r.networks();
        assert_ne!(after.actor[2], n.actor[2]);
        assert_eq!(after.actor.last(), Some(&w0));
        assert_eq!(after.actor_target.last(), Some(&w0));
        r.reset_actor(&mut brng);
        assert_eq!(r.networks().actor.last(), Some(&w0));
        for _ in 0..3 {
            let b = data.sample(c.batch_size, &mut brng);
            Backend::update(&mut r, &b, &mut brng);
        }
        // W is in the state, without Adam moments; a round trip is exact.
        let saved = r.state();
        assert!(saved.tensors.contains_key("actor.fourier.w"));
        assert!(saved.tensors.contains_key("actor_target.fourier.w"));
        assert!(
            !saved
                .tensors
                .keys()
                .any(|k| k.starts_with("adam.") && k.contains("fourier"))
        );
        let mut other = new(&c, 7);
        assert_ne!(other.networks().actor.last(), Some(&w0));
        other.load_state(&saved).unwrap();
        assert_eq!(other.act(&obs, 5), r.act(&obs, 5));
        let b = data.sample(c.batch_size, &mut brng);
        let (mut g1, mut g2) = (brng.clone(), brng.clone());
        assert_eq!(
            Backend::update(&mut r, &b, &mut g1),
            Backend::update(&mut other, &b, &mut g2)
        );
        assert_eq!(r.state(), other.state());
        // A learner without the features refuses this state, naming the tensor.
        let e = new(&cfg(), 5).load_state(&saved).unwrap_err();
        assert!(e.contains("actor.l1.w"), "{e}");
        // The fused backend has none; a bad one is named.
        let refuse = |c: Td3Config| {
            crate::select::Learner::new(shape, &c, Tricks::default(), &mut brng.clone())
                .map(|_| ())
                .unwrap_err()
        };
        let e = refuse(Td3Config {
            backend: BackendKind::Fused,
            ..c.clone()
        });
        assert!(e.contains("td3.fourier: only the reference backend"), "{e}");
        for (bad, says) in [
            (
                Fourier {
                    features: 0,
                    scale: 2.0,
                },
                "features must be 1 to 4096, not 0",
            ),
            (
                Fourier {
                    features: 4,
                    scale: 0.0,
                },
                "scale must be finite and > 0, not 0",
            ),
            (
                Fourier {
                    features: 4,
                    scale: f64::NAN,
                },
                "scale must be finite and > 0, not NaN",
            ),
        ] {
            let e = refuse(Td3Config {
                fourier: Some(bad),
                ..c.clone()
            });
            assert_eq!(e, format!("td3.fourier: {says}"));
        }
    }

    #[test]
    fn imitation_steps_fit_the_actor_alone() {
        let shape = Shape::from(3);
        let (dim, na) = (shape.obs_dim(), shape.action_dim());
        let mut data = Replay::with_action_dim(32, dim, na).with_labels();
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        for _ in 0..32 {
            let o: Vec<f32> = (0..dim).map(|_| rng.random::<f32>()).collect();
            let t = [o[0] - 0.5, 0.3];
            data.push_labelled(&o, [0.0, 0.0], 0.0, &o, false, false, Some(&t));
        }
        let c = Td3Config {
            actor_lr: 1e-3,
            ..cfg()
        };
        let mut r = Reference::new(
            shape,
            &[16],
            &c,
            Tricks::default(),
            &mut ChaCha8Rng::seed_from_u64(9),
        );
        let before = r.networks();
        let first = r.imitation_step(&data.sample(32, &mut rng)).unwrap();
        let mut last = first;
        for _ in 0..300 {
            last = r.imitation_step(&data.sample(32, &mut rng)).unwrap();
        }
        assert!(last < 0.1 * first, "{first} -> {last}");
        let after = r.networks();
        assert_eq!(after.critic, before.critic);
        assert_eq!(after.critic_target, before.critic_target);
        assert_eq!(after.actor_target, after.actor);
        assert_ne!(after.actor, before.actor);
        // A batch without labels has nothing to clone.
        let mut plain = Replay::new(4, dim);
        plain.push(
            &vec![0.0; dim],
            [0.0, 0.0],
            0.0,
            &vec![0.0; dim],
            false,
            false,
        );
        assert_eq!(r.imitation_step(&plain.sample(2, &mut rng)), None);
    }
}
