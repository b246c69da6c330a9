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
//! The networks are built from their list of layers ([`Dims::hidden`]): the optional spread
//! layer, any number of hidden layers of any widths, then the output layer. Every pass walks that
//! list; nothing in them assumes a depth.
//!
//! Inputs are row-major: states are the first 2K + lo columns of the observations (row stride
//! [`Dims::obs`]), actions are `[rows, na]` (`na = 2` in the paper's model). An actor shared by
//! a fleet's UAVs ([`Dims::views`]) outputs one UAV's `pa` components from that UAV's own view;
//! the target policy then acts on every UAV's view of `s'`, and the actor's loss takes the other
//! UAVs' actions as the minibatch holds them (MADDPG's rule). Each pass works on a
//! shard of `rows` rows of a minibatch of `batch` rows; losses and gradients are the shard's part
//! of the minibatch's (so the shards' parts add up to them).
//!
//! [`Actor::forward`]: crate::nets::Actor::forward
//! [`TwinCritic::forward`]: crate::nets::TwinCritic::forward

use crate::aligned::Aligned;
use crate::bf16;
use crate::blas::{Mat, gemm, gemm_bf16};
use crate::kernels;
use crate::nets::{InputLayout, Shape, own_views};
use std::borrow::Cow;

/// The networks' shapes, as the passes need them.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Dims {
    /// 2K: the width of `[b, c]` and of the spread layer.
    pub k2: usize,
    /// Width of the low-dimensional part.
    pub lo: usize,
    /// Input width of the actor's first layer (the critics' is `f + na`).
    pub f: usize,
    /// Action components the critics see (the joint action): 2 in the paper's model.
    pub na: usize,
    /// The actor's outputs: `na`, or one UAV's components when the actor is shared.
    pub pa: usize,
    /// With an actor shared by the fleet's UAVs, the shape whose own views it acts on
    /// ([`crate::nets::own_views`]); `None` for the joint actor.
    pub views: Option<Shape>,
    /// Units of each hidden layer, first to last (at least one layer).
    pub hidden: Vec<usize>,
    /// Trick 3: the low part passes the spread layer.
    pub spread: bool,
    /// Row stride of the observations.
    pub obs: usize,
}

impl Dims {
    /// The shapes for `layout`, the hidden layers `hidden` and observations of `obs` values per
    /// row.
    pub fn new(layout: &InputLayout, hidden: &[usize], obs: usize) -> Self {
        assert!(
            obs >= layout.state_dim(),
            "observations of {obs} values cannot hold a state of {}",
            layout.state_dim()
        );
        assert!(
            !hidden.is_empty() && hidden.iter().all(|&h| h > 0),
            "hidden layers {hidden:?}: at least one, none empty"
        );
        Self {
            k2: 2 * layout.k,
            lo: layout.low_dim(),
            f: layout.feature_dim(),
            na: layout.action_dim(),
            pa: layout.actor_outputs(),
            views: layout.shared_actor.then(|| layout.shape()),
            hidden: hidden.to_vec(),
            spread: layout.dimension_spread,
            obs,
        }
    }

    /// The rows the actor acts on for the `rows` observations of `obs`: the observations, or
    /// with a shared actor every UAV's own view of each (`rows · M` rows, UAV m's view of row l
    /// at `l·M + m`, so that the actor's outputs are the joint actions row by row).
    pub fn actor_rows<'a>(&self, obs: &'a [f32], rows: usize) -> Cow<'a, [f32]> {
        match self.views {
            None => Cow::Borrowed(obs),
            Some(shape) => {
                assert_eq!(self.obs, shape.obs_dim(), "views of whole observations");
                Cow::Owned(own_views(shape, &obs[..rows * self.obs], rows))
            }
        }
    }

    /// Width of the last hidden layer (the output layer's input).
    fn last(&self) -> usize {
        self.hidden[self.hidden.len() - 1]
    }

    /// Width of the widest hidden layer.
    fn widest(&self) -> usize {
        self.hidden.iter().copied().max().unwrap_or(0)
    }

    /// Sizes of one network's parameters in storage order (one critic's for `critic`).
    fn sizes(&self, critic: bool) -> Vec<usize> {
        let mut v = Vec::new();
        if self.spread {
            v.extend([self.lo * self.k2, self.k2]);
        }
        let (input, out) = if critic {
            (self.f + self.na, 1)
        } else {
            (self.f, self.pa)
        };
        let mut widths = vec![input];
        widths.extend(&self.hidden);
        widths.push(out);
        for w in widths.windows(2) {
            v.extend([w[0] * w[1], w[1]]);
        }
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

/// One network's parameters (or gradients, or optimiser moments), as slices in storage order:
/// the spread layer's weight and bias, then each dense layer's, the output layer last.
#[derive(Debug)]
pub struct Layers<T> {
    spread: Option<(T, T)>,
    /// `(w, b)` of each hidden layer, first to last, then of the output layer.
    dense: Vec<(T, T)>,
}

impl<T> Layers<&mut [T]> {
    /// A shorter-lived handle on the same slices.
    pub fn reborrow(&mut self) -> Layers<&mut [T]> {
        Layers {
            spread: self.spread.as_mut().map(|(w, b)| (&mut **w, &mut **b)),
            dense: self
                .dense
                .iter_mut()
                .map(|(w, b)| (&mut **w, &mut **b))
                .collect(),
        }
    }

    /// A shared view.
    pub fn as_ref(&self) -> Layers<&[T]> {
        Layers {
            spread: self.spread.as_ref().map(|(w, b)| (&**w, &**b)),
            dense: self.dense.iter().map(|(w, b)| (&**w, &**b)).collect(),
        }
    }
}

impl<T> Layers<T> {
    /// The slices in storage order.
    pub fn parts(self) -> Vec<T> {
        let mut v = Vec::with_capacity(2 * self.dense.len() + 2);
        for (w, b) in self.spread.into_iter().chain(self.dense) {
            v.extend([w, b]);
        }
        v
    }

    /// Place of the weight of dense layer `i` (the output layer: the last) in [`parts`] order.
    ///
    /// [`parts`]: Self::parts
    fn at(&self, i: usize) -> usize {
        2 * i + if self.spread.is_some() { 2 } else { 0 }
    }

    fn new(parts: Vec<T>, spread: bool) -> Self {
        assert!(
            parts.len().is_multiple_of(2) && parts.len() >= 4,
            "a weight and a bias per layer"
        );
        let mut it = parts.into_iter();
        let mut pairs = Vec::new();
        while let (Some(w), Some(b)) = (it.next(), it.next()) {
            pairs.push((w, b));
        }
        let mut pairs = pairs.into_iter();
        let spread = if spread { pairs.next() } else { None };
        Self {
            spread,
            dense: pairs.collect(),
        }
    }
}

/// A slice that splits into two of its kind: `&[T]` and `&mut [T]`, so that one function cuts
/// flat storage (parameters or their bf16 copies) into parameters for reading and for writing.
pub trait Split: Sized {
    /// Its number of values.
    fn count(&self) -> usize;
    /// The first `n` elements and the rest.
    fn split(self, n: usize) -> (Self, Self);
}

impl<T> Split for &[T] {
    fn count(&self) -> usize {
        self.len()
    }
    fn split(self, n: usize) -> (Self, Self) {
        self.split_at(n)
    }
}

impl<T> Split for &mut [T] {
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

/// The actor's parameters (or gradient, or their bf16 copy) in its flat storage.
fn actor_layers<T: Split>(d: &Dims, flat: T) -> Layers<T> {
    Layers::new(cut(flat, &d.sizes(false), 1), d.spread)
}

/// Both critics' parameters (or gradients, or moments, or bf16 copies) in their flat storage,
/// where each parameter holds Q1's block, then Q2's.
pub fn critic_layers<T: Split>(d: &Dims, flat: T) -> [Layers<T>; 2] {
    let (mut q1, mut q2) = (Vec::new(), Vec::new());
    let mut parts = cut(flat, &d.sizes(true), 2).into_iter();
    while let (Some(a), Some(b)) = (parts.next(), parts.next()) {
        q1.push(a);
        q2.push(b);
    }
    [Layers::new(q1, d.spread), Layers::new(q2, d.spread)]
}

/// Q1's and Q2's parts of both critics' flat bf16 copy, when there is one (else none for either).
pub fn critic_halves<'a>(
    d: &Dims,
    flat: Option<&'a mut [u16]>,
) -> [Option<Layers<&'a mut [u16]>>; 2] {
    match flat.map(|h| critic_layers(d, h)) {
        Some([a, b]) => [Some(a), Some(b)],
        None => [None, None],
    }
}

/// One parameter as a pass reads it: its `f32` values and, when the products run in bf16, its
/// bf16 copy (refreshed by the optimiser after each step, see [`crate::td3`]).
#[derive(Clone, Copy, Debug)]
pub struct Param<'a> {
    /// The values.
    pub f: &'a [f32],
    /// Their bf16 bit patterns, for bf16 products.
    pub h: Option<&'a [u16]>,
}

