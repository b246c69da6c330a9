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
    /// A teacher's action per row, `[B, A]`, in a batch made [`Batch::with_labels`].
    pub(crate) teacher: Option<Tensor>,
    /// 1 where the row has a teacher's action, `[B, 1]`, beside `teacher`.
    pub(crate) labelled: Option<Tensor>,
    /// The discount of each row's bootstrap, `[B, 1]`, in a batch made
    /// [`Batch::with_discounts`] (n-step returns).
    pub(crate) discount: Option<Tensor>,
}

/// A teacher's action per transition, for a buffer made [`Replay::with_labels`].
#[derive(Clone, Debug, PartialEq)]
pub struct Labels {
    /// `[capacity][act_dim]`, in the actor's `[-1, 1]^A` space.
    pub act: Vec<f32>,
    /// `[capacity]`, 1 where the transition has a teacher's action, else 0.
    pub has: Vec<f32>,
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
    /// The teacher's actions, when the buffer keeps them (behaviour cloning).
    pub labels: Option<Labels>,
    /// `[capacity]`: each transition's bootstrap discount (γᵏ of an n-step return), when the
    /// buffer keeps them.
    pub discount: Option<Vec<f32>>,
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
            labels: None,
            discount: None,
        }
    }

    /// The same buffer keeping each transition's bootstrap discount
    /// ([`Replay::push_discounted`]), which minibatches made [`Batch::with_discounts`] carry.
    pub fn with_discounts(mut self) -> Self {
        self.discount = Some(vec![0.0; self.capacity]);
        self
    }

    /// The same buffer keeping a teacher's action beside each transition
    /// ([`Replay::push_labelled`]), which minibatches made [`Batch::with_labels`] carry.
    pub fn with_labels(mut self) -> Self {
        self.labels = Some(Labels {
            act: vec![0.0; self.capacity * self.act_dim],
            has: vec![0.0; self.capacity],
        });
        self
    }

    /// Stores one transition, overwriting the oldest when full (without a teacher's action).
    pub fn push(
        &mut self,
        obs: &[f32],
        act: impl AsRef<[f32]>,
        rew: f32,
        next_obs: &[f32],
        terminated: bool,
        truncated: bool,
    ) {
        self.push_labelled(obs, act, rew, next_obs, terminated, truncated, None);
    }

    /// [`Replay::push`] with a teacher's action for the transition's state (`None`: it has
    /// none). Panics when given one and the buffer keeps none.
    #[allow(clippy::too_many_arguments)]
    pub fn push_labelled(
        &mut self,
        obs: &[f32],
        act: impl AsRef<[f32]>,
        rew: f32,
        next_obs: &[f32],
        terminated: bool,
        truncated: bool,
        label: Option<&[f32]>,
    ) {
        self.push_discounted(obs, act, rew, next_obs, terminated, truncated, label, None);
    }

    /// [`Replay::push_labelled`] with the transition's bootstrap discount (an n-step return's
    /// γᵏ; `None`: 0 in a buffer that keeps discounts). Panics when given a discount and the
    /// buffer keeps none.
    #[allow(clippy::too_many_arguments)]
    pub fn push_discounted(
        &mut self,
        obs: &[f32],
        act: impl AsRef<[f32]>,
        rew: f32,
        next_obs: &[f32],
        terminated: bool,
        truncated: bool,
        label: Option<&[f32]>,
        discount: Option<f32>,
    ) {
        let (i, d, a) = (self.pos, self.dim, self.act_dim);
        match (&mut self.discount, discount) {
            (Some(v), g) => v[i] = g.unwrap_or(0.0),
            (None, Some(_)) => panic!("a discount for a buffer that keeps none"),
            (None, None) => {}
        }
        match (&mut self.labels, label) {
            (Some(l), Some(t)) => {
                l.act[i * a..(i + 1) * a].copy_from_slice(t);
                l.has[i] = 1.0;
            }
            (Some(l), None) => {
                l.act[i * a..(i + 1) * a].fill(0.0);
                l.has[i] = 0.0;
            }
            (None, Some(_)) => panic!("a teacher's action for a buffer that keeps none"),
            (None, None) => {}
        }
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
    /// `replay.act` `[len, A]`, `replay.rew` `[len]`, `replay.terminated`, `replay.truncated`,
    /// and with labels `replay.teacher` `[len, A]` and `replay.labelled` `[len]`), for a
    /// checkpoint; [`Replay::load_tensors`] reads them back with `len` and `pos`.
    pub fn tensors(&self) -> Tensors {
        self.tensors_as("replay")
    }

    /// [`Replay::tensors`] under another prefix than `replay` (a second buffer's, say).
    pub fn tensors_as(&self, prefix: &str) -> Tensors {
        let len = self.len;
        let mut t = Tensors::new();
        for (name, v, per) in self.fields() {
            let shape = if per == 1 { vec![len] } else { vec![len, per] };
            t.insert(format!("{prefix}.{name}"), (v[..len * per].to_vec(), shape));
        }
        t
    }

    /// The buffers by checkpoint name (after the prefix), with their values per transition.
    fn fields(&self) -> Vec<(&'static str, &Vec<f32>, usize)> {
        let (d, na) = (self.dim, self.act_dim);
        let mut f = vec![
            ("obs", &self.obs, d),
            ("next_obs", &self.next_obs, d),
            ("act", &self.act, na),
            ("rew", &self.rew, 1),
            ("terminated", &self.terminated, 1),
            ("truncated", &self.truncated, 1),
        ];
        if let Some(l) = &self.labels {
            f.push(("teacher", &l.act, na));
            f.push(("labelled", &l.has, 1));
        }
        if let Some(g) = &self.discount {
            f.push(("discount", g, 1));
        }
        f
    }

    /// [`Replay::fields`], writable, in the same order.
    fn fields_mut(&mut self) -> Vec<(&'static str, &mut Vec<f32>, usize)> {
        let (d, na) = (self.dim, self.act_dim);
        let mut f = vec![
            ("obs", &mut self.obs, d),
            ("next_obs", &mut self.next_obs, d),
            ("act", &mut self.act, na),
            ("rew", &mut self.rew, 1),
            ("terminated", &mut self.terminated, 1),
            ("truncated", &mut self.truncated, 1),
        ];
        if let Some(l) = &mut self.labels {
            f.push(("teacher", &mut l.act, na));
            f.push(("labelled", &mut l.has, 1));
        }
        if let Some(g) = &mut self.discount {
            f.push(("discount", g, 1));
        }
        f
    }

    /// Restores what [`Replay::tensors`] wrote of a buffer holding `len` transitions whose next
    /// write goes to `pos`. Every tensor and the position are checked first: an error (naming
    /// what is wrong) changes nothing.
    pub fn load_tensors(&mut self, t: &Tensors, len: usize, pos: usize) -> Result<(), String> {
        self.load_tensors_as("replay", t, len, pos)
    }

    /// [`Replay::load_tensors`] of what [`Replay::tensors_as`] wrote under `prefix`.
    pub fn load_tensors_as(
        &mut self,
        prefix: &str,
        t: &Tensors,
        len: usize,
        pos: usize,
    ) -> Result<(), String> {
        if len > self.capacity {
            return Err(format!(
                "the {prefix} holds {len} transitions, over the capacity {}",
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
                "the {prefix} position {pos} does not fit its {len} transitions (capacity {}): the checkpoint is corrupt",
                self.capacity
            ));
        }
        let mut given = Vec::new();
        for (name, _, per) in self.fields() {
            let name = format!("{prefix}.{name}");
            let (v, _) = t
                .get(&name)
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
        for ((_, buf, per), v) in self.fields_mut().into_iter().zip(given) {
            buf[..len * per].copy_from_slice(v);
        }
        self.len = len;
        self.pos = pos;
        Ok(())
    }

    /// `n` transitions drawn uniformly with replacement.
    pub fn sample(&self, n: usize, rng: &mut ChaCha8Rng) -> Batch {
        let mut b = Batch::zeros_for(n, self.dim, self.act_dim);
        if self.labels.is_some() {
            b = b.with_labels();
        }
        if self.discount.is_some() {
            b = b.with_discounts();
        }
        self.sample_into(&mut b, rng);
        b
    }

    /// As many transitions as `b` has rows, drawn as [`sample`](Self::sample) draws them, into
    /// `b`'s tensors: the update loop's path, which allocates nothing. Panics unless `b` was
    /// made for this buffer's observation length, or when the buffer is empty.
    pub fn sample_into(&self, b: &mut Batch, rng: &mut ChaCha8Rng) {
        self.sample_rows_into(b, 0..b.rows(), rng);
    }

    /// `b`'s rows `own` from this buffer, then the rest from `other` (the demonstrations, say),
    /// each drawn as [`sample_into`](Self::sample_into) draws: with no rows from `other`, the
    /// same draws and batch as `sample_into`.
    pub fn sample_mixed_into(
        &self,
        other: &Replay,
        own: usize,
        b: &mut Batch,
        rng: &mut ChaCha8Rng,
    ) {
        let n = b.rows();
        assert!(own <= n, "{own} of {n} rows");
        self.sample_rows_into(b, 0..own, rng);
        other.sample_rows_into(b, own..n, rng);
    }

    /// Transitions drawn uniformly with replacement into `b`'s `rows`, one draw per row in
    /// order; a batch with labels gets each row's teacher action (none, `labelled` 0, from a
    /// buffer that keeps none).
    #[allow(unsafe_code)]
    fn sample_rows_into(&self, b: &mut Batch, rows: std::ops::Range<usize>, rng: &mut ChaCha8Rng) {
        let (n, d, a) = (b.rows(), self.dim, self.act_dim);
        if rows.is_empty() {
            return;
        }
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
        let mut fields: Vec<&Tensor> = b.fields().to_vec();
        if let (Some(t), Some(l)) = (&b.teacher, &b.labelled) {
            fields.push(t);
            fields.push(l);
        }
        let discounted = b.discount.is_some();
        if let Some(g) = &b.discount {
            fields.push(g);
        }
        // SAFETY: the batch's fields are written under a unique borrow of the batch, and nothing else holds them.
        unsafe {
            kernels::with_memory(&[], &fields, |_, mut w| {
                let mut disc = discounted.then(|| w.pop().expect("the discount field"));
                let labels = if w.len() == 8 {
                    let l = w.split_off(6);
                    Some(l)
                } else {
                    None
                };
                let [obs, act, rew, next_obs, term, trunc]: [&mut [f32]; 6] =
                    w.try_into().expect("six fields");
                let mut labels = labels.map(|l| {
                    let [t, h]: [&mut [f32]; 2] = l.try_into().expect("two label fields");
                    (t, h)
                });
                for r in rows {
                    let i = rng.random_range(0..self.len);
                    obs[r * d..(r + 1) * d].copy_from_slice(&self.obs[i * d..(i + 1) * d]);
                    next_obs[r * d..(r + 1) * d]
                        .copy_from_slice(&self.next_obs[i * d..(i + 1) * d]);
                    act[r * a..(r + 1) * a].copy_from_slice(&self.act[i * a..(i + 1) * a]);
                    rew[r] = self.rew[i];
                    term[r] = self.terminated[i];
                    trunc[r] = self.truncated[i];
                    if let Some(g) = disc.as_mut() {
                        g[r] = self.discount.as_ref().map_or(0.0, |v| v[i]);
                    }
                    if let Some((t, h)) = labels.as_mut() {
                        match &self.labels {
                            Some(l) => {
                                t[r * a..(r + 1) * a].copy_from_slice(&l.act[i * a..(i + 1) * a]);
                                h[r] = l.has[i];
                            }
                            None => {
                                t[r * a..(r + 1) * a].fill(0.0);
                                h[r] = 0.0;
                            }
                        }
                    }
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
            teacher: None,
            labelled: None,
            discount: None,
        }
    }

    /// The same batch with room for each row's bootstrap discount (n-step returns).
    pub fn with_discounts(mut self) -> Self {
        let n = self.rows() as i64;
        self.discount = Some(Tensor::zeros([n, 1], (Kind::Float, Device::Cpu)));
        self
    }

    /// The same batch with room for a teacher's action per row (behaviour cloning).
    pub fn with_labels(mut self) -> Self {
        let (n, a) = (self.rows() as i64, self.act.size()[1]);
        self.teacher = Some(Tensor::zeros([n, a], (Kind::Float, Device::Cpu)));
        self.labelled = Some(Tensor::zeros([n, 1], (Kind::Float, Device::Cpu)));
        self
    }

    /// Whether it has room for teacher actions ([`Batch::with_labels`]).
    pub fn has_labels(&self) -> bool {
        self.teacher.is_some()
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

    /// A buffer with labels keeps each transition's teacher action (or none), its minibatches
    /// carry them, its checkpoint round trip (under any prefix) is exact, and a mixed draw with
    /// no rows of the other buffer is the plain draw.
    #[test]
    fn labels_are_kept_sampled_and_checkpointed_and_mixing_draws_as_documented() {
        let mut r = Replay::new(8, 2).with_labels();
        for i in 0..6_usize {
            let v = i as f32;
            let label = [v / 10.0, -v / 10.0];
            r.push_labelled(
                &[v, v],
                [v, v],
                v,
                &[v, v],
                false,
                false,
                i.is_multiple_of(2).then_some(&label[..]),
            );
        }
        let b = r.sample(32, &mut ChaCha8Rng::seed_from_u64(1));
        let (rew, t, h) = (
            crate::nets::to_vec(&b.rew),
            crate::nets::to_vec(b.teacher.as_ref().unwrap()),
            crate::nets::to_vec(b.labelled.as_ref().unwrap()),
        );
        for row in 0..32 {
            let i = rew[row] as usize;
            let has = i.is_multiple_of(2);
            assert_eq!(h[row], f32::from(u8::from(has)));
            let want = if has {
                [i as f32 / 10.0, -(i as f32) / 10.0]
            } else {
                [0.0, 0.0]
            };
            assert_eq!(t[2 * row..2 * row + 2], want);
        }
        let saved = r.tensors_as("demos");
        assert!(saved.contains_key("demos.teacher") && saved.contains_key("demos.labelled"));
        let mut back = Replay::new(8, 2).with_labels();
        back.load_tensors_as("demos", &saved, r.len, r.pos).unwrap();
        assert_eq!(back, r);
        // A buffer without labels lacks nothing a labelled one's checkpoint needs, and the other
        // way round the labels are asked for by name.
        let e = Replay::new(8, 2)
            .with_labels()
            .load_tensors(&Replay::new(8, 2).tensors(), 0, 0);
        assert_eq!(e.unwrap_err(), "the checkpoint lacks replay.teacher");

        let mut other = Replay::new(8, 2);
        other.push(&[9.0, 9.0], [9.0, 9.0], 9.0, &[9.0, 9.0], false, false);
        let (mut g1, mut g2) = (ChaCha8Rng::seed_from_u64(4), ChaCha8Rng::seed_from_u64(4));
        let (mut a, mut m) = (Batch::zeros(16, 2), Batch::zeros(16, 2));
        r.sample_into(&mut a, &mut g1);
        r.sample_mixed_into(&other, 16, &mut m, &mut g2);
        assert_eq!(
            a.fields().map(crate::nets::to_vec),
            m.fields().map(crate::nets::to_vec)
        );
        // 12 rows of this buffer, then 4 of the other, in that order.
        r.sample_mixed_into(&other, 12, &mut m, &mut g2);
        let rew = crate::nets::to_vec(&m.rew);
        assert!(rew[..12].iter().all(|&v| v < 6.0) && rew[12..].iter().all(|&v| v == 9.0));
    }
}
