//! The replay buffer: a ring of transitions with *terminated* and *truncated* stored separately
//! (SPEC §4–5), sampled uniformly with the trainer's seeded generator.

use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use tch::Tensor;

/// One minibatch, as tensors.
#[derive(Debug)]
pub struct Batch {
    /// States `[B, obs_dim]` (the server's full observation).
    pub obs: Tensor,
    /// Actions in the actor's `[-1, 1]²` space, `[B, 2]`.
    pub act: Tensor,
    /// Rewards `[B, 1]`.
    pub rew: Tensor,
    /// Next states `[B, obs_dim]`.
    pub next_obs: Tensor,
    /// 1 where the episode terminated (all nodes served), `[B, 1]`.
    pub terminated: Tensor,
    /// 1 where the episode was truncated at N_max, `[B, 1]`.
    pub truncated: Tensor,
}

/// A fixed-capacity ring of transitions.
#[derive(Clone, Debug, PartialEq)]
pub struct Replay {
    /// Observation length.
    pub dim: usize,
    /// Capacity, transitions.
    pub capacity: usize,
    /// Stored transitions (≤ capacity).
    pub len: usize,
    /// Next slot to write.
    pub pos: usize,
    /// `[capacity][dim]`.
    pub obs: Vec<f32>,
    /// `[capacity][dim]`.
    pub next_obs: Vec<f32>,
    /// `[capacity][2]`.
    pub act: Vec<f32>,
    /// `[capacity]`.
    pub rew: Vec<f32>,
    /// `[capacity]`, 0 or 1.
    pub terminated: Vec<f32>,
    /// `[capacity]`, 0 or 1.
    pub truncated: Vec<f32>,
}

impl Replay {
    /// An empty buffer.
    pub fn new(capacity: usize, dim: usize) -> Self {
        Self {
            dim,
            capacity,
            len: 0,
            pos: 0,
            obs: vec![0.0; capacity * dim],
            next_obs: vec![0.0; capacity * dim],
            act: vec![0.0; capacity * 2],
            rew: vec![0.0; capacity],
            terminated: vec![0.0; capacity],
            truncated: vec![0.0; capacity],
        }
    }

    /// Stores one transition, overwriting the oldest when full.
    pub fn push(
        &mut self,
        obs: &[f32],
        act: [f32; 2],
        rew: f32,
        next_obs: &[f32],
        terminated: bool,
        truncated: bool,
    ) {
        let (i, d) = (self.pos, self.dim);
        self.obs[i * d..(i + 1) * d].copy_from_slice(obs);
        self.next_obs[i * d..(i + 1) * d].copy_from_slice(next_obs);
        self.act[i * 2..i * 2 + 2].copy_from_slice(&act);
        self.rew[i] = rew;
        self.terminated[i] = f32::from(u8::from(terminated));
        self.truncated[i] = f32::from(u8::from(truncated));
        self.pos = (self.pos + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
    }

    /// `n` transitions drawn uniformly with replacement.
    pub fn sample(&self, n: usize, rng: &mut ChaCha8Rng) -> Batch {
        let d = self.dim;
        let mut obs = Vec::with_capacity(n * d);
        let mut next_obs = Vec::with_capacity(n * d);
        let mut act = Vec::with_capacity(n * 2);
        let mut rew = Vec::with_capacity(n);
        let mut term = Vec::with_capacity(n);
        let mut trunc = Vec::with_capacity(n);
        for _ in 0..n {
            let i = rng.random_range(0..self.len);
            obs.extend_from_slice(&self.obs[i * d..(i + 1) * d]);
            next_obs.extend_from_slice(&self.next_obs[i * d..(i + 1) * d]);
            act.extend_from_slice(&self.act[i * 2..i * 2 + 2]);
            rew.push(self.rew[i]);
            term.push(self.terminated[i]);
            trunc.push(self.truncated[i]);
        }
        let (n, d) = (n as i64, d as i64);
        Batch {
            obs: Tensor::from_slice(&obs).view([n, d]),
            act: Tensor::from_slice(&act).view([n, 2]),
            rew: Tensor::from_slice(&rew).view([n, 1]),
            next_obs: Tensor::from_slice(&next_obs).view([n, d]),
            terminated: Tensor::from_slice(&term).view([n, 1]),
            truncated: Tensor::from_slice(&trunc).view([n, 1]),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn ring_overwrites_the_oldest_and_keeps_flags_apart() {
        let mut r = Replay::new(3, 2);
        for i in 0..5 {
            let v = i as f32;
            r.push(&[v, v], [v, -v], v, &[v + 1.0, v + 1.0], i == 3, i == 4);
        }
        assert_eq!((r.len, r.pos), (3, 2));
        assert_eq!(r.rew, [3.0, 4.0, 2.0]);
        assert_eq!(r.terminated, [1.0, 0.0, 0.0]);
        assert_eq!(r.truncated, [0.0, 1.0, 0.0]);
        let b = r.sample(64, &mut ChaCha8Rng::seed_from_u64(0));
        let rew = crate::nets::to_vec(&b.rew);
        assert!(rew.iter().all(|v| [2.0, 3.0, 4.0].contains(v)));
        let term = crate::nets::to_vec(&b.terminated);
        for (r, t) in rew.iter().zip(&term) {
            assert_eq!(*t == 1.0, *r == 3.0);
        }
    }
}