impl<'a> Param<'a> {
    /// The parameter as a product's operand of row stride `ld`, in the pass's precision.
    fn op(self, ld: usize) -> Op<'a> {
        match self.h {
            Some(h) => Op::Bf16(Mat::new(h, ld)),
            None => Op::F32(Mat::new(self.f, ld)),
        }
    }

    /// From element `n` on.
    fn skip(self, n: usize) -> Self {
        Self {
            f: &self.f[n..],
            h: self.h.map(|h| &h[n..]),
        }
    }
}

/// A network's parameters as a pass reads them.
pub type Net<'a> = Layers<Param<'a>>;

impl<'a> Net<'a> {
    /// The hidden layers' `(w, b)`, first to last.
    fn hidden(&self) -> &[(Param<'a>, Param<'a>)] {
        &self.dense[..self.dense.len() - 1]
    }

    /// The output layer's `(w, b)`.
    fn output(&self) -> (Param<'a>, Param<'a>) {
        self.dense[self.dense.len() - 1]
    }

    /// Whether the products run in bf16.
    fn half(&self) -> bool {
        self.dense[0].0.h.is_some()
    }
}

/// A network's (or both critics') flat parameters and, for bf16 products, their flat bf16 copy.
#[derive(Clone, Copy, Debug)]
pub struct Flat<'a> {
    /// The values, in storage order.
    pub f: &'a [f32],
    /// Their bf16 copy in the same order: the products run in bf16 when it is there.
    pub h: Option<&'a [u16]>,
}

impl<'a> Flat<'a> {
    /// `f32` parameters only (products in `f32`).
    pub fn f32(f: &'a [f32]) -> Self {
        Self { f, h: None }
    }
}

/// The parameters of `f` with their bf16 copies `h` beside them.
fn net<'a>(f: Layers<&'a [f32]>, h: Option<Layers<&'a [u16]>>, spread: bool) -> Net<'a> {
    let fs = f.parts();
    let hs: Vec<Option<&[u16]>> = match h {
        Some(h) => h.parts().into_iter().map(Some).collect(),
        None => vec![None; fs.len()],
    };
    let parts = fs
        .into_iter()
        .zip(hs)
        .map(|(f, h)| Param { f, h })
        .collect();
    Layers::new(parts, spread)
}

/// The actor of flat parameters `p`.
fn actor_net<'a>(d: &Dims, p: Flat<'a>) -> Net<'a> {
    net(
        actor_layers(d, p.f),
        p.h.map(|h| actor_layers(d, h)),
        d.spread,
    )
}

/// Q1 and Q2 of both critics' flat parameters `p`.
pub fn critic_nets<'a>(d: &Dims, p: Flat<'a>) -> [Net<'a>; 2] {
    let [f1, f2] = critic_layers(d, p.f);
    let (h1, h2) = match p.h.map(|h| critic_layers(d, h)) {
        Some([h1, h2]) => (Some(h1), Some(h2)),
        None => (None, None),
    };
    [net(f1, h1, d.spread), net(f2, h2, d.spread)]
}

/// One network's activations in a [`Workspace`]: its input, each hidden layer's output, and the
/// bf16 copies of those that enter a product (the input and every hidden output but the last;
/// empty with `f32` products).
#[derive(Debug, Default)]
struct Acts {
    /// The input: `[rows, f]` for the actor (with the spread layer), `[rows, f + na]` for a critic.
    x: Aligned,
    /// Each hidden layer's output `[rows, hidden[i]]`.
    h: Vec<Aligned>,
    x_h: Aligned<u16>,
    h_h: Vec<Aligned<u16>>,
}

impl Acts {
    fn fit(&mut self, d: &Dims, rows: usize, input: usize, half: bool) {
        let n = d.hidden.len();
        self.h.resize_with(n, Aligned::default);
        self.h_h.resize_with(n, Aligned::default);
        self.x.fit(rows * input);
        let r = if half { rows } else { 0 };
        self.x_h.fit(r * input);
        for (i, &w) in d.hidden.iter().enumerate() {
            self.h[i].fit(rows * w);
            self.h_h[i].fit(if i + 1 < n { r * w } else { 0 });
        }
    }
}

/// One update thread's buffers, sized for a shard's rows and reused from update to update.
#[derive(Debug, Default)]
pub struct Workspace {
    /// The shapes, rows and precision (bf16: true) the buffers are sized for.
    dims: Option<(Dims, usize, bool)>,
    /// The actor's activations, and its output `[rows, na]`.
    actor: Acts,
    a: Aligned,
    /// A critic's activations, and its output `[rows]`.
    critic: Acts,
    q: Aligned,
    /// Gradients of hidden outputs, `[rows, hidden[i]]`: layer `i`'s in `dh[i % 2]`, so that a
    /// layer's and the one below it never share a buffer. Then those of the spread output
    /// `[rows, 2K]` and of Q or of the action `[rows, na]`.
    dh: [Aligned; 2],
    dsp: Aligned,
    dout: Aligned,
    /// With a shared actor, the joint action the actor's loss gives Q1 `[rows, na]`: π(s) for
    /// the first UAV, the minibatch's actions for the others (empty otherwise).
    joint: Aligned,
    /// The actor's output weights by column, and their gradient's, `[na, last hidden]`.
    wt: Aligned,
    gwt: Aligned,
    /// With bf16 products, the bf16 copies of the low part of the state `[rows, lo]` and of the
    /// gradients above (empty with `f32` products). Each is written once, by the pass that makes
    /// the `f32` values, and read by every product that takes them.
    low_h: Aligned<u16>,
    dh_h: [Aligned<u16>; 2],
    dsp_h: Aligned<u16>,
}

impl Workspace {
    /// Sizes the buffers for at least `rows` rows, with the bf16 copies when `half` (a no-op
    /// when they already are).
    fn fit(&mut self, d: &Dims, rows: usize, half: bool) {
        if matches!(&self.dims, Some((dims, cap, h)) if dims == d && *cap >= rows && *h == half) {
            return;
        }
        let (wide, na) = (d.widest(), d.na);
        self.actor.fit(d, rows, d.f, half);
        self.critic.fit(d, rows, d.f + na, half);
        let sizes = [
            (&mut self.a, rows * na),
            (&mut self.q, rows),
            (&mut self.dsp, rows * d.k2),
            (&mut self.dout, rows * na),
            (&mut self.joint, if d.pa < na { rows * na } else { 0 }),
            (&mut self.wt, na * d.last()),
            (&mut self.gwt, na * d.last()),
        ];
        for (buf, n) in sizes {
            buf.fit(n);
        }
        let r = if half { rows } else { 0 };
        for (d, h) in self.dh.iter_mut().zip(&mut self.dh_h) {
            d.fit(rows * wide);
            h.fit(r * wide);
        }
        let halves = [(&mut self.low_h, r * d.lo), (&mut self.dsp_h, r * d.k2)];
        for (buf, n) in halves {
            buf.fit(n);
        }
        self.dims = Some((d.clone(), rows, half));
    }
}

/// A hidden output's gradient buffer and its bf16 copy.
type GradBuf<'a> = (&'a mut [f32], &'a mut [u16]);

