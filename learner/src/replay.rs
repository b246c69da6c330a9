//! The replay buffer: a ring of transitions with *terminated* and *truncated* stored separately
//! (MODEL §4–5), sampled uniformly with the trainer's seeded generator.

use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use tch::{Device, Kind, Tensor};

use crate::kernels;
use crate::nets::Tensors;

/// One minibatch, as tensors. Its fields stay in the crate: the update lends their memory to
/// its passes, which is sound only while nothing else can reach it.
#[derive(Debug)]
pub struct Batch {
    /// States `[B, obs_dim]` (the server's full observation).
    pub(crate) obs: Tensor,
    /// Actions in the actor's `[-1, 1]^A` space, `[B, A]` (A = 2 in the paper's model).
    pub(crate) act: Tensor,
    /// Rewards `[B, 1]`.
    pub(crate) rew: Tensor,
    /// Next states `[B, obs_dim]`.
    pub(crate) next_obs: Tensor,
    /// 1 where the episode terminated (all nodes served), `[B, 1]`.
    pub(crate) terminated: Tensor,
    /// 1 where the episode was truncated at N_max, `[B, 1]`.
    pub(crate) truncated: Tensor,
}

/// A fixed-capacity ring of transitions.
#[derive(Clone, Debug, PartialEq)]
pub struct Replay {
    /// Observation length.
    pub dim: usize,
    /// Action components, A.
    pub act_dim: usize,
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
    /// `[capacity][act_dim]`.
    pub act: Vec<f32>,
    /// `[capacity]`.
    pub rew: Vec<f32>,
    /// `[capacity]`, 0 or 1.
    pub terminated: Vec<f32>,
    /// `[capacity]`, 0 or 1.
    pub truncated: Vec<f32>,
}

impl Replay {
    /// An empty buffer for the paper's two action components.
    pub fn new(capacity: usize, dim: usize) -> Self {
        Self::with_action_dim(capacity, dim, 2)
    }

    /// An empty buffer for observations of `dim` and actions of `act_dim` values.
    pub fn with_action_dim(capacity: usize, dim: usize, act_dim: usize) -> Self {
        Self {
            dim,
            act_dim,
            capacity,
            len: 0,
            pos: 0,
            obs: vec![0.0; capacity * dim],
            next_obs: vec![0.0; capacity * dim],
            act: vec![0.0; capacity * act_dim],
            rew: vec![0.0; capacity],
            terminated: vec![0.0; capacity],
            truncated: vec![0.0; capacity],
        }
    }

