//! The reference backend: TD3-TDCTM written with tch's tensors and autograd, the way CleanRL's
//! `td3_continuous_action.py` writes TD3, for any list of hidden layers.
//!
//! It is slow and plain on purpose: each network is a list of dense layers, the losses are
//! autograd's, Adam is PyTorch's single-tensor rule written out. The fused backend
//! ([`crate::td3::Agent`]) computes the same update with hand-written passes; the tests hold the
//! two equal on the same weights and minibatches.

use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use tch::{Kind, Tensor};

use crate::backend::{Backend, Named, Networks, UpdateStats, flat_values};
use crate::config::{Td3Config, Tricks};
use crate::nets::{InputLayout, Shape};
use crate::replay::Batch;

/// A dense layer `y = x·w + b`, `w` `[in, out]`.
#[derive(Debug)]
struct Dense {
    w: Tensor,
    b: Tensor,
}

impl Dense {
    /// PyTorch's `nn.Linear` initialisation: both `U(±1/√in)`.
    fn new(inputs: i64, outputs: i64, rng: &mut ChaCha8Rng) -> Self {
        let bound = 1.0 / (inputs as f64).sqrt();
        let mut draw = |n: i64| -> Vec<f32> {
            (0..n)
                .map(|_| ((rng.random::<f64>() * 2.0 - 1.0) * bound) as f32)
                .collect()
        };
        let w = Tensor::from_slice(&draw(inputs * outputs)).view([inputs, outputs]);
        let b = Tensor::from_slice(&draw(outputs));
        Self {
            w: w.set_requires_grad(true),
            b: b.set_requires_grad(true),
        }
    }

    fn forward(&self, x: &Tensor) -> Tensor {
        x.matmul(&self.w) + &self.b
    }

    fn deep_clone(&self) -> Self {
        Self {
            w: self.w.detach().copy().set_requires_grad(true),
            b: self.b.detach().copy().set_requires_grad(true),
        }
    }
}

/// An actor or one critic: the optional dimension-spread layer, the hidden layers, the output.
#[derive(Debug)]
struct Mlp {
    spread: Option<Dense>,
    layers: Vec<Dense>,
}

impl Mlp {
    /// `extra` inputs (the critic's action) join the features before the first hidden layer.
    fn new(
        layout: &InputLayout,
        hidden: &[i64],
        extra: i64,
        outputs: i64,
        rng: &mut ChaCha8Rng,
    ) -> Self {
        let spread = layout
            .dimension_spread
            .then(|| Dense::new(layout.low_dim() as i64, 2 * layout.k as i64, rng));
        let mut widths = vec![layout.feature_dim() as i64 + extra];
        widths.extend_from_slice(hidden);
        widths.push(outputs);
        let layers = widths
            .windows(2)
            .map(|w| Dense::new(w[0], w[1], rng))
            .collect();
        Self { spread, layers }
    }

    /// `[b, c, relu(spread(low))]` (trick 3) or the state itself, then `extra`.
    fn features(&self, layout: &InputLayout, s: &Tensor, extra: Option<&Tensor>) -> Tensor {
        let mut parts = match &self.spread {
            Some(sp) => {
                let (bc, low) = layout.split(s);
                vec![bc, sp.forward(&low).relu()]
            }
            None => vec![s.shallow_clone()],
        };
        parts.extend(extra.map(Tensor::shallow_clone));
        Tensor::cat(&parts, 1)
    }

    /// The hidden layers with ReLU, then the output layer (no activation).
    fn forward(&self, layout: &InputLayout, s: &Tensor, extra: Option<&Tensor>) -> Tensor {
        let mut x = self.features(layout, s, extra);
        let last = self.layers.len() - 1;
        for (i, l) in self.layers.iter().enumerate() {
            x = l.forward(&x);
            if i < last {
                x = x.relu();
            }
        }
        x
    }

    fn parameters(&self) -> Vec<&Tensor> {
        self.spread
            .iter()
            .chain(&self.layers)
            .flat_map(|d| [&d.w, &d.b])
            .collect()
    }