/// Layer `i`'s gradient buffer (and its bf16 copy) and the one below it's, from a workspace's
/// alternating pair.
fn grad_pair<'a>(
    (dh, dh_h): (&'a mut [Aligned; 2], &'a mut [Aligned<u16>; 2]),
    i: usize,
) -> (GradBuf<'a>, GradBuf<'a>) {
    let ([d0, d1], [h0, h1]) = (dh, dh_h);
    let (even, odd) = ((&mut **d0, &mut **h0), (&mut **d1, &mut **h1));
    if i.is_multiple_of(2) {
        (even, odd)
    } else {
        (odd, even)
    }
}
/// A product's operand: an `f32` matrix, or a bf16 one (bit patterns).
#[derive(Clone, Copy, Debug)]
enum Op<'a> {
    F32(Mat<'a>),
    Bf16(Mat<'a, u16>),
}

impl<'a> Op<'a> {
    /// The transpose.
    fn t(self) -> Self {
        match self {
            Self::F32(m) => Self::F32(m.t()),
            Self::Bf16(m) => Self::Bf16(m.t()),
        }
    }

    /// The buffer `f` (row stride `ld`) as an operand, or its bf16 copy `h` (same stride) when
    /// the pass runs bf16 products.
    fn of(f: &'a [f32], h: Option<&'a [u16]>, ld: usize) -> Self {
        Param { f, h }.op(ld)
    }
}

/// `c ← op(a)·op(b)` (`c` of `m × n`, row stride `ldc`), in the operands' precision.
#[inline(always)]
fn product(m: usize, n: usize, k: usize, a: Op<'_>, b: Op<'_>, c: &mut [f32], ldc: usize) {
    match (a, b) {
        (Op::F32(a), Op::F32(b)) => gemm(m, n, k, 1.0, a, b, 0.0, c, ldc),
        (Op::Bf16(a), Op::Bf16(b)) => gemm_bf16(m, n, k, 1.0, a, b, 0.0, c, ldc),
        _ => panic!("a product of an f32 and a bf16 operand"),
    }
}

/// `b` when the pass runs bf16 products.
#[inline(always)]
fn half_of(half: bool, b: &[u16]) -> Option<&[u16]> {
    half.then_some(b)
}

/// `v ← max(v + b, 0)` on the first `b.len()` columns of `rows` rows of stride `ld` (NaN stays
/// NaN, like libtorch's ReLU); with `half`, also its bf16 copy `[rows, b.len()]` in the same pass.
#[inline(always)]
fn bias_relu(out: &mut [f32], ld: usize, rows: usize, b: &[f32], half: Option<&mut [u16]>) {
    let n = b.len();
    let relu = |o: &mut f32, bb: &f32| {
        let v = *o + bb;
        *o = if v < 0.0 { 0.0 } else { v };
        *o
    };
    match half {
        Some(hh) => {
            for r in 0..rows {
                let hr = &mut hh[r * n..(r + 1) * n];
                for ((o, bb), hv) in out[r * ld..r * ld + n].iter_mut().zip(b).zip(hr) {
                    *hv = bf16::from_f32(relu(o, bb));
                }
            }
        }
        None => {
            for r in 0..rows {
                for (o, bb) in out[r * ld..r * ld + n].iter_mut().zip(b) {
                    relu(o, bb);
                }
            }
        }
    }
}

/// ReLU backward in place (`g ← 0` where the ReLU's output is ≤ 0) on `n` columns of `rows`
/// rows; with `sum`, the column sums of the result (the bias gradient) into it; with `half`, the
/// result's bf16 copy `[rows, n]`, in the same pass.
#[inline(always)]
fn relu_back(
    (g, ldg): (&mut [f32], usize),
    (out, ldo): (&[f32], usize),
    (rows, n): (usize, usize),
    mut sum: Option<&mut [f32]>,
    mut half: Option<&mut [u16]>,
) {
    if let Some(s) = sum.as_deref_mut() {
        s.fill(0.0);
    }
    for r in 0..rows {
        let (g, o) = (&mut g[r * ldg..r * ldg + n], &out[r * ldo..r * ldo + n]);
        for (g, o) in g.iter_mut().zip(o) {
            *g = if *o <= 0.0 { 0.0 } else { *g };
        }
        if let Some(s) = sum.as_deref_mut() {
            for (s, g) in s.iter_mut().zip(g.iter()) {
                *s += *g;
            }
        }
        if let Some(h) = half.as_deref_mut() {
            bf16::convert(g, &mut h[r * n..(r + 1) * n]);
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

/// `out ← relu(x·w + b)` for `rows` rows, `x` of `k` columns, `out` of `b.len()` columns, and
/// with `half` its bf16 copy.
#[inline(always)]
fn dense_relu(
    rows: usize,
    (x, k): (Op<'_>, usize),
    (w, b): (Param<'_>, &[f32]),
    out: &mut [f32],
    half: Option<&mut [u16]>,
) {
    let n = b.len();
    product(rows, n, k, x, w.op(n), out, n);
    bias_relu(out, n, rows, b, half);
}

/// `dx ← dout·wᵀ` for a layer `x·w`: `dout` `[rows, n]`, `w` `[k, n]` (its first `k` rows), `dx`
/// `[rows, k]`.
#[inline(always)]
fn input_grad(rows: usize, (dout, n): (Op<'_>, usize), (w, k): (Param<'_>, usize), dx: &mut [f32]) {
    product(rows, k, n, dout, w.op(n).t(), dx, k);
}

/// `gw ← xᵀ·dout` for a layer `x·w`: `x` `[rows, k]`, `dout` `[rows, n]`, `gw` `[k, n]`.
#[inline(always)]
fn weight_grad(rows: usize, (x, k): (Op<'_>, usize), (dout, n): (Op<'_>, usize), gw: &mut [f32]) {
    product(k, n, rows, x.t(), dout, gw, n);
}

/// The low part of the states `s` (`rows` rows) as an operand: the columns of `s` itself, or
/// with bf16 products their copy in `low_h`.
#[inline(always)]
fn low_part<'a>(
    d: &Dims,
    s: &'a [f32],
    rows: usize,
    low_h: Option<&'a mut [u16]>,
) -> (Op<'a>, usize) {
    match low_h {
        Some(lh) => {
            bf16::convert_rows((&s[d.k2..], d.obs), (lh, d.lo), rows, d.lo);
            (Op::Bf16(Mat::new(lh, d.lo)), d.lo)
        }
        None => (Op::F32(Mat::new(&s[d.k2..], d.obs)), d.lo),
    }
}

/// The spread layer `relu(low·w + b)` into columns `[2K, 4K)` of `x` (row stride `ldx`).
#[inline(always)]
fn spread_forward(
    d: &Dims,
    (w, b): (Param<'_>, Param<'_>),
    s: &[f32],
    rows: usize,
    (x, ldx): (&mut [f32], usize),
    low_h: Option<&mut [u16]>,
) {
    let (low, lo) = low_part(d, s, rows, low_h);
    product(rows, d.k2, lo, low, w.op(d.k2), &mut x[d.k2..], ldx);
    bias_relu(&mut x[d.k2..], ldx, rows, b.f, None);
}

/// The spread layer's gradients `(gw, gb)` (none: there is no spread layer, and nothing to do)
/// from `d1`, the gradient of the first hidden layer's pre-activation: back through the first
/// layer's spread rows of `w1`, the ReLU (outputs in columns `[2K, 4K)` of `x`) and the product
/// with the low part of the states `s`, in the workspace's buffers `dsp` (and with bf16
/// products, `dsp_h` and `low_h`).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn spread_backward(
    d: &Dims,
    w1: Param<'_>,
    (x, ldx): (&[f32], usize),
    s: &[f32],
    rows: usize,
    d1: Op<'_>,
    (dsp, dsp_h, low_h, half): (&mut [f32], &mut [u16], &mut [u16], bool),
    grads: Option<&mut (&mut [f32], &mut [f32])>,
) {
    let Some((gw, gb)) = grads else {
        return;
    };
    let (k2, h) = (d.k2, d.hidden[0]);
    input_grad(rows, (d1, h), (w1.skip(k2 * h), k2), dsp);
    relu_back(
        (dsp, k2),
        (&x[k2..], ldx),
        (rows, k2),
        Some(&mut **gb),
        half.then_some(&mut *dsp_h),
    );
    let low = low_part(d, s, rows, half.then_some(low_h));
    weight_grad(rows, low, (Op::of(dsp, half_of(half, dsp_h), k2), k2), gw);
}

/// The hidden layers `relu(x·w + b)` of `layers` in turn, from `input` (`k` columns) into the
/// outputs `h` (with bf16 products, also into `h_h` the bf16 copy of every output but the last:
/// the next layer's product reads it).
#[inline(always)]
fn hidden_forward(
    rows: usize,
    (input, k): (Op<'_>, usize),
    layers: &[(Param<'_>, Param<'_>)],
    (h, h_h): (&mut [Aligned], &mut [Aligned<u16>]),
    half: bool,
) {
    let n = layers.len();
    for (i, &(w, b)) in layers.iter().enumerate() {
        let (below, here) = h.split_at_mut(i);
        let (below_h, here_h) = h_h.split_at_mut(i);
        let x = match i {
            0 => (input, k),
            _ => {
                let k = layers[i - 1].1.f.len();
                let x = Op::of(&below[i - 1][..], half_of(half, &below_h[i - 1]), k);
                (x, k)
            }
        };
        let copy = (half && i + 1 < n).then_some(&mut *here_h[0]);
        dense_relu(rows, x, (w, b.f), &mut here[0], copy);
    }
}

/// π(s) for `rows` states into `ws.a` `[rows, na]`, keeping the activations (and, with bf16
/// products, the bf16 copies of those that enter a product).
#[inline(always)]
fn actor_forward(d: &Dims, p: &Net<'_>, s: &[f32], rows: usize, ws: &mut Workspace) {
    let (k2, f) = (d.k2, d.f);
    let half = p.half();
    let Workspace {
        actor: Acts { x, h, x_h, h_h },
        a,
        wt,
        low_h,
        ..
    } = ws;
    let input = if let Some(spread) = p.spread {
        for r in 0..rows {
            x[r * f..r * f + k2].copy_from_slice(&s[r * d.obs..r * d.obs + k2]);
        }
        spread_forward(d, spread, s, rows, (x, f), half.then_some(&mut **low_h));
        (&x[..], f)
    } else {
        (s, d.obs)
    };
    let input = if half {
        bf16::convert_rows(input, (x_h, f), rows, f);
        Op::Bf16(Mat::new(x_h, f))
    } else {
        Op::F32(Mat::new(input.0, input.1))
    };
    hidden_forward(rows, (input, f), p.hidden(), (h, h_h), half);
    // The output layer's few columns as one dot product per row and column.
    let (w, b) = p.output();
    let (last, na) = (d.last(), d.pa);
    for i in 0..last {
        for j in 0..na {
            wt[j * last + i] = w.f[na * i + j];
        }
    }
    let top = &h[h.len() - 1];
    for r in 0..rows {
        let row = &top[r * last..(r + 1) * last];
        for j in 0..na {
            a[na * r + j] = (b.f[j] + dot(row, &wt[j * last..(j + 1) * last])).tanh();
        }
    }
}

/// One critic's `Q(s, a)` for `rows` rows into `ws.q`, keeping the activations (and the bf16
/// copies of those that enter a product); the actions are `a` `[rows, na]` (`None`: `ws.a`).
#[inline(always)]
fn critic_forward(
    d: &Dims,
    p: &Net<'_>,
    s: &[f32],
    a: Option<&[f32]>,
    rows: usize,
    ws: &mut Workspace,
) {
    let (k2, f, na) = (d.k2, d.f, d.na);
    let cf = f + na;
    let half = p.half();
    let Workspace {
        critic:
            Acts {
                x: cx,
                h,
                x_h: cx_h,
                h_h,
            },
        q,
        a: own,
        low_h,
        ..
    } = ws;
    let a = a.unwrap_or(&own[..]);
    // [b, c, spread, a], or [s, a].
    let fixed = if p.spread.is_some() { k2 } else { f };
    for r in 0..rows {
        let row = &mut cx[r * cf..(r + 1) * cf];
        row[..fixed].copy_from_slice(&s[r * d.obs..r * d.obs + fixed]);
        row[f..].copy_from_slice(&a[na * r..na * (r + 1)]);
    }
    if let Some(spread) = p.spread {
        spread_forward(d, spread, s, rows, (cx, cf), half.then_some(&mut **low_h));
    }
    if half {
        bf16::convert(cx, cx_h);
    }
    let input = Op::of(cx, half.then_some(&**cx_h), cf);
    hidden_forward(rows, (input, cf), p.hidden(), (h, h_h), half);
    let (w, b) = p.output();
    let last = d.last();
    let top = &h[h.len() - 1];
    for r in 0..rows {
        q[r] = b.f[0] + dot(&top[r * last..(r + 1) * last], w.f);
    }
}

/// π(s) in `[-1, 1]^pa` for the states of `obs` (`rows` rows) into `out` `[rows, pa]`, from the
/// actor's flat parameters (a shared actor's callers pass the views, [`Dims::actor_rows`]).
pub fn act(d: &Dims, actor: Flat<'_>, obs: &[f32], ws: &mut Workspace, out: &mut [f32]) {
    kernels::simd(
        #[inline(always)]
        move || {
            let rows = out.len() / d.pa;
            ws.fit(d, rows, actor.h.is_some());
            actor_forward(d, &actor_net(d, actor), obs, rows, ws);
            out.copy_from_slice(&ws.a[..d.pa * rows]);
        },
    )
}

/// The target policy's smoothed action `clip(π'(s') + clip(ε, ±c), ±1)` for the rows of
/// `next_obs` into `a2` `[rows, na]`, from the target actor's flat parameters; `noise` is `ε`
/// `[rows, na]`, already scaled. With a shared actor `next_obs` holds every UAV's view of each
/// row ([`Dims::actor_rows`]).
pub fn target_actions(
    d: &Dims,
    rule: TargetRule,
    actor: Flat<'_>,
    (next_obs, noise): (&[f32], &[f32]),
    ws: &mut Workspace,
    a2: &mut [f32],
) {
    kernels::simd(
        #[inline(always)]
        move || {
            let rows = a2.len() / d.pa;
            ws.fit(d, rows, actor.h.is_some());
            actor_forward(d, &actor_net(d, actor), next_obs, rows, ws);
            let c = rule.noise_clip;
            for ((out, a), e) in a2.iter_mut().zip(ws.a.iter()).zip(&noise[..d.pa * rows]) {
                *out = (*a + e.clamp(-c, c)).clamp(-1.0, 1.0);
            }
        },
    )
}

/// One target critic's `Q'(s', a')` for the rows of `next_obs` and `a2` into `q` `[rows]`.
pub fn target_q(
    d: &Dims,
    critic: &Net<'_>,
    (next_obs, a2): (&[f32], &[f32]),
    ws: &mut Workspace,
    q: &mut [f32],
) {
    kernels::simd(
        #[inline(always)]
        move || {
            let rows = q.len();
            ws.fit(d, rows, critic.half());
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
    (actor, critics): (Flat<'_>, Flat<'_>),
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
            let mut a2 = vec![0.0f32; d.na * rows];
            let views = d.actor_rows(next_obs, rows);
            target_actions(d, rule, actor, (&views, noise), ws, &mut a2);
            let mut q = [vec![0.0f32; rows], vec![0.0f32; rows]];
            for (p, q) in critic_nets(d, critics).iter().zip(&mut q) {
                target_q(d, p, (next_obs, &a2), ws, q);
            }
            td_target(rule, flags, (&q[0], &q[1]), y);
        },
    )
}

/// What [`critic_loss_and_gradient`] calls with each parameter's index, values, final gradient
/// and bf16 copy (with bf16 products), once the pass is done with it: the step updates the
/// values and then makes the copy theirs (in its own pass, as [`crate::kernels::adam_step`]
/// does, or by [`crate::bf16::convert`]).
pub type ParamStep<'a> = dyn FnMut(usize, &mut [f32], &[f32], Option<&mut [u16]>) + 'a;

/// One critic's parameters for [`critic_loss_and_gradient`]: the values (stepped in the pass),
/// with bf16 products their bf16 copy (refreshed after each step), and the gradient.
#[derive(Debug)]
pub struct CriticSlices<'a> {
    /// The parameters.
    pub p: Layers<&'a mut [f32]>,
    /// Their bf16 copy, for bf16 products.
    pub h: Option<Layers<&'a mut [u16]>>,
    /// The gradient, written by the pass.
    pub g: Layers<&'a mut [f32]>,
}

/// One critic's loss `mean((Q − y)²)` over a minibatch of `batch` rows, the part of it from the
/// rows of `obs` returned and its gradient written into `g` (that critic's part of the flat
/// gradient), for states (in `obs`), actions `act` `[rows, na]` and targets `y` `[rows]`.
///
/// `step(i, p, g)` is called once for each parameter (`i` its place in [`Layers::parts`] order)
/// as soon as its gradient is final and the pass no longer needs its value: the optimiser can
/// update it there, while the gradient and the weights are still in cache. The parameter's
/// bf16 copy, if any, is refreshed from the stepped values right after.
pub fn critic_loss_and_gradient(
    d: &Dims,
    c: CriticSlices<'_>,
    (obs, act, y): (&[f32], &[f32], &[f32]),
    batch: usize,
    ws: &mut Workspace,
    step: &mut ParamStep<'_>,
) -> f64 {
    kernels::simd(
        #[inline(always)]
        move || {
            let CriticSlices {
                mut p,
                h: mut ph,
                mut g,
            } = c;
            let (rows, cf) = (y.len(), d.f + d.na);
            let half = ph.is_some();
            ws.fit(d, rows, half);
            let scale = (2.0 / batch as f64) as f32;
            let mut loss = 0.0f64;
            {
                let read = net(p.as_ref(), ph.as_ref().map(|h| h.as_ref()), d.spread);
                critic_forward(d, &read, obs, Some(act), rows, ws);
            }
            let Workspace {
                critic:
                    Acts {
                        x: cx,
                        h: ch,
                        x_h: cx_h,
                        h_h: ch_h,
                    },
                q,
                dh,
                dh_h,
                dsp,
                dout: dq,
                low_h,
                dsp_h,
                ..
            } = ws;
            for r in 0..rows {
                let diff = q[r] - y[r];
                loss += f64::from(diff) * f64::from(diff);
                dq[r] = diff * scale;
            }
            let (n, last) = (d.hidden.len(), d.last());
            // Each layer's weight and bias (at `at` and `at + 1` in `parts` order) are stepped,
            // and their bf16 copies refreshed, once the pass is done with them.
            let mut step_layer = |at: usize,
                                  (pw, pb): (&mut [f32], &mut [f32]),
                                  (hw, hb): (Option<&mut [u16]>, Option<&mut [u16]>),
                                  (gw, gb): (&[f32], &[f32])| {
                for (i, p, h, g) in [(at, pw, hw, gw), (at + 1, pb, hb, gb)] {
                    step(i, p, g, h);
                }
            };
            // The output layer (dense layer `n`): d w = hᵀ·dq, d b = Σ dq, d h = dq·wᵀ (an outer
            // product), for the last hidden output h.
            {
                let top = &ch[n - 1];
                let (gw, gb) = &mut g.dense[n];
                gb[0] = dq[..rows].iter().sum();
                gw.fill(0.0);
                for r in 0..rows {
                    axpy(gw, dq[r], &top[r * last..(r + 1) * last]);
                }
                let ((dtop, _), _) = grad_pair((&mut *dh, &mut *dh_h), n - 1);
                for r in 0..rows {
                    let s = dq[r];
                    let out = &mut dtop[r * last..(r + 1) * last];
                    for (o, w) in out.iter_mut().zip(p.dense[n].0.iter()) {
                        *o = s * w;
                    }
                }
                let at = p.at(n);
                let (pw, pb) = &mut p.dense[n];
                let halves = halves_of(ph.as_mut().map(|h| &mut h.dense[n]));
                step_layer(at, (pw, pb), halves, (gw, gb));
            }
            // The hidden layers, last to first.
            for i in (0..n).rev() {
                let (grad, (below, _)) = grad_pair((&mut *dh, &mut *dh_h), i);
                let (gw, gb) = &mut g.dense[i];
                let w = Param {
                    f: &*p.dense[i].0,
                    h: ph.as_ref().map(|h| &*h.dense[i].0),
                };
                let x = match i {
                    0 => (Op::of(cx, half_of(half, cx_h), cf), cf),
                    _ => {
                        let k = d.hidden[i - 1];
                        (Op::of(&ch[i - 1][..], half_of(half, &ch_h[i - 1]), k), k)
                    }
                };
                let layer = (&ch[i][..], d.hidden[i]);
                let down = (i > 0).then_some((w, below));
                let di = hidden_backward(rows, grad, layer, half, x, (gw, gb), down);
                if i == 0 {
                    let bufs = (&mut **dsp, &mut **dsp_h, &mut **low_h, half);
                    let grads = g.spread.as_mut();
                    spread_backward(d, w, (&cx[..], cf), obs, rows, di, bufs, grads);
                }
                let at = p.at(i);
                let (pw, pb) = &mut p.dense[i];
                let halves = halves_of(ph.as_mut().map(|h| &mut h.dense[i]));
                step_layer(at, (pw, pb), halves, (gw, gb));
            }
            if let (Some((pw, pb)), Some((gw, gb))) = (p.spread.as_mut(), g.spread.as_ref()) {
                let halves = halves_of(ph.as_mut().and_then(|h| h.spread.as_mut()));
                step_layer(0, (pw, pb), halves, (gw, gb));
            }
            loss / batch as f64
        },
    )
}

/// Back through a hidden layer whose output is `out` (`n` columns) and input `x` (`k` columns),
/// from the gradient of its output in `di` (with bf16 products, its bf16 copy goes to `di_h`):
/// ReLU backward in place, the bias gradient `gb` (its column sums), the weight gradient
/// `gw ← xᵀ·di` and, when there is a layer below, the gradient of that layer's output
/// `below ← di·wᵀ` (`w` this layer's weight). Returns `di` as an operand.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn hidden_backward<'a>(
    rows: usize,
    (di, di_h): GradBuf<'a>,
    (out, n): (&[f32], usize),
    half: bool,
    (x, k): (Op<'_>, usize),
    (gw, gb): (&mut [f32], &mut [f32]),
    below: Option<(Param<'_>, &mut [f32])>,
) -> Op<'a> {
    relu_back(
        (&mut *di, n),
        (out, n),
        (rows, n),
        Some(gb),
        half.then_some(&mut *di_h),
    );
    let d = Op::of(di, half_of(half, di_h), n);
    weight_grad(rows, (x, k), (d, n), gw);
    if let Some((w, below)) = below {
        input_grad(rows, (d, n), (w, k), below);
    }
    d
}

/// A layer's `(w, b)` bf16 copies, when there are.
fn halves_of<'a>(
    h: Option<&'a mut (&mut [u16], &mut [u16])>,
) -> (Option<&'a mut [u16]>, Option<&'a mut [u16]>) {
    match h {
        Some((w, b)) => (Some(&mut **w), Some(&mut **b)),
        None => (None, None),
    }
}

/// The terms of the actor's loss on a shard ([`actor_loss_and_gradient`]).
#[derive(Clone, Copy, Debug)]
pub struct ActorLoss<'a> {
    /// The Q term's factor on `Σ Q1(s, π(s))` over the shard's rows: `−1/B` for TD3's
    /// `−mean Q1` over a minibatch of `B` rows, `−1/(B·mean|Q1|)` for TD3+BC's normalised term;
    /// `None`: no Q term (the actor alone towards the teacher, Q1 not evaluated).
    pub q_scale: Option<f64>,
    /// The behaviour-cloning term, if any.
    pub cloning: Option<Cloning<'a>>,
}

impl ActorLoss<'_> {
    /// TD3's actor loss `−mean Q1(s, π(s))` over a minibatch of `batch` rows.
    pub fn td3(batch: usize) -> Self {
        Self {
            q_scale: Some(-1.0 / batch as f64),
            cloning: None,
        }
    }
}

/// The behaviour-cloning term on a shard's rows: `Σ_r w_r |π(s_r) − a_T,r|²`, each heading's
/// gap taken the short way round (`a₀ = −1` and `1` are one heading: the gap is brought into
/// `[−1, 1]`, period 2).
#[derive(Clone, Copy, Debug)]
pub struct Cloning<'a> {
    /// The teacher's (joint) actions of the rows, `[rows, na]`; the first `pa` components of
    /// each are the actor's own.
    pub teacher: &'a [f32],
    /// Each row's weight `w_r` (0 on a row without a label).
    pub weights: &'a [f32],
    /// For each of the actor's `pa` outputs, whether it is a heading (a UAV's speed follows it).
    pub heading: &'a [bool],
    /// The gap is between the moves the actions make (`td3.bc_distance = "move"`): per UAV
    /// `(v/v_max)(cos θ, sin θ)` in place of its heading and speed.
    pub moves: bool,
}