    /// Stores one transition, overwriting the oldest when full.
    pub fn push(
        &mut self,
        obs: &[f32],
        act: impl AsRef<[f32]>,
        rew: f32,
        next_obs: &[f32],
        terminated: bool,
        truncated: bool,
    ) {
        let (i, d, a) = (self.pos, self.dim, self.act_dim);
        self.obs[i * d..(i + 1) * d].copy_from_slice(obs);
        self.next_obs[i * d..(i + 1) * d].copy_from_slice(next_obs);
        self.act[i * a..(i + 1) * a].copy_from_slice(act.as_ref());
        self.rew[i] = rew;
        self.terminated[i] = f32::from(u8::from(terminated));
        self.truncated[i] = f32::from(u8::from(truncated));
        self.pos = (self.pos + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
    }

    /// The stored transitions as named tensors (`replay.obs` `[len, dim]`, `replay.next_obs`,
    /// `replay.act` `[len, A]`, `replay.rew` `[len]`, `replay.terminated`, `replay.truncated`),
    /// for a checkpoint; [`Replay::load_tensors`] reads them back with `len` and `pos`.
    pub fn tensors(&self) -> Tensors {
        let len = self.len;
        let mut t = Tensors::new();
        for (name, v, per) in self.fields() {
            let shape = if per == 1 { vec![len] } else { vec![len, per] };
            t.insert(name.to_owned(), (v[..len * per].to_vec(), shape));
        }
        t
    }

    /// The buffers by checkpoint name, with their values per transition.
    fn fields(&self) -> [(&'static str, &Vec<f32>, usize); 6] {
        let (d, na) = (self.dim, self.act_dim);
        [
            ("replay.obs", &self.obs, d),
            ("replay.next_obs", &self.next_obs, d),
            ("replay.act", &self.act, na),
            ("replay.rew", &self.rew, 1),
            ("replay.terminated", &self.terminated, 1),
            ("replay.truncated", &self.truncated, 1),
        ]
    }

    /// Restores what [`Replay::tensors`] wrote of a buffer holding `len` transitions whose next
    /// write goes to `pos`. Every tensor and the position are checked first: an error (naming
    /// what is wrong) changes nothing.
    pub fn load_tensors(&mut self, t: &Tensors, len: usize, pos: usize) -> Result<(), String> {
        if len > self.capacity {
            return Err(format!(
                "the replay holds {len} transitions, over the capacity {}",
                self.capacity
            ));
        }
        // The next write goes to `pos`: the end of the filled part until the buffer is full,
        // then anywhere in it (the ring wraps).
        let pos_ok = if len < self.capacity {
            pos == len
        } else {
            pos < self.capacity
        };
        if !pos_ok {
            return Err(format!(
                "the replay position {pos} does not fit its {len} transitions (capacity {}): the checkpoint is corrupt",
                self.capacity
            ));
        }
        let mut given = Vec::with_capacity(6);
        for (name, _, per) in self.fields() {
            let (v, _) = t
                .get(name)
                .ok_or_else(|| format!("the checkpoint lacks {name}"))?;
            if v.len() != len * per {
                return Err(format!(
                    "{name} holds {} values, but {len} transitions of {per} need {}: the checkpoint is truncated or corrupt",
                    v.len(),
                    len * per
                ));
            }
            given.push(v);
        }
        let (d, na) = (self.dim, self.act_dim);
        let dst = [
            (&mut self.obs, d),
            (&mut self.next_obs, d),
            (&mut self.act, na),
            (&mut self.rew, 1),
            (&mut self.terminated, 1),
            (&mut self.truncated, 1),
        ];
        for ((buf, per), v) in dst.into_iter().zip(given) {
            buf[..len * per].copy_from_slice(v);
        }
        self.len = len;
        self.pos = pos;
        Ok(())
    }

    /// `n` transitions drawn uniformly with replacement.
    pub fn sample(&self, n: usize, rng: &mut ChaCha8Rng) -> Batch {
        let mut b = Batch::zeros_for(n, self.dim, self.act_dim);
        self.sample_into(&mut b, rng);
        b
    }

    /// As many transitions as `b` has rows, drawn as [`sample`](Self::sample) draws them, into
    /// `b`'s tensors: the update loop's path, which allocates nothing. Panics unless `b` was
    /// made for this buffer's observation length, or when the buffer is empty.
    #[allow(unsafe_code)]
    pub fn sample_into(&self, b: &mut Batch, rng: &mut ChaCha8Rng) {
        let (n, d, a) = (b.rows(), self.dim, self.act_dim);
        assert!(self.len > 0, "sampling an empty replay buffer");
        assert_eq!(
            b.obs.size(),
            [n as i64, d as i64],
            "a batch for observations of another length"
        );
        assert_eq!(
            b.act.size(),
            [n as i64, a as i64],
            "a batch for actions of another length"
        );
        // SAFETY: the batch's fields are written under a unique borrow of the batch, and nothing else holds them.
        unsafe {
            kernels::with_memory(&[], &b.fields(), |_, w| {
                let [obs, act, rew, next_obs, term, trunc]: [&mut [f32]; 6] =
                    w.try_into().expect("six fields");
                for r in 0..n {
                    let i = rng.random_range(0..self.len);
                    obs[r * d..(r + 1) * d].copy_from_slice(&self.obs[i * d..(i + 1) * d]);
                    next_obs[r * d..(r + 1) * d]
                        .copy_from_slice(&self.next_obs[i * d..(i + 1) * d]);
                    act[r * a..(r + 1) * a].copy_from_slice(&self.act[i * a..(i + 1) * a]);
                    rew[r] = self.rew[i];
                    term[r] = self.terminated[i];
                    trunc[r] = self.truncated[i];
                }
            })
        };
    }
}

impl Batch {
    /// `n` rows of zeros for observations of `dim` values and the paper's two action components.
    pub fn zeros(n: usize, dim: usize) -> Self {
        Self::zeros_for(n, dim, 2)
    }

    /// `n` rows of zeros for observations of `dim` and actions of `act_dim` values.
    pub fn zeros_for(n: usize, dim: usize, act_dim: usize) -> Self {
        let z = |w: usize| Tensor::zeros([n as i64, w as i64], (Kind::Float, Device::Cpu));
        Self {
            obs: z(dim),
            act: z(act_dim),
            rew: z(1),
            next_obs: z(dim),
            terminated: z(1),
            truncated: z(1),
        }
    }

    /// Its tensors, in field order.
    pub fn fields(&self) -> [&Tensor; 6] {
        [
            &self.obs,
            &self.act,
            &self.rew,
            &self.next_obs,
            &self.terminated,
            &self.truncated,
        ]
    }

    /// The observations' values, row-major (a copy).
    pub fn obs_values(&self) -> Vec<f32> {
        crate::nets::to_vec(&self.obs)
    }

    /// Rows.
    pub fn rows(&self) -> usize {
        self.rew.size()[0] as usize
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

    #[test]
    fn sampling_into_a_batch_draws_what_sample_draws() {
        let mut r = Replay::new(50, 3);
        for i in 0..40 {
            let v = i as f32;
            r.push(
                &[v, v + 0.5, -v],
                [v, 1.0 - v],
                2.0 * v,
                &[v + 1.0; 3],
                i % 7 == 0,
                i % 5 == 0,
            );
        }
        let fields = |b: &Batch| b.fields().map(crate::nets::to_vec);
        let (mut g1, mut g2) = (ChaCha8Rng::seed_from_u64(3), ChaCha8Rng::seed_from_u64(3));
        let mut reused = Batch::zeros(16, 3);
        for _ in 0..3 {
            let fresh = r.sample(16, &mut g1);
            r.sample_into(&mut reused, &mut g2);
            assert_eq!(fields(&fresh), fields(&reused));
        }
        // A fresh batch of rows drawn one by one, in order.
        let mut g = ChaCha8Rng::seed_from_u64(9);
        let b = r.sample(4, &mut ChaCha8Rng::seed_from_u64(9));
        let want: Vec<f32> = (0..4).map(|_| r.rew[g.random_range(0..r.len)]).collect();
        assert_eq!(crate::nets::to_vec(&b.rew), want);
    }

    #[test]
    #[should_panic(expected = "another length")]
    fn a_batch_for_another_observation_length_is_refused() {
        let mut r = Replay::new(4, 3);
        r.push(&[0.0; 3], [0.0; 2], 0.0, &[0.0; 3], false, false);
        r.sample_into(&mut Batch::zeros(2, 5), &mut ChaCha8Rng::seed_from_u64(0));
    }
}
