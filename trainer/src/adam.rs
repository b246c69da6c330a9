//! Adam with state the checkpoint can save (tch's optimisers cannot), computing exactly PyTorch's
//! single-tensor `torch.optim.Adam` update on a network's flat parameter leaf.

use tch::Tensor;

/// Adam's moments and step count for one parameter set.
#[derive(Debug)]
pub struct Adam {
    /// Learning rate.
    pub lr: f64,
    /// β₁.
    pub beta1: f64,
    /// β₂.
    pub beta2: f64,
    /// ε.
    pub eps: f64,
    /// First moment, same shape as the parameters.
    pub m: Tensor,
    /// Second moment.
    pub v: Tensor,
    /// Updates taken.
    pub step: u64,
}

impl Adam {
    /// Zeroed moments for `params` with PyTorch's defaults β = (0.9, 0.999), ε = 1e-8.
    pub fn new(params: &Tensor, lr: f64) -> Self {
        Self {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            m: params.zeros_like().detach(),
            v: params.zeros_like().detach(),
            step: 0,
        }
    }

    /// One update of `params` from its accumulated gradient:
    /// `m ← lerp(m, g, 1−β₁)`, `v ← β₂v + (1−β₂)g²`,
    /// `p ← p − (lr/(1−β₁ᵗ))·m / (sqrt(v)/sqrt(1−β₂ᵗ) + ε)`.
    pub fn update(&mut self, params: &Tensor) {
        tch::no_grad(|| {
            let g = params.grad();
            self.step += 1;
            let t = self.step as i32;
            let _ = self.m.lerp_(&g, 1.0 - self.beta1);
            let _ = self.v.g_mul_scalar_(self.beta2);
            let _ = self.v.addcmul_(&(&g * (1.0 - self.beta2)), &g);
            let bc1 = 1.0 - self.beta1.powi(t);
            let bc2_sqrt = (1.0 - self.beta2.powi(t)).sqrt();
            let denom = (self.v.sqrt() / bc2_sqrt).g_add_scalar_(self.eps);
            let step = &self.m * (-self.lr / bc1) / denom;
            let _ = params.shallow_clone().g_add_(&step);
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Kind;

    /// Reference values printed by `torch.optim.Adam` (PyTorch 2.15.0) for the same problems.
    #[test]
    fn matches_pytorch_adam() {
        let run = |p0: &[f32], lr: f64, steps: usize, f: &dyn Fn(&Tensor) -> Tensor| {
            let p = Tensor::from_slice(p0).set_requires_grad(true);
            let mut opt = Adam::new(&p, lr);
            for _ in 0..steps {
                let mut q = p.shallow_clone();
                q.zero_grad();
                f(&p).backward();
                opt.update(&p);
            }
            crate::nets::to_vec(&p)
        };
        // f(p) = Σ p², lr 0.1, 3 steps.
        let got = run(&[1.0, -2.0, 3.0], 0.1, 3, &|p| (p * p).sum(Kind::Float));
        for (g, w) in got.iter().zip([0.7015863f32, -1.7006234, 2.7003815]) {
            assert!((g - w).abs() < 2e-6, "{got:?}");
        }
        // f(p) = Σ p³ + p₀p₁, lr 0.01, 5 steps.
        let got = run(&[0.5, -0.25, 2.0], 0.01, 5, &|p| {
            p.pow_tensor_scalar(3).sum(Kind::Float) + p.get(0) * p.get(1)
        });
        for (g, w) in got.iter().zip([0.4505475f32, -0.3000359, 1.9500457]) {
            assert!((g - w).abs() < 2e-6, "{got:?}");
        }
    }
}