/// `a − t` for one action component, a heading's the short way round (into `[−1, 1]`), as the
/// reference backend computes it (`round` to even, as `torch.round`).
fn action_gap(a: f32, t: f32, heading: bool) -> f32 {
    let d = a - t;
    if heading {
        d - (d / 2.0).round_ties_even() * 2.0
    } else {
        d
    }
}

/// One UAV's move gap for the cloning term with `bc_distance = "move"`: for the actor's
/// `(a₀, a₁)` and the teacher's `(t₀, t₁)`, the squared distance `|m(a) − m(t)|²` between the moves
/// `m = (s cos θ, s sin θ)`, `θ = π(x₀ + 1)`, `s = (x₁ + 1)/2`, and its gradient in `(a₀, a₁)`.
fn move_gap(a: (f32, f32), t: (f32, f32)) -> ((f32, f32), f32) {
    let pi = std::f32::consts::PI;
    let (theta, s) = (pi * (a.0 + 1.0), 0.5 * (a.1 + 1.0));
    let (tt, ts) = (pi * (t.0 + 1.0), 0.5 * (t.1 + 1.0));
    let (sin, cos) = theta.sin_cos();
    let (dx, dy) = (s * cos - ts * tt.cos(), s * sin - ts * tt.sin());
    let g0 = 2.0 * (dx * (-s * sin) + dy * (s * cos)) * pi;
    let g1 = 2.0 * (dx * cos + dy * sin) * 0.5;
    ((g0, g1), dx * dx + dy * dy)
}