    /// The parameters' names in the fused layout: `spread.*`, `l1.*` … `lN.*`, `out.*`.
    fn names(&self) -> Vec<String> {
        let mut v = Vec::new();
        if self.spread.is_some() {
            v.extend(["spread.w".to_owned(), "spread.b".to_owned()]);
        }
        let n = self.layers.len();
        for i in 0..n {
            let l = if i + 1 == n {
                "out".to_owned()
            } else {
                format!("l{}", i + 1)
            };
            v.extend([format!("{l}.w"), format!("{l}.b")]);
        }
        v
    }

    fn deep_clone(&self) -> Self {
        Self {
            spread: self.spread.as_ref().map(Dense::deep_clone),
            layers: self.layers.iter().map(Dense::deep_clone).collect(),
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
}

impl Reference {
    /// A fresh learner for `shape` (K nodes, or K nodes and a fleet) with the hidden layers
    /// `hidden` (any number, any widths); weights drawn from `rng` as PyTorch's `nn.Linear`
    /// draws them (actor, then Q1, then Q2); targets start as copies.
    pub fn new(
        shape: impl Into<Shape>,
        hidden: &[i64],
        cfg: &Td3Config,
        tricks: Tricks,
        rng: &mut ChaCha8Rng,
    ) -> Self {
        let layout = InputLayout::new(
            shape.into(),
            tricks.information_enhancement,
            tricks.dimension_spread,
        );
        let na = layout.action_dim() as i64;
        let actor = Mlp::new(&layout, hidden, 0, na, rng);
        let q1 = Mlp::new(&layout, hidden, na, 1, rng);
        let q2 = Mlp::new(&layout, hidden, na, 1, rng);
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
        }
    }

    /// The network state from server observations: without trick 1, ζ is dropped.
    fn state(&self, obs: &Tensor) -> Tensor {
        obs.narrow(1, 0, self.layout.state_dim() as i64)
    }

    fn pi(&self, net: &Mlp, s: &Tensor) -> Tensor {
        net.forward(&self.layout, s, None).tanh()
    }

    fn q(&self, net: &Mlp, s: &Tensor, a: &Tensor) -> Tensor {
        net.forward(&self.layout, s, Some(a))
    }

    fn critic_parameters(&self) -> Vec<&Tensor> {
        self.q1
            .parameters()
            .into_iter()
            .chain(self.q2.parameters())
            .collect()
    }
}

impl Reference {
    /// Both Adams' moments in the fused backend's flat layout (the actor's parameters in order;
    /// the critics' stacked per parameter, Q1 then Q2), so that a checkpoint of either backend
    /// has one format.
    pub fn moments(&self) -> Moments {
        let values = |t: &Tensor| Vec::<f32>::try_from(t.reshape(-1)).unwrap_or_default();
        let flat = |v: &[Tensor]| -> Vec<f32> { v.iter().flat_map(values).collect() };
        let n = self.q1.parameters().len();
        let stacked = |v: &[Tensor]| -> Vec<f32> {
            (0..n)
                .flat_map(|i| [&v[i], &v[n + i]].into_iter().flat_map(values))
                .collect()
        };
        Moments {
            actor_m: flat(&self.actor_opt.m),
            actor_v: flat(&self.actor_opt.v),
            critic_m: stacked(&self.critic_opt.m),
            critic_v: stacked(&self.critic_opt.v),
            actor_step: self.actor_opt.step as u64,
            critic_step: self.critic_opt.step as u64,
            updates: self.updates,
        }
    }

