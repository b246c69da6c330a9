//! The update's passes (the TD target, the critics' loss and gradient, the actor's loss and
//! gradient through Q1) written out on plain `f32` buffers, with every matrix product a direct
//! call of the BLAS that libtorch carries ([`crate::blas`]).
//!
//! They compute the products autograd would compute for [`Actor::forward`] and
//! [`TwinCritic::forward`] (the tests check both gradients against autograd), but each update
//! thread runs them on its own buffers ([`Workspace`]), reused from update to update, instead of
//! a tensor per intermediate and a libtorch op per step: the biases and ReLUs are one pass over
//! a product's output while it is still in cache, ReLU backward is fused with the bias
//! gradient's column sums, the spread layer writes straight into the columns of the first
//! layer's input, the layers with one or two outputs are dot products, and every weight
//! gradient is written straight into its place in the network's flat gradient. What is left is
//! the matrix products, which is where the FLOPs are.
//!
//! Inputs are row-major: states are the first 2K + lo columns of the observations (row stride
//! [`Dims::obs`]), actions are `[rows, 2]`. Each pass works on a shard of `rows` rows of a
//! minibatch of `batch` rows; losses and gradients are the shard's part of the minibatch's (so
//! the shards' parts add up to them).
//!
//! [`Actor::forward`]: crate::nets::Actor::forward
//! [`TwinCritic::forward`]: crate::nets::TwinCritic::forward

use crate::blas::{Mat, gemm};
use crate::kernels;
use crate::nets::InputLayout;

/// The networks' shapes, as the passes need them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Dims {
    /// 2K: the width of `[b, c]` and of the spread layer.
    pub k2: usize,
    /// Width of the low-dimensional part.
    pub lo: usize,
    /// Input width of the actor's first layer (the critics' is `f + 2`).
    pub f: usize,
    /// Hidden units per layer.
    pub h: usize,
    /// Trick 3: the low part passes the spread layer.
    pub spread: bool,
    /// Row stride of the observations.
    pub obs: usize,
}

impl Dims {
    /// The shapes for `layout`, `hidden` units and observations of `obs` values per row.
    pub fn new(layout: &InputLayout, hidden: usize, obs: usize) -> Self {
        assert!(
            obs >= layout.state_dim(),
            "observations of {obs} values cannot hold a state of {}",
            layout.state_dim()
        );
        Self {
            k2: 2 * layout.k,
            lo: layout.low_dim(),
            f: layout.feature_dim(),
            h: hidden,
            spread: layout.dimension_spread,
            obs,
        }
    }

    /// Sizes of one network's parameters in storage order (one critic's for `critic`).
    fn sizes(&self, critic: bool) -> Vec<usize> {
        let mut v = Vec::new();
        if self.spread {
            v.extend([self.lo * self.k2, self.k2]);
        }
        let (input, out) = if critic { (self.f + 2, 1) } else { (self.f, 2) };
        v.extend([
            input * self.h,
            self.h,
            self.h * self.h,
            self.h,
            self.h * out,
            out,
        ]);
        v
    }

    /// Parameter count of the actor and of both critics.
    pub fn numels(&self) -> (usize, usize) {
        let sum = |c| self.sizes(c).iter().sum::<usize>();
        (sum(false), 2 * sum(true))
    }
}

/// How the TD target is formed (MODEL §5).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TargetRule {
    /// γ.
    pub gamma: f32,
    /// The target policy noise is clipped to `±noise_clip`.
    pub noise_clip: f32,
    /// Trick 4: only *terminated* ends the bootstrap (else *terminated or truncated*).
    pub done_or_terminated: bool,
}

/// One network's parameters (or gradients, or optimiser moments), as slices in storage order.
#[derive(Debug)]
pub struct Layers<T> {
    spread: Option<(T, T)>,
    w1: T,
    b1: T,
    w2: T,
    b2: T,
    w3: T,
    b3: T,
}

impl Layers<&mut [f32]> {
    /// A shorter-lived handle on the same slices.
    pub fn reborrow(&mut self) -> Layers<&mut [f32]> {
        Layers {
            spread: self.spread.as_mut().map(|(w, b)| (&mut **w, &mut **b)),
            w1: &mut *self.w1,
            b1: &mut *self.b1,
            w2: &mut *self.w2,
            b2: &mut *self.b2,
            w3: &mut *self.w3,
            b3: &mut *self.b3,
        }
    }

    /// A shared view.
    pub fn as_ref(&self) -> Layers<&[f32]> {
        Layers {
            spread: self.spread.as_ref().map(|(w, b)| (&**w, &**b)),
            w1: &*self.w1,
            b1: &*self.b1,
            w2: &*self.w2,
            b2: &*self.b2,
            w3: &*self.w3,
            b3: &*self.b3,
        }
    }
}

impl<T> Layers<T> {
    /// The slices in storage order.
    pub fn parts(self) -> Vec<T> {
        let mut v = Vec::with_capacity(8);
        if let Some((w, b)) = self.spread {
            v.extend([w, b]);
        }
        v.extend([self.w1, self.b1, self.w2, self.b2, self.w3, self.b3]);
        v
    }