/// Q1(s, [π(s), a₋]) into `ws.q`: with a shared actor the other UAVs' actions as `act`
/// `[rows, na]` holds them, else π(s) alone (the actor's forward pass must have run).
fn q1_at_policy(
    d: &Dims,
    q1: &Net<'_>,
    (obs, act): (&[f32], &[f32]),
    rows: usize,
    ws: &mut Workspace,
) {
    let na = d.pa;
    if na < d.na {
        // [π(s), a₋]: the other UAVs' actions as stored.
        let (all, mut joint) = (d.na, std::mem::take(&mut ws.joint));
        for r in 0..rows {
            let row = &mut joint[r * all..(r + 1) * all];
            row[..na].copy_from_slice(&ws.a[r * na..(r + 1) * na]);
            row[na..].copy_from_slice(&act[r * all + na..(r + 1) * all]);
        }
        critic_forward(d, q1, obs, Some(&joint[..rows * all]), rows, ws);
        ws.joint = joint;
    } else {
        critic_forward(d, q1, obs, None, rows, ws);
    }
}

/// Q1(s, [π(s), a₋]) of the shard's rows (as the actor's loss evaluates it) and, with
/// `teacher` (`[rows, na]`), Q1(s, a_T): what TD3+BC's normalisation (mean |Q1|) and the Q
/// filter (imitate where Q1(s, a_T) > Q1(s, π(s))) read before the loss's gradient.
pub fn actor_q(
    d: &Dims,
    (actor, critics): (Flat<'_>, Flat<'_>),
    (obs, act): (&[f32], &[f32]),
    teacher: Option<&[f32]>,
    ws: &mut Workspace,
) -> (Vec<f32>, Option<Vec<f32>>) {
    kernels::simd(
        #[inline(always)]
        move || {
            let rows = obs.len() / d.obs;
            let half = actor.h.is_some();
            ws.fit(d, rows, half);
            let (p, [q1, _]) = (actor_net(d, actor), critic_nets(d, critics));
            let q_teacher = teacher.map(|t| {
                critic_forward(d, &q1, obs, Some(t), rows, ws);
                ws.q[..rows].to_vec()
            });
            actor_forward(d, &p, obs, rows, ws);
            q1_at_policy(d, &q1, (obs, act), rows, ws);
            (ws.q[..rows].to_vec(), q_teacher)
        },
    )
}

