//! Adam with state the checkpoint can save (tch's optimisers cannot), computing PyTorch's
//! single-tensor `torch.optim.Adam` update on a network's flat parameter tensor, fused into one
//! pass over memory ([`crate::kernels::adam`]).

use tch::Tensor;

use crate::kernels::{self, AdamStep, Halves};
use crate::shards::Shards;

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
    pub(crate) m: Tensor,
    /// Second moment.
    pub(crate) v: Tensor,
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

    /// Counts one step and returns its coefficients, for a step whose pass the caller runs
    /// ([`kernels::adam_step`]).
    pub fn next_step(&mut self) -> AdamStep {
        self.step += 1;
        AdamStep::new(self.lr, (self.beta1, self.beta2), self.eps, self.step)
    }

    /// One update of `params` from the sum of `grads` (the shards' gradients, added in order),
    /// split over the shard threads; with `target`, also Polyak's `target ← lerp(target, params,
    /// τ)` on the new parameters in the same pass, and the bf16 copies in `halves`
    /// ([`kernels::adam`]). PyTorch's arithmetic in `f32`, with the bias
    /// correction multiplied through ([`crate::kernels`]): `m ← lerp(m, g, 1−β₁)`,
    /// `v ← β₂v + (1−β₂)g²`, `p ← p − (lr/(1−β₁ᵗ))·m / (sqrt(v)/sqrt(1−β₂ᵗ) + ε)`.
    ///
    /// # Safety
    ///
    /// As [`kernels::adam`]: `params` and the target are written through these shared handles,
    /// so nothing else may touch their memory (or write the gradients') during the call.
    #[allow(unsafe_code)]
    pub unsafe fn update(
        &mut self,
        shards: &Shards,
        params: &Tensor,
        grads: &[Tensor],
        target: Option<(&Tensor, f64)>,
        halves: Halves<'_>,
    ) {
        let c = self.next_step();
        let mut target = target.map(|(t, tau)| (t.shallow_clone(), tau));
        // SAFETY: the caller's contract is this function's.
        unsafe {
            kernels::adam(
                shards,
                c,
                (params, &mut self.m, &mut self.v),
                grads,
                target.as_mut().map(|(t, tau)| (t, *tau)),
                halves,
            );
        }
    }
}

#[cfg(test)]
#[allow(unsafe_code)]
mod tests {
    use super::*;
    use tch::Kind;

    /// Reference values printed by `torch.optim.Adam` (PyTorch 2.15.0) for the same problems.
    #[test]
    fn matches_pytorch_adam() {
        let run = |p0: &[f32], lr: f64, steps: usize, f: &dyn Fn(&Tensor) -> Tensor| {
            let p = Tensor::from_slice(p0).set_requires_grad(true);
            let mut opt = Adam::new(&p, lr);
            let shards = Shards::new(1);
            for _ in 0..steps {
                let g = Tensor::run_backward(&[f(&p)], &[&p], false, false).remove(0);
                // SAFETY: p, g and the moments are this test's alone.
                unsafe { opt.update(&shards, &p, &[g], None, Halves::default()) };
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

    /// The pass split over threads (in ranges of whole vectors) gives the bits of one pass.
    #[test]
    fn splitting_the_pass_over_threads_changes_no_bit() {
        // Not the global generator: tests run in parallel.
        let wave = |f: f32| {
            Tensor::from_slice(&(0..1000).map(|i| (i as f32 * f).sin()).collect::<Vec<_>>())
        };
        let run = |threads: usize| {
            let (p, t) = (wave(0.1), wave(0.2));
            let grads = [wave(0.3), wave(0.7)];
            let mut opt = Adam::new(&p, 0.01);
            let shards = Shards::new(threads);
            for _ in 0..3 {
                // SAFETY: the tensors are this test's alone.
                unsafe { opt.update(&shards, &p, &grads, Some((&t, 0.005)), Halves::default()) };
            }
            [&p, &t, &opt.m, &opt.v].map(crate::nets::to_vec)
        };
        assert_eq!(run(1), run(2));
        assert_eq!(run(1), run(3));
    }

    /// The bf16 copies a step refreshes in its pass are the conversion of the values it wrote,
    /// on any thread count, and the step's own values are those of a step without copies.
    #[test]
    fn the_bf16_copies_of_a_step_equal_converting_after_it() {
        let wave = |f: f32| {
            Tensor::from_slice(&(0..1000).map(|i| (i as f32 * f).sin()).collect::<Vec<_>>())
        };
        let converted = |t: &Tensor| {
            let mut h = vec![0u16; 1000];
            crate::bf16::convert(&crate::nets::to_vec(t), &mut h);
            h
        };
        let run = |threads: usize, copies: bool| {
            let (p, t) = (wave(0.1), wave(0.2));
            let grads = [wave(0.3), wave(0.7)];
            let mut opt = Adam::new(&p, 0.01);
            let shards = Shards::new(threads);
            let (mut hp, mut ht) = (vec![0u16; 1000], vec![0u16; 1000]);
            for _ in 0..3 {
                let halves = match copies {
                    true => Halves {
                        params: Some(&mut hp),
                        target: Some(&mut ht),
                    },
                    false => Halves::default(),
                };
                // SAFETY: the tensors are this test's alone.
                unsafe { opt.update(&shards, &p, &grads, Some((&t, 0.005)), halves) };
            }
            if copies {
                assert_eq!(hp, converted(&p), "{threads} threads: the parameters' copy");
                assert_eq!(ht, converted(&t), "{threads} threads: the target's copy");
            }
            [&p, &t, &opt.m, &opt.v].map(crate::nets::to_vec)
        };
        let plain = run(1, false);
        for threads in 1..=3 {
            assert_eq!(run(threads, true), plain);
        }
    }

    #[test]
    #[should_panic(expected = "a bf16 copy of another length")]
    fn a_bf16_copy_of_another_length_is_refused() {
        let p = Tensor::from_slice(&[1.0f32; 100]);
        let mut opt = Adam::new(&p, 0.01);
        let mut h = vec![0u16; 99];
        let halves = Halves {
            params: Some(&mut h),
            target: None,
        };
        // SAFETY: the tensors are this test's alone.
        unsafe { opt.update(&Shards::new(2), &p, &[p.zeros_like()], None, halves) };
    }
}