    /// Restores what [`Reference::moments`] returned (of a run of the same networks).
    pub fn load_moments(&mut self, m: &Moments) -> Result<(), String> {
        fn fill(dst: &[Tensor], src: &[f32], what: &str) -> Result<(), String> {
            let want: usize = dst.iter().map(Tensor::numel).sum();
            if want != src.len() {
                return Err(format!("{what}: expected {want} values, got {}", src.len()));
            }
            let mut off = 0;
            tch::no_grad(|| {
                for t in dst {
                    let n = t.numel();
                    let mut t = t.shallow_clone();
                    t.copy_(&Tensor::from_slice(&src[off..off + n]).view(t.size().as_slice()));
                    off += n;
                }
            });
            Ok(())
        }
        let n = self.q1.parameters().len();
        let stacked = |v: &[Tensor]| -> Vec<Tensor> {
            (0..n)
                .flat_map(|i| [v[i].shallow_clone(), v[n + i].shallow_clone()])
                .collect()
        };
        fill(&self.actor_opt.m, &m.actor_m, "adam.actor.m")?;
        fill(&self.actor_opt.v, &m.actor_v, "adam.actor.v")?;
        fill(&stacked(&self.critic_opt.m), &m.critic_m, "adam.critic.m")?;
        fill(&stacked(&self.critic_opt.v), &m.critic_v, "adam.critic.v")?;
        self.actor_opt.step = i32::try_from(m.actor_step).map_err(|e| e.to_string())?;
        self.critic_opt.step = i32::try_from(m.critic_step).map_err(|e| e.to_string())?;
        self.updates = m.updates;
        Ok(())
    }
}

/// A learner's optimiser state and counters, in the fused backend's flat layout.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Moments {
    /// The actor's Adam first moments.
    pub actor_m: Vec<f32>,
    /// The actor's Adam second moments.
    pub actor_v: Vec<f32>,
    /// The critics' first moments (per parameter: Q1's, then Q2's).
    pub critic_m: Vec<f32>,
    /// The critics' second moments.
    pub critic_v: Vec<f32>,
    /// Adam steps of the actor's optimiser.
    pub actor_step: u64,
    /// Adam steps of the critics' optimiser.
    pub critic_step: u64,
    /// Critic updates so far.
    pub updates: u64,
}

/// Q1 and Q2 of one layer stacked as the fused critic stores them: `[2, …]`, biases `[2, 1, n]`.
fn stack(q1: &Mlp, q2: &Mlp) -> Vec<Named> {
    q1.names()
        .into_iter()
        .zip(q1.parameters().into_iter().zip(q2.parameters()))
        .map(|(name, (a, b))| {
            let t = Tensor::stack(&[a.detach(), b.detach()], 0);
            let t = if t.dim() == 2 { t.unsqueeze(1) } else { t };
            Named {
                name,
                shape: t.size(),
                values: Vec::<f32>::try_from(t.reshape(-1)).unwrap_or_default(),
            }
        })
        .collect()
}

fn single(net: &Mlp) -> Vec<Named> {
    net.names()
        .into_iter()
        .zip(net.parameters())
        .map(|(name, p)| Named {
            name,
            shape: p.size(),
            values: Vec::<f32>::try_from(p.detach().reshape(-1)).unwrap_or_default(),
        })
        .collect()
}

fn load_single(what: &str, net: &Mlp, given: &[Named]) -> Result<(), String> {
    let want: Vec<(String, Vec<i64>)> = net
        .names()
        .into_iter()
        .zip(net.parameters().iter().map(|p| p.size()))
        .collect();
    let mut values = flat_values(what, &want, given)?.into_iter();
    tch::no_grad(|| {
        for p in net.parameters() {
            let n = p.numel();
            let v: Vec<f32> = values.by_ref().take(n).collect();
            let mut p = p.shallow_clone();
            p.copy_(&Tensor::from_slice(&v).view(p.size().as_slice()));
        }
    });
    Ok(())
}

fn load_stacked(what: &str, q1: &Mlp, q2: &Mlp, given: &[Named]) -> Result<(), String> {
    let want: Vec<(String, Vec<i64>)> = q1
        .names()
        .into_iter()
        .zip(q1.parameters().iter().map(|p| {
            let mut s = vec![2];
            if p.dim() == 1 {
                s.push(1);
            }
            s.extend(p.size());
            s
        }))
        .collect();
    flat_values(what, &want, given)?;
    tch::no_grad(|| {
        for (g, (a, b)) in given
            .iter()
            .zip(q1.parameters().into_iter().zip(q2.parameters()))
        {
            let t = Tensor::from_slice(&g.values).view(g.shape.as_slice());
            for (i, p) in [a, b].into_iter().enumerate() {
                let mut p = p.shallow_clone();
                p.copy_(&t.get(i as i64).view(p.size().as_slice()));
            }
        }
    });
    Ok(())
}