/// The actor's loss over a shard of a minibatch, its terms as `loss` says: TD3's `−mean Q1(s,
/// π(s))` ([`ActorLoss::td3`]), or with it a behaviour-cloning term. The shard's part of the
/// loss is returned and its gradient written into `grad` (the actor's flat gradient), for the
/// states in `obs` (`rows` rows). Q1's weights are constants here: the backward pass carries
/// through Q1 only the gradient of the action, which enters Q1's first layer through its own
/// rows (one per action component). With a shared actor the Q term is `−mean Q1(s, [π(s),
/// a₋])`: π of the stored view (the first UAV's action) and the other UAVs' actions `a₋` as
/// `act` `[rows, na]` holds them, so only the first `pa` components carry a gradient (`act` is
/// unused otherwise).
pub fn actor_loss_and_gradient(
    d: &Dims,
    (actor, critics): (Flat<'_>, Flat<'_>),
    (obs, act): (&[f32], &[f32]),
    loss: &ActorLoss<'_>,
    grad: &mut [f32],
    ws: &mut Workspace,
) -> f64 {
    kernels::simd(
        #[inline(always)]
        move || {
            let (f, na) = (d.f, d.pa);
            let rows = obs.len() / d.obs;
            let half = actor.h.is_some();
            assert_eq!(
                half,
                critics.h.is_some(),
                "the actor and the critics in one precision"
            );
            ws.fit(d, rows, half);
            let (p, [q1, _]) = (actor_net(d, actor), critic_nets(d, critics));
            let mut g = actor_layers(d, grad);
            actor_forward(d, &p, obs, rows, ws);
            if loss.q_scale.is_some() {
                q1_at_policy(d, &q1, (obs, act), rows, ws);
            }
            let Workspace {
                actor:
                    Acts {
                        x,
                        h: ah,
                        x_h,
                        h_h: ah_h,
                    },
                critic: Acts { h: ch, .. },
                a,
                q,
                dh,
                dh_h,
                dsp,
                dout: da,
                wt,
                gwt,
                low_h,
                dsp_h,
                ..
            } = ws;
            let (n, last) = (d.hidden.len(), d.last());
            let mut total = 0.0;
            if let Some(scale) = loss.q_scale {
                total = q[..rows].iter().map(|&v| f64::from(v)).sum::<f64>() * scale;
                // Back through Q1 to the action: d loss / d Q1 is the same on every row.
                let scale = scale as f32;
                {
                    let ((dtop, _), _) = grad_pair((&mut *dh, &mut *dh_h), n - 1);
                    for r in 0..rows {
                        let out = &mut dtop[r * last..(r + 1) * last];
                        for (o, w) in out.iter_mut().zip(q1.output().0.f.iter()) {
                            *o = w * scale;
                        }
                    }
                }
                for i in (1..n).rev() {
                    let (wi, k) = (d.hidden[i], d.hidden[i - 1]);
                    let ((di, di_h), (below, _)) = grad_pair((&mut *dh, &mut *dh_h), i);
                    relu_back(
                        (di, wi),
                        (&ch[i][..], wi),
                        (rows, wi),
                        None,
                        half.then_some(&mut *di_h),
                    );
                    let di = Op::of(di, half_of(half, di_h), wi);
                    input_grad(rows, (di, wi), (q1.dense[i].0, k), below);
                }
                let h0 = d.hidden[0];
                {
                    let ((d0, _), _) = grad_pair((&mut *dh, &mut *dh_h), 0);
                    relu_back((d0, h0), (&ch[0][..], h0), (rows, h0), None, None);
                    let w1 = q1.dense[0].0.f;
                    for r in 0..rows {
                        for j in 0..na {
                            let w = &w1[(f + j) * h0..(f + j + 1) * h0];
                            let out = a[na * r + j];
                            da[na * r + j] = dot(&d0[r * h0..(r + 1) * h0], w) * (1.0 - out * out);
                        }
                    }
                }
            } else {
                da[..rows * na].fill(0.0);
            }
            if let Some(c) = &loss.cloning {
                // + Σ_r w_r |π(s_r) − a_T,r|²: d/d out = 2 w_r gap, through tanh.
                for r in 0..rows {
                    let w = c.weights[r];
                    if w == 0.0 {
                        continue;
                    }
                    let mut sq = 0.0f32;
                    let (out, teacher) = (
                        &a[na * r..na * (r + 1)],
                        &c.teacher[d.na * r..d.na * r + na],
                    );
                    let grad = &mut da[na * r..na * (r + 1)];
                    let mut j = 0;
                    while j < na {
                        if c.moves && c.heading[j] {
                            // The moves (s cos θ, s sin θ), θ = π(a₀ + 1), s = (a₁ + 1)/2.
                            let (g, s) =
                                move_gap((out[j], out[j + 1]), (teacher[j], teacher[j + 1]));
                            sq += s;
                            grad[j] += w * g.0 * (1.0 - out[j] * out[j]);
                            grad[j + 1] += w * g.1 * (1.0 - out[j + 1] * out[j + 1]);
                            j += 2;
                        } else {
                            let gap = action_gap(out[j], teacher[j], c.heading[j]);
                            sq += gap * gap;
                            grad[j] += 2.0 * w * gap * (1.0 - out[j] * out[j]);
                            j += 1;
                        }
                    }
                    total += f64::from(w * sq);
                }
            }
            // π's output layer: d w by column, then interleaved as stored (`[last, na]`).
            {
                let top = &ah[n - 1];
                gwt.fill(0.0);
                for r in 0..rows {
                    let row = &top[r * last..(r + 1) * last];
                    for (j, gj) in gwt[..na * last].chunks_exact_mut(last).enumerate() {
                        axpy(gj, da[na * r + j], row);
                    }
                }
                let (gw, gb) = &mut g.dense[n];
                for i in 0..last {
                    for j in 0..na {
                        gw[na * i + j] = gwt[j * last + i];
                    }
                }
                for j in 0..na {
                    gb[j] = (0..rows).map(|r| da[na * r + j]).sum();
                }
            }
            // d h = da·wᵀ for the last hidden output, column by column in order: a₀w₀ + a₁w₁ + ….
            {
                let ((dtop, _), _) = grad_pair((&mut *dh, &mut *dh_h), n - 1);
                for r in 0..rows {
                    let out = &mut dtop[r * last..(r + 1) * last];
                    let a = &da[na * r..na * (r + 1)];
                    for (o, w0) in out.iter_mut().zip(&wt[..last]) {
                        *o = a[0] * w0;
                    }
                    for (j, wj) in wt[last..na * last].chunks_exact(last).enumerate() {
                        for (o, w) in out.iter_mut().zip(wj) {
                            *o += a[j + 1] * w;
                        }
                    }
                }
            }
            // π's hidden layers, last to first.
            for i in (0..n).rev() {
                let (grad, (below, _)) = grad_pair((&mut *dh, &mut *dh_h), i);
                let (gw, gb) = &mut g.dense[i];
                let input = match (i, half, d.spread) {
                    (0, true, _) => (Op::Bf16(Mat::new(x_h, f)), f),
                    (0, false, true) => (Op::F32(Mat::new(x, f)), f),
                    (0, false, false) => (Op::F32(Mat::new(obs, d.obs)), f),
                    _ => {
                        let k = d.hidden[i - 1];
                        (Op::of(&ah[i - 1][..], half_of(half, &ah_h[i - 1]), k), k)
                    }
                };
                let layer = (&ah[i][..], d.hidden[i]);
                let down = (i > 0).then_some((p.dense[i].0, below));
                let di = hidden_backward(rows, grad, layer, half, input, (gw, gb), down);
                if i == 0 {
                    let bufs = (&mut **dsp, &mut **dsp_h, &mut **low_h, half);
                    let (w1, grads) = (p.dense[0].0, g.spread.as_mut());
                    spread_backward(d, w1, (&x[..], f), obs, rows, di, bufs, grads);
                }
            }
            total
        },
    )
}