    fn new(parts: Vec<T>, spread: bool) -> Self {
        let mut it = parts.into_iter();
        let mut next = move || it.next().expect("one slice per parameter");
        let spread = if spread {
            let w = next();
            Some((w, next()))
        } else {
            None
        };
        let (w1, b1, w2, b2, w3, b3) = (next(), next(), next(), next(), next(), next());
        Self {
            spread,
            w1,
            b1,
            w2,
            b2,
            w3,
            b3,
        }
    }
}

/// A slice that splits into two of its kind: `&[f32]` and `&mut [f32]`, so that one function
/// cuts flat storage into parameters for reading and for writing.
pub trait Split: Sized {
    /// Its number of values.
    fn count(&self) -> usize;
    /// The first `n` elements and the rest.
    fn split(self, n: usize) -> (Self, Self);
}

impl Split for &[f32] {
    fn count(&self) -> usize {
        self.len()
    }
    fn split(self, n: usize) -> (Self, Self) {
        self.split_at(n)
    }
}

impl Split for &mut [f32] {
    fn count(&self) -> usize {
        self.len()
    }
    fn split(self, n: usize) -> (Self, Self) {
        self.split_at_mut(n)
    }
}

/// `flat` cut into consecutive parts of `sizes` (`copies` parts of each size in turn), checked
/// to be exactly as long as they are.
fn cut<T: Split>(flat: T, sizes: &[usize], copies: usize) -> Vec<T> {
    let want = copies * sizes.iter().sum::<usize>();
    let len = flat.count();
    assert_eq!(len, want, "a flat network of {len} values, expected {want}");
    let mut rest = flat;
    let mut parts = Vec::with_capacity(copies * sizes.len());
    for &n in sizes {
        for _ in 0..copies {
            let (a, b) = rest.split(n);
            parts.push(a);
            rest = b;
        }
    }
    parts
}

/// The actor's parameters (or gradient) in its flat storage.
fn actor_layers<T: Split>(d: &Dims, flat: T) -> Layers<T> {
    Layers::new(cut(flat, &d.sizes(false), 1), d.spread)
}

/// Both critics' parameters (or gradients, or moments) in their flat storage, where each
/// parameter holds Q1's block, then Q2's.
pub fn critic_layers<T: Split>(d: &Dims, flat: T) -> [Layers<T>; 2] {
    let (mut q1, mut q2) = (Vec::new(), Vec::new());
    let mut parts = cut(flat, &d.sizes(true), 2).into_iter();
    while let (Some(a), Some(b)) = (parts.next(), parts.next()) {
        q1.push(a);
        q2.push(b);
    }
    [Layers::new(q1, d.spread), Layers::new(q2, d.spread)]
}

/// A buffer whose first element is 64-byte aligned wherever the allocator puts it: MKL may
/// round a product differently with other alignments of its operands, and runs must not
/// depend on where a buffer landed.
#[derive(Debug, Default)]
struct Buf {
    v: Vec<f32>,
    off: usize,
    len: usize,
}

impl Buf {
    /// Resizes to `n` zeros.
    fn fit(&mut self, n: usize) {
        const LANES: usize = 64 / size_of::<f32>();
        self.v.clear();
        self.v.resize(n + LANES, 0.0);
        let misalign = (self.v.as_ptr() as usize / size_of::<f32>()) % LANES;
        self.off = (LANES - misalign) % LANES;
        self.len = n;
    }
}

impl std::ops::Deref for Buf {
    type Target = [f32];
    fn deref(&self) -> &[f32] {
        &self.v[self.off..self.off + self.len]
    }
}

impl std::ops::DerefMut for Buf {
    fn deref_mut(&mut self) -> &mut [f32] {
        &mut self.v[self.off..self.off + self.len]
    }
}

/// One update thread's buffers, sized for a shard's rows and reused from update to update.
#[derive(Debug, Default)]
pub struct Workspace {
    dims: Option<(Dims, usize)>,
    /// The actor's input `[rows, f]` (with the spread layer), hidden outputs and output `[rows, 2]`.
    x: Buf,
    h1: Buf,
    h2: Buf,
    a: Buf,
    /// A critic's input `[rows, f + 2]`, hidden outputs and output `[rows]`.
    cx: Buf,
    ch1: Buf,
    ch2: Buf,
    q: Buf,
    /// Gradients of hidden outputs, `[rows, h]`, of the spread output `[rows, 2K]`, of Q or of
    /// the action `[rows, 2]`.
    d1: Buf,
    d2: Buf,
    dsp: Buf,
    dout: Buf,
    /// The actor's output weights by column, and their gradient's, `[2, h]`.
    wt: Buf,
    gwt: Buf,
}

impl Workspace {
    /// Sizes the buffers for at least `rows` rows (a no-op when they already are).
    fn fit(&mut self, d: &Dims, rows: usize) {
        if matches!(self.dims, Some((dims, cap)) if dims == *d && cap >= rows) {
            return;
        }
        let (h, cf) = (d.h, d.f + 2);
        let sizes = [
            (&mut self.x, rows * d.f),
            (&mut self.h1, rows * h),
            (&mut self.h2, rows * h),
            (&mut self.a, rows * 2),
            (&mut self.cx, rows * cf),
            (&mut self.ch1, rows * h),
            (&mut self.ch2, rows * h),
            (&mut self.q, rows),
            (&mut self.d1, rows * h),
            (&mut self.d2, rows * h),
            (&mut self.dsp, rows * d.k2),
            (&mut self.dout, rows * 2),
            (&mut self.wt, 2 * h),
            (&mut self.gwt, 2 * h),
        ];
        for (buf, n) in sizes {
            buf.fit(n);
        }
        self.dims = Some((*d, rows));
    }
}

