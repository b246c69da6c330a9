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
    /// Scratch of the parameters' shape (not state): every pass of the update runs in place.
    buf: Tensor,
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
            buf: params.zeros_like().detach(),
        }
    }

    /// One update of `params` from its gradient `g` (consumed: it is reused as scratch):
    /// PyTorch's `m ← lerp(m, g, 1−β₁)`, `v ← β₂v + (1−β₂)g²`,
    /// `p ← p − (lr/(1−β₁ᵗ))·m / (sqrt(v)/sqrt(1−β₂ᵗ) + ε)`, in eight in-place passes that
    /// allocate nothing. Two rewrites change only the rounding: `v` moves by `lerp(v, g², 1−β₂)`,
    /// and the bias correction `c₂ = sqrt(1−β₂ᵗ)` is multiplied through,
    /// `p ← p + m / ((sqrt(v) + εc₂) / (−lr·c₂/(1−β₁ᵗ)))`.
    pub fn update(&mut self, params: &Tensor, mut g: Tensor) {
        tch::no_grad(|| {
            self.step += 1;
            let t = self.step as i32;
            let bc1 = 1.0 - self.beta1.powi(t);
            let bc2_sqrt = (1.0 - self.beta2.powi(t)).sqrt();
            let _ = self.m.lerp_(&g, 1.0 - self.beta1);
            let _ = g.square_();
            let _ = self.v.lerp_(&g, 1.0 - self.beta2);
            // MKL's sqrt takes a slow path (≈ 10× the pass) for zeros, and ReLU-dead units have
            // v = 0 exactly. From v clamped to the smallest normal float, sqrt(v) ≤ 1.1e-19 is
            // below half an ulp of εc₂ (≥ 3e-10 at ε = 1e-8), so it vanishes in `+ εc₂` just as
            // sqrt(0) does: the clamp changes no bit of the denominator.
            let _ = self
                .v
                .clamp_min_out(&self.buf, f64::from(f32::MIN_POSITIVE));
            let _ = self.buf.sqrt_();
            let _ = self.buf.g_add_scalar_(self.eps * bc2_sqrt);
            let _ = self.buf.g_mul_scalar_(bc1 / (-self.lr * bc2_sqrt));
            let _ = params.shallow_clone().addcdiv_(&self.m, &self.buf);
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
                let g = Tensor::run_backward(&[f(&p)], &[&p], false, false).remove(0);
                opt.update(&p, g);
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
