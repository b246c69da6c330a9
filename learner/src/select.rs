//! The backend a config names ([`crate::config::BackendKind`]), behind one type.

use rand_chacha::ChaCha8Rng;
use tch::Tensor;

use crate::backend::{Backend, Networks, State, UpdateStats};
use crate::config::{BackendKind, Precision, Td3Config, Tricks};
use crate::nets::Shape;
use crate::reference::Reference;
use crate::replay::Batch;
use crate::td3::Agent;

/// A TD3 learner of either backend.
#[derive(Debug)]
pub enum Learner {
    /// The fused backend.
    Fused(Box<Agent>),
    /// The reference backend (the hidden layers of `td3.hidden`).
    Reference(Box<Reference>),
}

impl Learner {
    /// A fresh learner of `cfg.backend`, and only that one. Both backends draw the same initial
    /// weights from `rng` ([`crate::nets::initial_weights`]), so runs of the two differ only by
    /// their arithmetic.
    pub fn new(
        shape: impl Into<Shape>,
        cfg: &Td3Config,
        tricks: Tricks,
        rng: &mut ChaCha8Rng,
    ) -> Result<Self, String> {
        let shape = shape.into();
        if let Some(problem) = cfg.hidden.problem() {
            return Err(format!("td3.hidden: {problem}"));
        }
        if !(cfg.bc_weight.is_finite() && cfg.bc_weight >= 0.0) {
            return Err(format!(
                "td3.bc_weight: must be a finite weight >= 0, not {}",
                cfg.bc_weight
            ));
        }
        if !(1..=1000).contains(&cfg.n_step) {
            return Err(format!(
                "td3.n_step: must be in 1..=1000, not {}",
                cfg.n_step
            ));
        }
        if cfg.bc_q_filter && cfg.bc_weight == 0.0 {
            return Err("td3.bc_q_filter: filters the behaviour-cloning term, which is off (td3.bc_weight = 0)".into());
        }
        if cfg.bc_distance != crate::config::BcDistance::Action && cfg.bc_weight == 0.0 {
            return Err("td3.bc_distance: measures the behaviour-cloning term, which is off (td3.bc_weight = 0)".into());
        }
        if let Some(problem) = cfg.fourier.and_then(|f| f.problem()) {
            return Err(format!("td3.fourier: {problem}"));
        }
        match cfg.backend {
            BackendKind::Fused => {
                if cfg.fourier.is_some() {
                    return Err(
                        "td3.fourier: only the reference backend has the actor's Fourier features (set backend = \"reference\")"
                            .into(),
                    );
                }
                if cfg.critic_layer_norm {
                    return Err(
                        "td3.critic_layer_norm: only the reference backend has LayerNorm in the critics (set backend = \"reference\")"
                            .into(),
                    );
                }
                if cfg.n_step != 1 {
                    return Err(
                        "td3.n_step: only the reference backend has n-step returns (set backend = \"reference\")"
                            .into(),
                    );
                }
                Ok(Self::Fused(Box::new(Agent::new(shape, cfg, tricks, rng))))
            }
            BackendKind::Reference => {
                if cfg.precision != Precision::F32 {
                    return Err(
                        "td3.precision: the reference backend computes in f32 only (bf16 needs backend = \"fused\")"
                            .into(),
                    );
                }
                Ok(Self::Reference(Box::new(Reference::new(
                    shape,
                    &cfg.hidden.layers(),
                    cfg,
                    tricks,
                    rng,
                ))))
            }
        }
    }

    /// Runs the fused backend's updates on `n` threads; the reference's libtorch ops on `n`
    /// intra-op threads.
    pub fn set_threads(&mut self, n: usize) {
        match self {
            Self::Fused(a) => a.set_threads(n),
            Self::Reference(_) => tch::set_num_threads(n.max(1) as i32),
        }
    }

    /// The layout of the networks' inputs (and whether the actor is shared by a fleet).
    pub fn layout(&self) -> crate::nets::InputLayout {
        match self {
            Self::Fused(a) => a.layout(),
            Self::Reference(r) => r.layout(),
        }
    }

    /// The actor's parameters (what a policy file holds).
    pub fn actor_named(&self) -> Vec<crate::nets::Named> {
        match self {
            Self::Fused(a) => a.actor_named(),
            Self::Reference(_) => self.networks().actor,
        }
    }

    /// Loads the actor's parameters `given` (a policy file's) into the actor and its target,
    /// checking their names and shapes against this learner's.
    pub fn load_actor(&mut self, given: &[crate::nets::Named]) -> Result<(), String> {
        match self {
            Self::Fused(a) => a.load_actor(given),
            Self::Reference(r) => r.load_actor(given),
        }
    }

    /// The precision of the fused backend's products when it acts; the reference acts in f32
    /// only, and refuses another.
    pub fn set_precision(&mut self, p: Precision) -> Result<(), String> {
        match self {
            Self::Fused(a) => {
                a.set_precision(p);
                Ok(())
            }
            Self::Reference(_) if p == Precision::F32 => Ok(()),
            Self::Reference(_) => Err(format!(
                "precision {p}: the reference backend acts in f32 only"
            )),
        }
    }

    /// The backend's kind.
    pub fn kind(&self) -> BackendKind {
        match self {
            Self::Fused(_) => BackendKind::Fused,
            Self::Reference(_) => BackendKind::Reference,
        }
    }

    fn backend(&self) -> &dyn Backend {
        match self {
            Self::Fused(a) => a.as_ref(),
            Self::Reference(r) => r.as_ref(),
        }
    }

    fn backend_mut(&mut self) -> &mut dyn Backend {
        match self {
            Self::Fused(a) => a.as_mut(),
            Self::Reference(r) => r.as_mut(),
        }
    }
}

impl Backend for Learner {
    fn act(&self, obs: &[f32], n: usize) -> Vec<f32> {
        self.backend().act(obs, n)
    }

    fn target(&self, b: &Batch, noise: &Tensor) -> Tensor {
        self.backend().target(b, noise)
    }

    fn update_with_noise(&mut self, b: &Batch, noise: &Tensor) -> UpdateStats {
        self.backend_mut().update_with_noise(b, noise)
    }

    fn noise_shape(&self) -> (f64, usize) {
        self.backend().noise_shape()
    }

    fn update(&mut self, b: &Batch, rng: &mut ChaCha8Rng) -> UpdateStats {
        self.backend_mut().update(b, rng)
    }

    fn updates(&self) -> u64 {
        self.backend().updates()
    }

    fn networks(&self) -> Networks {
        self.backend().networks()
    }

    fn load_networks(&mut self, n: &Networks) -> Result<(), String> {
        self.backend_mut().load_networks(n)
    }

    fn state(&self) -> State {
        self.backend().state()
    }

    fn load_state(&mut self, s: &State) -> Result<(), String> {
        self.backend_mut().load_state(s)
    }

    fn set_bc_weight(&mut self, w: f64) {
        self.backend_mut().set_bc_weight(w);
    }

    fn imitation_step(&mut self, b: &Batch) -> Option<f64> {
        self.backend_mut().imitation_step(b)
    }

    fn reset_actor(&mut self, rng: &mut ChaCha8Rng) {
        self.backend_mut().reset_actor(rng)
    }
}