/// `v ← max(v + b, 0)` on the first `b.len()` columns of `rows` rows of stride `ld` (NaN stays
/// NaN, like libtorch's ReLU).
#[inline(always)]
fn bias_relu(out: &mut [f32], ld: usize, rows: usize, b: &[f32]) {
    for r in 0..rows {
        for (o, bb) in out[r * ld..r * ld + b.len()].iter_mut().zip(b) {
            let v = *o + bb;
            *o = if v < 0.0 { 0.0 } else { v };
        }
    }
}

/// ReLU backward in place (`g ← 0` where the ReLU's output is ≤ 0) on `sum.len()` columns of
/// `rows` rows, with the column sums of the result (the bias gradient) into `sum`.
#[inline(always)]
fn relu_backward_sum(
    (g, ldg): (&mut [f32], usize),
    (out, ldo): (&[f32], usize),
    rows: usize,
    sum: &mut [f32],
) {
    let n = sum.len();
    sum.fill(0.0);
    for r in 0..rows {
        let (g, o) = (&mut g[r * ldg..r * ldg + n], &out[r * ldo..r * ldo + n]);
        for ((g, o), s) in g.iter_mut().zip(o).zip(sum.iter_mut()) {
            *g = if *o <= 0.0 { 0.0 } else { *g };
            *s += *g;
        }
    }
}

/// ReLU backward in place on `n` columns of `rows` rows: `g ← 0` where the output is ≤ 0.
#[inline(always)]
fn relu_backward(
    (g, ldg): (&mut [f32], usize),
    (out, ldo): (&[f32], usize),
    rows: usize,
    n: usize,
) {
    for r in 0..rows {
        let (g, o) = (&mut g[r * ldg..r * ldg + n], &out[r * ldo..r * ldo + n]);
        for (g, o) in g.iter_mut().zip(o) {
            *g = if *o <= 0.0 { 0.0 } else { *g };
        }
    }
}

/// `Σ aᵢbᵢ` in a fixed order (sixteen interleaved partial sums), which vectorises.
#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    const L: usize = 16;
    let mut acc = [0.0f32; L];
    let (ac, bc) = (a.chunks_exact(L), b.chunks_exact(L));
    let (ar, br) = (ac.remainder(), bc.remainder());
    for (x, y) in ac.zip(bc) {
        for i in 0..L {
            acc[i] += x[i] * y[i];
        }
    }
    let mut s = acc.iter().sum::<f32>();
    for (x, y) in ar.iter().zip(br) {
        s += x * y;
    }
    s
}

/// `y ← y + αx`.
#[inline(always)]
fn axpy(y: &mut [f32], alpha: f32, x: &[f32]) {
    for (y, x) in y.iter_mut().zip(x) {
        *y += alpha * x;
    }
}