#[cfg(test)]
#[allow(unsafe_code)]
mod tests {
    use super::*;
    use crate::config::Hidden;
    use crate::kernels::with_memory;
    use crate::nets::{Actor, TwinCritic, to_vec};
    use crate::reference::Reference;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use tch::{Kind, Tensor};

    /// Hidden units that are not a multiple of the dot products' sixteen lanes.
    const HIDDEN: &[i64] = &[20, 20];

    /// Layer lists besides the paper's two equal layers: one layer, and three of unequal widths
    /// (a wider one after a narrower one, so that no buffer is sized by the first or the last).
    const ARCHITECTURES: [&[i64]; 3] = [HIDDEN, &[19], &[20, 13, 17]];

    /// Every trick combination on the paper's shape, and both switches on two fleets: three
    /// UAVs with altitude control (nine action components) and two at a fixed altitude.
    fn layouts() -> Vec<InputLayout> {
        let mut v = Vec::new();
        for dimension_spread in [true, false] {
            for information_enhancement in [true, false] {
                v.push(InputLayout::new(
                    4.into(),
                    information_enhancement,
                    dimension_spread,
                ));
            }
        }
        for (uavs, altitude) in [(3, true), (2, false)] {
            for on in [true, false] {
                let shape = crate::nets::Shape {
                    k: 4,
                    uavs,
                    altitude,
                };
                v.push(InputLayout::new(shape, on, on));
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
        /// The same networks on the reference backend: the definition the passes must equal.
        reference: Reference,
        hidden: Vec<i64>,
        obs: Tensor,
        act: Tensor,
        y: Tensor,
    }

    fn case_sized(layout: InputLayout, hidden: &[i64], rows: i64, seed: u64) -> Case {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let obs_dim = layout.shape().obs_dim() as i64;
        let na = layout.action_dim() as i64;
        let actor = Actor::new(layout, hidden, &mut rng);
        let critic = TwinCritic::new(layout, hidden, &mut rng);
        let reference =
            Reference::holding(layout, hidden, actor.params.named(), critic.params.named());
        Case {
            layout,
            dims: Dims::new(
                &layout,
                &Hidden::Layers(hidden.to_vec()).widths(),
                obs_dim as usize,
            ),
            actor,
            critic,
            reference,
            hidden: hidden.to_vec(),
            obs: wave(rows, obs_dim, 0.37),
            act: wave(rows, na, 1.3),
            y: wave(rows, 1, 0.9) + 0.5,
        }
    }

    /// Every layout with every architecture.
    fn cases(rows: i64, seed: u64) -> Vec<Case> {
        let mut v = Vec::new();
        for layout in layouts() {
            for hidden in ARCHITECTURES {
                v.push(case_sized(layout, hidden, rows, seed));
            }
        }
        v
    }

    impl Case {
        fn rows(&self, lo: i64, n: i64) -> Self {
            let r = |t: &Tensor| t.narrow(0, lo, n).contiguous();
            Case {
                layout: self.layout,
                dims: self.dims.clone(),
                actor: self.actor.deep_clone(),
                critic: self.critic.deep_clone(),
                reference: Reference::holding(
                    self.layout,
                    &self.hidden,
                    self.actor.params.named(),
                    self.critic.params.named(),
                ),
                hidden: self.hidden.clone(),
                obs: r(&self.obs),
                act: r(&self.act),
                y: r(&self.y),
            }
        }

        /// The critics' pass, with a step that leaves the parameters as they are (`half`: with
        /// bf16 products).
        fn critic_pass(&self, batch: usize, half: bool) -> (f64, Tensor) {
            let grad = self.critic.params.flat().zeros_like();
            let before = to_vec(self.critic.params.flat());
            let mut h = half.then(|| half_copy(self.critic.params.flat()));
            let reads = [&self.obs, &self.act, &self.y];
            // SAFETY: the case's tensors are this test's alone.
            let loss = unsafe {
                with_memory(&reads, &[self.critic.params.flat(), &grad], |r, w| {
                    let ws = &mut Workspace::default();
                    let d = &self.dims;
                    let mut w = w.into_iter();
                    let ps = critic_layers(d, w.next().expect("params"));
                    let gs = critic_layers(d, w.next().expect("grad"));
                    let hs = critic_halves(d, h.as_deref_mut());
                    let mut seen = Vec::new();
                    let loss = ps
                        .into_iter()
                        .zip(gs)
                        .zip(hs)
                        .map(|((p, g), h)| {
                            let mut step =
                                |i: usize, p: &mut [f32], g: &[f32], h: Option<&mut [u16]>| {
                                    assert_eq!(p.len(), g.len());
                                    if let Some(h) = h {
                                        bf16::convert(p, h);
                                    }
                                    seen.push(i);
                                };
                            let c = CriticSlices { p, h, g };
                            critic_loss_and_gradient(d, c, (r[0], r[1], r[2]), batch, ws, &mut step)
                        })
                        .sum();
                    // Every parameter of each critic is offered to the optimiser once.
                    seen.sort_unstable();
                    let n = d.sizes(true).len();
                    assert_eq!(seen, (0..n).flat_map(|i| [i, i]).collect::<Vec<_>>());
                    loss
                })
            };
            assert_eq!(to_vec(self.critic.params.flat()), before);
            // The bf16 copy is refreshed from the (unchanged) parameters after each step.
            if let Some(h) = h {
                assert_eq!(*h, *half_copy(self.critic.params.flat()));
            }
            (loss, grad)
        }

        fn actor_pass(&self, batch: usize, half: bool) -> (f64, Tensor) {
            let grad = self.actor.params.flat().zeros_like();
            let (ha, hc) = self.halves(half);
            let reads = [
                self.actor.params.flat(),
                self.critic.params.flat(),
                &self.obs,
            ];
            // SAFETY: the case's tensors are this test's alone.
            let loss = unsafe {
                with_memory(&reads, &[&grad], |r, mut g| {
                    let ws = &mut Workspace::default();
                    let nets = (
                        Flat {
                            f: r[0],
                            h: ha.as_deref(),
                        },
                        Flat {
                            f: r[1],
                            h: hc.as_deref(),
                        },
                    );
                    actor_loss_and_gradient(
                        &self.dims,
                        nets,
                        (r[2], &[]),
                        &ActorLoss::td3(batch),
                        g[0],
                        ws,
                    )
                })
            };
            (loss, grad)
        }

        /// The actor's and the critics' bf16 copies, for bf16 products.
        fn halves(&self, half: bool) -> (Option<Aligned<u16>>, Option<Aligned<u16>>) {
            (
                half.then(|| half_copy(self.actor.params.flat())),
                half.then(|| half_copy(self.critic.params.flat())),
            )
        }

        /// `act` and `target` on the rows (with `noise` and `flags` for the target), `half`:
        /// with bf16 products.
        fn act_and_target(
            &self,
            (noise, flags): (&Tensor, &Tensor),
            rule: TargetRule,
            half: bool,
        ) -> (Vec<f32>, Vec<f32>) {
            let rows = self.obs.size()[0] as usize;
            let na = self.layout.action_dim();
            let (mut out, mut y) = (vec![0.0f32; na * rows], vec![0.0f32; rows]);
            let (ha, hc) = self.halves(half);
            let reads = [
                self.actor.params.flat(),
                self.critic.params.flat(),
                &self.obs,
                noise,
                &self.y,
                flags,
            ];
            // SAFETY: the case's tensors are this test's alone.
            unsafe {
                with_memory(&reads, &[], |r, _| {
                    let ws = &mut Workspace::default();
                    let actor = Flat {
                        f: r[0],
                        h: ha.as_deref(),
                    };
                    let critics = Flat {
                        f: r[1],
                        h: hc.as_deref(),
                    };
                    act(&self.dims, actor, r[2], ws, &mut out);
                    let input = (r[4], r[5], r[5]);
                    target(
                        &self.dims,
                        rule,
                        (actor, critics),
                        r[2],
                        r[3],
                        input,
                        ws,
                        &mut y,
                    );
                })
            };
            (out, y)
        }
    }

    /// A flat tensor's bf16 copy.
    fn half_copy(t: &Tensor) -> Aligned<u16> {
        let v = to_vec(t);
        let mut h = Aligned::default();
        h.fit(v.len());
        bf16::convert(&v, &mut h);
        h
    }

    /// `|got − want| ≤ 1e-5 · max |want|`.
    fn assert_close(got: &Tensor, want: &Tensor) {
        let err = (got - want).abs().max().double_value(&[]);
        let scale = want.abs().max().double_value(&[]);
        assert!(err <= 1e-5 * scale, "{err} vs {scale}");
    }

    /// The pass's loss and gradient against the reference's taped loss and its autograd
    /// gradient (`gradient` of the taped loss).
    fn assert_matches_autograd(
        (loss, grad): (f64, &Tensor),
        taped: &Tensor,
        gradient: impl FnOnce(&Tensor) -> Tensor,
    ) {
        let want = taped.double_value(&[]);
        assert!(
            (loss - want).abs() < 1e-6 * want.abs().max(1.0),
            "{loss} vs {want}"
        );
        assert_close(grad, &gradient(taped));
    }

    #[test]
    fn the_critic_pass_equals_autograd() {
        for c in cases(6, 3) {
            let (loss, grad) = c.critic_pass(6, false);
            let taped = (c.reference.critics(&c.obs, &c.act) - c.y.unsqueeze(0))
                .square()
                .mean(Kind::Float)
                * 2.0;
            assert_matches_autograd((loss, &grad), &taped, |t| c.reference.critic_gradient(t));
        }
    }

    #[test]
    fn the_actor_pass_equals_autograd_through_q1_only() {
        for c in cases(6, 4) {
            let (loss, grad) = c.actor_pass(6, false);
            let r = &c.reference;
            let taped = -r
                .critics(&c.obs, &r.policy(&c.obs))
                .get(0)
                .mean(Kind::Float);
            assert_matches_autograd((loss, &grad), &taped, |t| r.actor_gradient(t));
        }
    }

    #[test]
    fn acting_equals_the_actors_forward_pass() {
        for c in cases(5, 7) {
            let na = c.layout.action_dim();
            let mut out = vec![0.0f32; 5 * na];
            // SAFETY: the case's tensors are this test's alone.
            unsafe {
                with_memory(&[c.actor.params.flat(), &c.obs], &[], |r, _| {
                    act(
                        &c.dims,
                        Flat::f32(r[0]),
                        r[1],
                        &mut Workspace::default(),
                        &mut out,
                    );
                })
            };
            let want = c.reference.policy(&c.obs).detach();
            assert_close(&Tensor::from_slice(&out).view([5, na as i64]), &want);
        }
    }

    #[test]
    fn shard_parts_add_up_to_the_minibatch() {
        for hidden in ARCHITECTURES {
            let c = case_sized(layouts()[0], hidden, 7, 5);
            let parts = [c.rows(0, 3), c.rows(3, 4)];
            type Pass = fn(&Case, usize, bool) -> (f64, Tensor);
            for pass in [Case::critic_pass as Pass, Case::actor_pass] {
                let (loss, grad) = pass(&c, 7, false);
                let (l0, g0) = pass(&parts[0], 7, false);
                let (l1, g1) = pass(&parts[1], 7, false);
                assert!((l0 + l1 - loss).abs() < 1e-6, "{l0} + {l1} vs {loss}");
                assert_close(&(g0 + g1), &grad);
            }
        }
    }

    #[test]
    fn the_target_equals_its_formula_on_the_networks() {
        for c in cases(6, 6) {
            let layout = c.layout;
            for done_or_terminated in [true, false] {
                let rule = TargetRule {
                    gamma: 0.9,
                    noise_clip: 0.1,
                    done_or_terminated,
                };
                let noise = wave(6, layout.action_dim() as i64, 2.1) * 0.6;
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
                // SAFETY: the case's tensors are this test's alone.
                unsafe {
                    with_memory(&reads, &[], |r, _| {
                        let ws = &mut Workspace::default();
                        target(
                            &c.dims,
                            rule,
                            (Flat::f32(r[0]), Flat::f32(r[1])),
                            r[2],
                            r[3],
                            (r[4], r[5], r[6]),
                            ws,
                            &mut y,
                        );
                    })
                };
                let r = &c.reference;
                let a = (r.policy(&c.obs) + noise.clamp(-0.1, 0.1)).clamp(-1.0, 1.0);
                let q = r.critics(&c.obs, &a).amin(0, false).detach();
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
        let rule = TargetRule {
            gamma: 0.9,
            noise_clip: 0.1,
            done_or_terminated: true,
        };
        for c in cases(21, 8) {
            let layout = c.layout;
            // 21 rows: full vectors and a remainder in both directions.
            let noise = wave(21, layout.action_dim() as i64, 2.1) * 0.6;
            let flags = wave(21, 1, 0.2).gt(0.0).to_kind(Kind::Float);
            for half in [false, true] {
                let run = |s: Simd| {
                    let prev = limit_simd(s);
                    let (cl, cg) = c.critic_pass(21, half);
                    let (al, ag) = c.actor_pass(21, half);
                    let (out, y) = c.act_and_target((&noise, &flags), rule, half);
                    limit_simd(prev);
                    (cl, to_vec(&cg), al, to_vec(&ag), out, y)
                };
                let base = run(Simd::Baseline);
                assert!(base.1.iter().any(|g| *g != 0.0) && base.3.iter().any(|g| *g != 0.0));
                for s in [Simd::Avx2, Simd::Avx512] {
                    if !s.available() {
                        // Limited to an extension it lacks, the CPU would run a narrower one:
                        // the comparison would be with itself.
                        eprintln!("skipped {s:?}: this CPU does not have it");
                        continue;
                    }
                    let got = run(s);
                    assert!(
                        got == base,
                        "{s:?} differs from the baseline ({layout:?}, {:?}, bf16 {half})",
                        c.dims.hidden
                    );
                }
            }
        }
    }

    /// `|got − want| ≤ tol · max |want|`, elementwise over two vectors.
    fn assert_near(got: &[f32], want: &[f32], tol: f32, what: &str) {
        assert_eq!(got.len(), want.len(), "{what}");
        let scale = want.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        let err = got
            .iter()
            .zip(want)
            .fold(0.0f32, |m, (g, w)| m.max((g - w).abs()));
        assert!(
            err <= tol * scale,
            "{what}: error {err:e} > {tol} x {scale:e}"
        );
    }

    /// The bf16 passes compute the f32 passes' values to bf16's rounding: every input of a
    /// product rounded to 8 significant bits (a relative error of at most 2⁻⁹ each), the sums
    /// in `f32`. On the trainer's shapes (K = 25, 400 units, a shard of 128 rows and a whole
    /// minibatch of 256) and the test's small ones, every value is compared with the f32
    /// pass's, the error relative to the largest of those: the forward outputs (actions, the
    /// TD target) and the losses within 1 % (measured: at most 0.42 %), the gradients within
    /// 5 % (measured: the critics' at most 0.86 %, the actor's, through six rounded products,
    /// 1.3 % at the trainer's shapes and 3.6 % at the smallest).
    #[test]
    fn bf16_passes_equal_the_f32_passes_within_bf16_rounding() {
        const TOL: f32 = 0.01;
        const TOL_GRAD: f32 = 0.05;
        let rule = TargetRule {
            gamma: 0.99,
            noise_clip: 0.5,
            done_or_terminated: true,
        };
        let mut cases = cases(21, 9);
        for rows in [128, 256] {
            let layout = InputLayout::new(25.into(), true, true);
            cases.push(case_sized(layout, &[400, 400], rows, 10));
        }
        for c in &cases {
            let rows = c.obs.size()[0] as usize;
            let what = |s: &str| {
                let h = &c.dims.hidden;
                format!("{s} ({:?}, hidden {h:?}, {rows} rows)", c.layout)
            };
            let (cl, cg) = c.critic_pass(rows, false);
            let (hl, hg) = c.critic_pass(rows, true);
            assert_near(
                &to_vec(&hg),
                &to_vec(&cg),
                TOL_GRAD,
                &what("critic gradient"),
            );
            assert_near(&[hl as f32], &[cl as f32], TOL, &what("critic loss"));
            let (al, ag) = c.actor_pass(rows, false);
            let (hl, hg) = c.actor_pass(rows, true);
            assert_near(
                &to_vec(&hg),
                &to_vec(&ag),
                TOL_GRAD,
                &what("actor gradient"),
            );
            assert_near(&[hl as f32], &[al as f32], TOL, &what("actor loss"));
            let noise = wave(rows as i64, c.layout.action_dim() as i64, 2.1) * 0.3;
            let flags = wave(rows as i64, 1, 0.2).gt(0.3).to_kind(Kind::Float);
            let (out, y) = c.act_and_target((&noise, &flags), rule, false);
            let (hout, hy) = c.act_and_target((&noise, &flags), rule, true);
            assert_near(&hout, &out, TOL, &what("actions"));
            assert_near(&hy, &y, TOL, &what("TD target"));
            // Not the same bits: the products did run in bf16.
            assert!(hg != cg && hout != out, "{}", what("bf16 changed nothing"));
        }
    }

    #[test]
    fn buffers_start_on_a_cache_line_whatever_their_size() {
        let mut b: Aligned = Aligned::default();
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