impl Backend for Reference {
    fn act(&self, obs: &[f32], n: usize) -> Vec<f32> {
        let o = Tensor::from_slice(obs).view([n as i64, -1]);
        let a = tch::no_grad(|| self.pi(&self.actor, &self.state(&o)));
        Vec::<f32>::try_from(a.reshape(-1)).unwrap_or_default()
    }

    fn target(&self, b: &Batch, noise: &Tensor) -> Tensor {
        tch::no_grad(|| {
            let s2 = self.state(&b.next_obs);
            let c = self.cfg.target_noise_clip;
            let a2 = (self.pi(&self.actor_target, &s2) + noise.clamp(-c, c)).clamp(-1.0, 1.0);
            let q = self
                .q(&self.q1_target, &s2, &a2)
                .minimum(&self.q(&self.q2_target, &s2, &a2));
            let done = if self.tricks.done_or_terminated {
                b.terminated.shallow_clone()
            } else {
                (&b.terminated + &b.truncated).clamp_max(1.0)
            };
            &b.rew + (1.0 - done) * self.cfg.gamma * q
        })
    }

    fn update(&mut self, b: &Batch, noise: &Tensor) -> UpdateStats {
        let y = self.target(b, noise);
        let s = self.state(&b.obs);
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
            let actor_loss = -self
                .q(&self.q1, &s, &self.pi(&self.actor, &s))
                .mean(Kind::Float);
            let params: Vec<Tensor> = self
                .actor
                .parameters()
                .into_iter()
                .map(Tensor::shallow_clone)
                .collect();
            self.actor_opt
                .step(&actor_loss, &params.iter().collect::<Vec<_>>());
            stats.actor_loss = Some(actor_loss.double_value(&[]));
            let tau = self.cfg.tau;
            polyak(&self.q1, &self.q1_target, tau);
            polyak(&self.q2, &self.q2_target, tau);
            polyak(&self.actor, &self.actor_target, tau);
        }
        stats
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
        load_single("actor", &self.actor, &n.actor)?;
        load_single("actor_target", &self.actor_target, &n.actor_target)?;
        load_stacked("critic", &self.q1, &self.q2, &n.critic)?;
        load_stacked(
            "critic_target",
            &self.q1_target,
            &self.q2_target,
            &n.critic_target,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Hidden;
    use crate::replay::Replay;
    use crate::td3::Agent;
    use rand::SeedableRng;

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
        // The paper's shape, and a fleet of three with altitude control (nine action values).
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
        for shape in [Shape::from(4), fleet] {
            for tricks in [Tricks::default(), all_off] {
                for hidden in &layers {
                    cases.push((shape, tricks, hidden.clone()));
                }
            }
        }
        for (shape, tricks, hidden) in cases {
            let c = Td3Config { hidden, ..cfg() };
            let na = shape.action_dim();
            let mut fused = Agent::new(shape, &c, tricks, &mut ChaCha8Rng::seed_from_u64(1));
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
                    Backend::update(&mut reference, &b, &n),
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
            let (f, r) = (fused.networks(), reference.networks());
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
                assert!(nf > 0.0, "{tricks:?}: {name} did not move");
                let cos = cosine(&df, &dr);
                assert!(cos > 0.999, "{tricks:?}: {name} moves differ, cosine {cos}");
                assert!(
                    (nf - nr).abs() < 1e-2 * nf,
                    "{tricks:?}: {name} moved {nf} against {nr}"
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
        let first = Backend::update(&mut r, &b, &n).critic_loss;
        let mut last = first;
        for _ in 0..300 {
            last = Backend::update(&mut r, &b, &n).critic_loss;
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
}