/// `out ← relu(x·w + b)` for `rows` rows, `x` of `k` columns, `out` of `b.len()` columns.
#[inline(always)]
fn dense_relu(rows: usize, (x, k): (Mat<'_>, usize), w: &[f32], b: &[f32], out: &mut [f32]) {
    let n = b.len();
    gemm(rows, n, k, 1.0, x, Mat::new(w, n), 0.0, out, n);
    bias_relu(out, n, rows, b);
}

/// `dx ← dout·wᵀ` for a layer `x·w`: `dout` `[rows, n]`, `w` `[k, n]` (its first `k` rows), `dx`
/// `[rows, k]`.
#[inline(always)]
fn input_grad(rows: usize, (dout, n): (&[f32], usize), (w, k): (&[f32], usize), dx: &mut [f32]) {
    gemm(
        rows,
        k,
        n,
        1.0,
        Mat::new(dout, n),
        Mat::new(w, n).t(),
        0.0,
        dx,
        k,
    );
}

/// `gw ← xᵀ·dout` for a layer `x·w`: `x` `[rows, k]`, `dout` `[rows, n]`, `gw` `[k, n]`.
#[inline(always)]
fn weight_grad(rows: usize, (x, k): (Mat<'_>, usize), (dout, n): (&[f32], usize), gw: &mut [f32]) {
    gemm(k, n, rows, 1.0, x.t(), Mat::new(dout, n), 0.0, gw, n);
}

/// The spread layer `relu(low·w + b)` into columns `[2K, 4K)` of `x` (row stride `ldx`).
#[inline(always)]
fn spread_forward(
    d: &Dims,
    (w, b): (&[f32], &[f32]),
    s: &[f32],
    rows: usize,
    x: &mut [f32],
    ldx: usize,
) {
    let low = Mat::new(&s[d.k2..], d.obs);
    gemm(
        rows,
        d.k2,
        d.lo,
        1.0,
        low,
        Mat::new(w, d.k2),
        0.0,
        &mut x[d.k2..],
        ldx,
    );
    bias_relu(&mut x[d.k2..], ldx, rows, b);
}

/// The spread layer's gradients from `d1`, the gradient of the first hidden layer's
/// pre-activation: back through the first layer's spread rows of `w1`, the ReLU (outputs in
/// columns `[2K, 4K)` of `x`) and into `(gw, gb)`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn spread_backward(
    d: &Dims,
    w1: &[f32],
    (x, ldx): (&[f32], usize),
    s: &[f32],
    rows: usize,
    d1: &[f32],
    dsp: &mut [f32],
    (gw, gb): (&mut [f32], &mut [f32]),
) {
    let (k2, h) = (d.k2, d.h);
    input_grad(rows, (d1, h), (&w1[k2 * h..], k2), dsp);
    relu_backward_sum((dsp, k2), (&x[k2..], ldx), rows, gb);
    let low = Mat::new(&s[k2..], d.obs);
    weight_grad(rows, (low, d.lo), (dsp, k2), gw);
}

/// π(s) for `rows` states into `ws.a` `[rows, 2]`, keeping the activations.
#[inline(always)]
fn actor_forward(d: &Dims, p: &Layers<&[f32]>, s: &[f32], rows: usize, ws: &mut Workspace) {
    let (k2, f, h) = (d.k2, d.f, d.h);
    let Workspace {
        x, h1, h2, a, wt, ..
    } = ws;
    let input = if let Some(spread) = p.spread {
        for r in 0..rows {
            x[r * f..r * f + k2].copy_from_slice(&s[r * d.obs..r * d.obs + k2]);
        }
        spread_forward(d, spread, s, rows, x, f);
        Mat::new(x, f)
    } else {
        Mat::new(s, d.obs)
    };
    dense_relu(rows, (input, f), p.w1, p.b1, h1);
    dense_relu(rows, (Mat::new(h1, h), h), p.w2, p.b2, h2);
    // The output layer's two columns as two dot products per row.
    for i in 0..h {
        wt[i] = p.w3[2 * i];
        wt[h + i] = p.w3[2 * i + 1];
    }
    for r in 0..rows {
        let row = &h2[r * h..(r + 1) * h];
        for j in 0..2 {
            a[2 * r + j] = (p.b3[j] + dot(row, &wt[j * h..(j + 1) * h])).tanh();
        }
    }
}

/// One critic's `Q(s, a)` for `rows` rows into `ws.q`, keeping the activations; the actions are
/// `a` `[rows, 2]` (`None`: `ws.a`).
#[inline(always)]
fn critic_forward(
    d: &Dims,
    p: &Layers<&[f32]>,
    s: &[f32],
    a: Option<&[f32]>,
    rows: usize,
    ws: &mut Workspace,
) {
    let (k2, f, h, cf) = (d.k2, d.f, d.h, d.f + 2);
    let Workspace {
        cx,
        ch1,
        ch2,
        q,
        a: own,
        ..
    } = ws;
    let a = a.unwrap_or(&own[..]);
    // [b, c, spread, a], or [s, a].
    let fixed = if p.spread.is_some() { k2 } else { f };
    for r in 0..rows {
        let row = &mut cx[r * cf..(r + 1) * cf];
        row[..fixed].copy_from_slice(&s[r * d.obs..r * d.obs + fixed]);
        row[f..].copy_from_slice(&a[2 * r..2 * r + 2]);
    }
    if let Some(spread) = p.spread {
        spread_forward(d, spread, s, rows, cx, cf);
    }
    dense_relu(rows, (Mat::new(cx, cf), cf), p.w1, p.b1, ch1);
    dense_relu(rows, (Mat::new(ch1, h), h), p.w2, p.b2, ch2);
    for r in 0..rows {
        q[r] = p.b3[0] + dot(&ch2[r * h..(r + 1) * h], p.w3);
    }
}

/// π(s) in `[-1, 1]²` for the states of `obs` (`rows` rows) into `out` `[rows, 2]`, from the
/// actor's flat parameters.
pub fn act(d: &Dims, actor: &[f32], obs: &[f32], ws: &mut Workspace, out: &mut [f32]) {
    kernels::simd(
        #[inline(always)]
        move || {
            let rows = out.len() / 2;
            ws.fit(d, rows);
            actor_forward(d, &actor_layers(d, actor), obs, rows, ws);
            out.copy_from_slice(&ws.a[..2 * rows]);
        },
    )
}

/// The target policy's smoothed action `clip(π'(s') + clip(ε, ±c), ±1)` for the rows of
/// `next_obs` into `a2` `[rows, 2]`, from the target actor's flat parameters; `noise` is `ε`
/// `[rows, 2]`, already scaled.
pub fn target_actions(
    d: &Dims,
    rule: TargetRule,
    actor: &[f32],
    (next_obs, noise): (&[f32], &[f32]),
    ws: &mut Workspace,
    a2: &mut [f32],
) {
    kernels::simd(
        #[inline(always)]
        move || {
            let rows = a2.len() / 2;
            ws.fit(d, rows);
            actor_forward(d, &actor_layers(d, actor), next_obs, rows, ws);
            let c = rule.noise_clip;
            for ((out, a), e) in a2.iter_mut().zip(ws.a.iter()).zip(&noise[..2 * rows]) {
                *out = (*a + e.clamp(-c, c)).clamp(-1.0, 1.0);
            }
        },
    )
}

/// One target critic's `Q'(s', a')` for the rows of `next_obs` and `a2` into `q` `[rows]`.
pub fn target_q(
    d: &Dims,
    critic: &Layers<&[f32]>,
    (next_obs, a2): (&[f32], &[f32]),
    ws: &mut Workspace,
    q: &mut [f32],
) {
    kernels::simd(
        #[inline(always)]
        move || {
            let rows = q.len();
            ws.fit(d, rows);
            critic_forward(d, critic, next_obs, Some(a2), rows, ws);
            q.copy_from_slice(&ws.q[..rows]);
        },
    )
}

/// The TD target `y = r + (1 − d)·γ·min(Q1', Q2')` into `y`, where `d` is *terminated* (trick 4)
/// or *terminated or truncated*; the minimum is NaN where either Q is.
pub fn td_target(
    rule: TargetRule,
    (rew, terminated, truncated): (&[f32], &[f32], &[f32]),
    (q1, q2): (&[f32], &[f32]),
    y: &mut [f32],
) {
    kernels::simd(
        #[inline(always)]
        move || {
            for (r, y) in y.iter_mut().enumerate() {
                let done = if rule.done_or_terminated {
                    terminated[r]
                } else {
                    (terminated[r] + truncated[r]).min(1.0)
                };
                let (a, b) = (q1[r], q2[r]);
                let q = if a.is_nan() || b < a { b } else { a };
                *y = rew[r] + (1.0 - done) * q * rule.gamma;
            }
        },
    )
}

/// The whole TD target `y = r + (1 − d)·γ·min(Q1', Q2')(s', clip(π'(s') + clip(ε, ±c), ±1))`
/// for `rows` transitions into `y`, from the target networks' flat parameters, on one thread.
#[allow(clippy::too_many_arguments)]
pub fn target(
    d: &Dims,
    rule: TargetRule,
    (actor, critics): (&[f32], &[f32]),
    next_obs: &[f32],
    noise: &[f32],
    flags: (&[f32], &[f32], &[f32]),
    ws: &mut Workspace,
    y: &mut [f32],
) {
    kernels::simd(
        #[inline(always)]
        move || {
            let rows = y.len();
            let mut a2 = vec![0.0f32; 2 * rows];
            target_actions(d, rule, actor, (next_obs, noise), ws, &mut a2);
            let mut q = [vec![0.0f32; rows], vec![0.0f32; rows]];
            for (p, q) in critic_layers(d, critics).iter().zip(&mut q) {
                target_q(d, p, (next_obs, &a2), ws, q);
            }
            td_target(rule, flags, (&q[0], &q[1]), y);
        },
    )
}

/// What [`critic_loss_and_gradient`] calls with each parameter's index, values and final
/// gradient.
pub type ParamStep<'a> = dyn FnMut(usize, &mut [f32], &[f32]) + 'a;

/// One critic's loss `mean((Q − y)²)` over a minibatch of `batch` rows, the part of it from the
/// rows of `obs` returned and its gradient written into `g` (that critic's part of the flat
/// gradient), for states (in `obs`), actions `act` `[rows, 2]` and targets `y` `[rows]`.
///
/// `step(i, p, g)` is called once for each parameter (`i` its place in [`Layers::parts`] order)
/// as soon as its gradient is final and the pass no longer needs its value: the optimiser can
/// update it there, while the gradient and the weights are still in cache.
pub fn critic_loss_and_gradient(
    d: &Dims,
    (mut p, mut g): (Layers<&mut [f32]>, Layers<&mut [f32]>),
    (obs, act, y): (&[f32], &[f32], &[f32]),
    batch: usize,
    ws: &mut Workspace,
    step: &mut ParamStep<'_>,
) -> f64 {
    kernels::simd(
        #[inline(always)]
        move || {
            let (rows, h, cf) = (y.len(), d.h, d.f + 2);
            ws.fit(d, rows);
            let scale = (2.0 / batch as f64) as f32;
            let mut loss = 0.0f64;
            critic_forward(d, &p.as_ref(), obs, Some(act), rows, ws);
            let Workspace {
                cx,
                ch1,
                ch2,
                q,
                d1,
                d2,
                dsp,
                dout: dq,
                ..
            } = ws;
            for r in 0..rows {
                let diff = q[r] - y[r];
                loss += f64::from(diff) * f64::from(diff);
                dq[r] = diff * scale;
            }
            // Where w1 … b3 are in `parts` order.
            let at = if d.spread { 2 } else { 0 };
            // The output layer: d w = ch2ᵀ·dq, d b = Σ dq, d ch2 = dq·wᵀ (an outer product).
            g.b3[0] = dq[..rows].iter().sum();
            g.w3.fill(0.0);
            for r in 0..rows {
                axpy(g.w3, dq[r], &ch2[r * h..(r + 1) * h]);
            }
            for r in 0..rows {
                let s = dq[r];
                for (o, w) in d2[r * h..(r + 1) * h].iter_mut().zip(p.w3.iter()) {
                    *o = s * w;
                }
            }
            step(at + 4, p.w3, g.w3);
            step(at + 5, p.b3, g.b3);
            relu_backward_sum((d2, h), (ch2, h), rows, g.b2);
            input_grad(rows, (d2, h), (p.w2, h), d1);
            weight_grad(rows, (Mat::new(ch1, h), h), (d2, h), g.w2);
            step(at + 2, p.w2, g.w2);
            step(at + 3, p.b2, g.b2);
            relu_backward_sum((d1, h), (ch1, h), rows, g.b1);
            weight_grad(rows, (Mat::new(cx, cf), cf), (d1, h), g.w1);
            if let Some((gw, gb)) = g.spread.as_mut() {
                spread_backward(d, p.w1, (&cx[..], cf), obs, rows, d1, dsp, (gw, gb));
            }
            step(at, p.w1, g.w1);
            step(at + 1, p.b1, g.b1);
            if let (Some((pw, pb)), Some((gw, gb))) = (p.spread.as_mut(), g.spread.as_ref()) {
                step(0, pw, gw);
                step(1, pb, gb);
            }
            loss / batch as f64
        },
    )
}

/// The actor loss `−mean Q1(s, π(s))` over a minibatch of `batch` rows, this shard's part of it
/// returned and its gradient written into `grad` (the actor's flat gradient), for the states in
/// `obs` (`rows` rows). Q1's weights are constants here: the backward pass carries through Q1
/// only the gradient of the action, which enters Q1's first layer through its own two rows.
pub fn actor_loss_and_gradient(
    d: &Dims,
    (actor, critics): (&[f32], &[f32]),
    obs: &[f32],
    batch: usize,
    grad: &mut [f32],
    ws: &mut Workspace,
) -> f64 {
    kernels::simd(
        #[inline(always)]
        move || {
            let (f, h) = (d.f, d.h);
            let rows = obs.len() / d.obs;
            ws.fit(d, rows);
            let (p, [q1, _]) = (actor_layers(d, actor), critic_layers(d, critics));
            let g = actor_layers(d, grad);
            actor_forward(d, &p, obs, rows, ws);
            critic_forward(d, &q1, obs, None, rows, ws);
            let Workspace {
                x,
                h1,
                h2,
                a,
                ch1,
                ch2,
                q,
                d1,
                d2,
                dsp,
                dout: da,
                wt,
                gwt,
                ..
            } = ws;
            let scale = -1.0 / batch as f64;
            let loss = q[..rows].iter().map(|&v| f64::from(v)).sum::<f64>() * scale;
            // Back through Q1 to the action: d loss / d Q1 is the same on every row.
            let scale = scale as f32;
            for r in 0..rows {
                for (o, w) in d2[r * h..(r + 1) * h].iter_mut().zip(q1.w3.iter()) {
                    *o = w * scale;
                }
            }
            relu_backward((d2, h), (ch2, h), rows, h);
            input_grad(rows, (d2, h), (q1.w2, h), d1);
            relu_backward((d1, h), (ch1, h), rows, h);
            for r in 0..rows {
                for j in 0..2 {
                    let w = &q1.w1[(f + j) * h..(f + j + 1) * h];
                    let out = a[2 * r + j];
                    da[2 * r + j] = dot(&d1[r * h..(r + 1) * h], w) * (1.0 - out * out);
                }
            }
            // π's output layer: d w by column, then interleaved as stored (`[h, 2]`).
            gwt.fill(0.0);
            for r in 0..rows {
                let row = &h2[r * h..(r + 1) * h];
                let (g0, g1) = gwt.split_at_mut(h);
                axpy(g0, da[2 * r], row);
                axpy(g1, da[2 * r + 1], row);
            }
            for i in 0..h {
                g.w3[2 * i] = gwt[i];
                g.w3[2 * i + 1] = gwt[h + i];
            }
            for j in 0..2 {
                g.b3[j] = (0..rows).map(|r| da[2 * r + j]).sum();
            }
            for r in 0..rows {
                let (a0, a1) = (da[2 * r], da[2 * r + 1]);
                for ((o, w0), w1) in d2[r * h..(r + 1) * h]
                    .iter_mut()
                    .zip(&wt[..h])
                    .zip(&wt[h..])
                {
                    *o = a0 * w0 + a1 * w1;
                }
            }
            relu_backward_sum((d2, h), (h2, h), rows, g.b2);
            weight_grad(rows, (Mat::new(h1, h), h), (d2, h), g.w2);
            input_grad(rows, (d2, h), (p.w2, h), d1);
            relu_backward_sum((d1, h), (h1, h), rows, g.b1);
            let input = if d.spread { (&x[..], f) } else { (obs, d.obs) };
            weight_grad(rows, (Mat::new(input.0, input.1), f), (d1, h), g.w1);
            if let Some(spread) = g.spread {
                spread_backward(d, p.w1, (&x[..], f), obs, rows, d1, dsp, spread);
            }
            loss
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::with_memory;
    use crate::nets::{Actor, ParamSet, TwinCritic, to_vec};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use tch::{Kind, Tensor};

    /// Hidden units that are not a multiple of the dot products' sixteen lanes.
    const HIDDEN: i64 = 20;

    fn layouts() -> Vec<InputLayout> {
        let mut v = Vec::new();
        for dimension_spread in [true, false] {
            for information_enhancement in [true, false] {
                v.push(InputLayout {
                    k: 4,
                    information_enhancement,
                    dimension_spread,
                });
            }
        }
        v
    }

    /// A deterministic `[rows, cols]` tensor in `[-0.5, 0.5]`.
    fn wave(rows: i64, cols: i64, f: f32) -> Tensor {
        let v: Vec<f32> = (0..rows * cols)
            .map(|i| 0.5 * (i as f32 * f + 0.3).sin())
            .collect();
        Tensor::from_slice(&v).view([rows, cols])
    }

    struct Case {
        layout: InputLayout,
        dims: Dims,
        actor: Actor,
        critic: TwinCritic,
        obs: Tensor,
        act: Tensor,
        y: Tensor,
    }

    fn case(layout: InputLayout, rows: i64, seed: u64) -> Case {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let obs_dim = 2 * layout.k as i64 + 3;
        Case {
            layout,
            dims: Dims::new(&layout, HIDDEN as usize, obs_dim as usize),
            actor: Actor::new(layout, HIDDEN, &mut rng),
            critic: TwinCritic::new(layout, HIDDEN, &mut rng),
            obs: wave(rows, obs_dim, 0.37),
            act: wave(rows, 2, 1.3),
            y: wave(rows, 1, 0.9) + 0.5,
        }
    }

    impl Case {
        fn state(&self) -> Tensor {
            self.obs.narrow(1, 0, self.layout.state_dim() as i64)
        }

        fn rows(&self, lo: i64, n: i64) -> Self {
            let r = |t: &Tensor| t.narrow(0, lo, n).contiguous();
            Case {
                layout: self.layout,
                dims: self.dims,
                actor: self.actor.deep_clone(),
                critic: self.critic.deep_clone(),
                obs: r(&self.obs),
                act: r(&self.act),
                y: r(&self.y),
            }
        }

        /// The critics' pass, with a step that leaves the parameters as they are.
        fn critic_pass(&self, batch: usize) -> (f64, Tensor) {
            let grad = self.critic.params.flat().zeros_like();
            let before = to_vec(self.critic.params.flat());
            let reads = [&self.obs, &self.act, &self.y];
            let loss = with_memory(&reads, &[self.critic.params.flat(), &grad], |r, w| {
                let ws = &mut Workspace::default();
                let d = &self.dims;
                let mut w = w.into_iter();
                let ps = critic_layers(d, w.next().expect("params"));
                let gs = critic_layers(d, w.next().expect("grad"));
                let mut seen = Vec::new();
                let loss = ps
                    .into_iter()
                    .zip(gs)
                    .map(|pg| {
                        let mut step = |i: usize, p: &mut [f32], g: &[f32]| {
                            assert_eq!(p.len(), g.len());
                            seen.push(i);
                        };
                        critic_loss_and_gradient(d, pg, (r[0], r[1], r[2]), batch, ws, &mut step)
                    })
                    .sum();
                // Every parameter of each critic is offered to the optimiser once.
                seen.sort_unstable();
                let n = d.sizes(true).len();
                assert_eq!(seen, (0..n).flat_map(|i| [i, i]).collect::<Vec<_>>());
                loss
            });
            assert_eq!(to_vec(self.critic.params.flat()), before);
            (loss, grad)
        }

        fn actor_pass(&self, batch: usize) -> (f64, Tensor) {
            let grad = self.actor.params.flat().zeros_like();
            let reads = [
                self.actor.params.flat(),
                self.critic.params.flat(),
                &self.obs,
            ];
            let loss = with_memory(&reads, &[&grad], |r, mut g| {
                let ws = &mut Workspace::default();
                actor_loss_and_gradient(&self.dims, (r[0], r[1]), r[2], batch, g[0], ws)
            });
            (loss, grad)
        }
    }

    /// `|got − want| ≤ 1e-5 · max |want|`.
    fn assert_close(got: &Tensor, want: &Tensor) {
        let err = (got - want).abs().max().double_value(&[]);
        let scale = want.abs().max().double_value(&[]);
        assert!(err <= 1e-5 * scale, "{err} vs {scale}");
    }

    /// The pass's loss and gradient against the taped loss and its autograd gradient.
    fn assert_matches_autograd((loss, grad): (f64, &Tensor), taped: &Tensor, params: &ParamSet) {
        let want = taped.double_value(&[]);
        assert!(
            (loss - want).abs() < 1e-6 * want.abs().max(1.0),
            "{loss} vs {want}"
        );
        assert_close(grad, &params.gradient(taped));
    }

    #[test]
    fn the_critic_pass_equals_autograd() {
        for layout in layouts() {
            let c = case(layout, 6, 3);
            let (loss, grad) = c.critic_pass(6);
            let taped = (c.critic.forward(&c.state(), &c.act) - c.y.unsqueeze(0))
                .square()
                .mean(Kind::Float)
                * 2.0;
            assert_matches_autograd((loss, &grad), &taped, &c.critic.params);
        }
    }

    #[test]
    fn the_actor_pass_equals_autograd_through_q1_only() {
        for layout in layouts() {
            let c = case(layout, 6, 4);
            let (loss, grad) = c.actor_pass(6);
            let s = c.state();
            let taped = -c
                .critic
                .forward(&s, &c.actor.forward(&s))
                .get(0)
                .mean(Kind::Float);
            assert_matches_autograd((loss, &grad), &taped, &c.actor.params);
        }
    }

    #[test]
    fn acting_equals_the_actors_forward_pass() {
        for layout in layouts() {
            let c = case(layout, 5, 7);
            let mut out = vec![0.0f32; 10];
            with_memory(&[c.actor.params.flat(), &c.obs], &[], |r, _| {
                act(&c.dims, r[0], r[1], &mut Workspace::default(), &mut out);
            });
            let want = c.actor.forward(&c.state());
            assert_close(&Tensor::from_slice(&out).view([5, 2]), &want);
        }
    }

    #[test]
    fn shard_parts_add_up_to_the_minibatch() {
        let c = case(layouts()[0], 7, 5);
        let parts = [c.rows(0, 3), c.rows(3, 4)];
        type Pass = fn(&Case, usize) -> (f64, Tensor);
        for pass in [Case::critic_pass as Pass, Case::actor_pass] {
            let (loss, grad) = pass(&c, 7);
            let (l0, g0) = pass(&parts[0], 7);
            let (l1, g1) = pass(&parts[1], 7);
            assert!((l0 + l1 - loss).abs() < 1e-6, "{l0} + {l1} vs {loss}");
            assert_close(&(g0 + g1), &grad);
        }
    }

    #[test]
    fn the_target_equals_its_formula_on_the_networks() {
        for layout in layouts() {
            for done_or_terminated in [true, false] {
                let c = case(layout, 6, 6);
                let rule = TargetRule {
                    gamma: 0.9,
                    noise_clip: 0.1,
                    done_or_terminated,
                };
                let noise = wave(6, 2, 2.1) * 0.6;
                let term = Tensor::from_slice(&[0.0f32, 1.0, 0.0, 0.0, 1.0, 0.0]).view([6, 1]);
                let trunc = Tensor::from_slice(&[0.0f32, 0.0, 1.0, 0.0, 1.0, 0.0]).view([6, 1]);
                let rew = wave(6, 1, 0.7);
                let mut y = vec![0.0f32; 6];
                let reads = [
                    c.actor.params.flat(),
                    c.critic.params.flat(),
                    &c.obs,
                    &noise,
                    &rew,
                    &term,
                    &trunc,
                ];
                with_memory(&reads, &[], |r, _| {
                    let ws = &mut Workspace::default();
                    target(
                        &c.dims,
                        rule,
                        (r[0], r[1]),
                        r[2],
                        r[3],
                        (r[4], r[5], r[6]),
                        ws,
                        &mut y,
                    );
                });
                let s = c.state();
                let a = (c.actor.forward(&s) + noise.clamp(-0.1, 0.1)).clamp(-1.0, 1.0);
                let q = c.critic.forward(&s, &a).amin(0, false);
                let done = if done_or_terminated {
                    term.shallow_clone()
                } else {
                    (&term + &trunc).clamp_max(1.0)
                };
                let want = &rew + (1.0 - done) * q * 0.9;
                assert_close(&Tensor::from_slice(&y).view([6, 1]), &want);
                // Terminated rows, and truncated ones without trick 4, bootstrap nothing.
                let rew = to_vec(&rew);
                assert_eq!((y[1], y[4]), (rew[1], rew[4]));
                assert_eq!(y[2] == rew[2], !done_or_terminated);
            }
        }
    }

    /// Every vector extension the CPU has computes the same bits in every pass.
    #[test]
    fn every_vector_extension_computes_the_same_bits() {
        use crate::kernels::{Simd, limit_simd};
        for layout in layouts() {
            // 21 rows: full vectors and a remainder in both directions.
            let c = case(layout, 21, 8);
            let run = |s: Simd| {
                let prev = limit_simd(s);
                let (cl, cg) = c.critic_pass(21);
                let (al, ag) = c.actor_pass(21);
                let mut out = vec![0.0f32; 42];
                let mut y = vec![0.0f32; 21];
                let rule = TargetRule {
                    gamma: 0.9,
                    noise_clip: 0.1,
                    done_or_terminated: true,
                };
                let noise = wave(21, 2, 2.1) * 0.6;
                let flags = wave(21, 1, 0.2).gt(0.0).to_kind(Kind::Float);
                let reads = [
                    c.actor.params.flat(),
                    c.critic.params.flat(),
                    &c.obs,
                    &noise,
                ];
                with_memory(&[&reads[..], &[&c.y, &flags]].concat(), &[], |r, _| {
                    let ws = &mut Workspace::default();
                    act(&c.dims, r[0], r[2], ws, &mut out);
                    let input = (r[4], r[5], r[5]);
                    target(&c.dims, rule, (r[0], r[1]), r[2], r[3], input, ws, &mut y);
                });
                limit_simd(prev);
                (cl, to_vec(&cg), al, to_vec(&ag), out, y)
            };
            let base = run(Simd::Baseline);
            assert!(base.1.iter().any(|g| *g != 0.0) && base.3.iter().any(|g| *g != 0.0));
            for s in [Simd::Avx2, Simd::Avx512] {
                let got = run(s);
                assert!(got == base, "{s:?} differs from the baseline ({layout:?})");
            }
        }
    }

    #[test]
    fn buffers_start_on_a_cache_line_whatever_their_size() {
        let mut b = Buf::default();
        for n in [0, 1, 7, 100, 51_200] {
            b.fit(n);
            assert_eq!(b.len(), n);
            assert_eq!(b.as_ptr() as usize % 64, 0, "{n}");
            assert!(b.iter().all(|v| *v == 0.0));
        }
    }

    #[test]
    fn dot_products_sum_in_a_fixed_order_over_any_length() {
        for n in [0, 1, 15, 16, 17, 40] {
            let a: Vec<f32> = (0..n).map(|i| (i as f32 * 0.3).sin()).collect();
            let b: Vec<f32> = (0..n).map(|i| (i as f32 * 0.7).cos()).collect();
            let want: f64 = a
                .iter()
                .zip(&b)
                .map(|(x, y)| f64::from(*x) * f64::from(*y))
                .sum();
            assert!((f64::from(dot(&a, &b)) - want).abs() < 1e-5, "{n}");
        }
    }
}
