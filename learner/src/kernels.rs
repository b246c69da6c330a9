//! The fused Adam step over a flat parameter tensor: one loop over memory instead of a chain of
//! libtorch ops (eight passes), which sums the shards' gradients on the way and, on policy-delay
//! steps, also moves the target network towards the new parameters (Polyak averaging), split
//! over the update's shard threads.
//!
//! This module and [`crate::blas`] hold the trainer's only `unsafe` code: this one borrows a
//! tensor's memory as a Rust slice (for Adam and for the update's passes, [`with_memory`]).
//! [`Memory`] checks what makes that sound (a defined, contiguous, CPU, `f32` tensor) and that
//! no two slices of one call overlap; the caller guarantees that no libtorch op touches those
//! tensors while the pass runs, which holds because each pass runs between the update's phases.
//!
//! The arithmetic is PyTorch's in `f32` (`lerp`, `mul` + `addcmul`, `sqrt`, `addcdiv`), with
//! one rewrite that changes only the rounding: the bias correction `c₂ = sqrt(1 − β₂ᵗ)` is
//! multiplied through, `p ← p − (lr·c₂/(1−β₁ᵗ))·m / (sqrt(v) + εc₂)`, which saves a division per
//! element (a division and a square root are what the pass costs). Rust contracts nothing into
//! fused multiply-adds and `sqrt` and `/` are correctly rounded, so every instruction set gives
//! the same bits.
#![allow(unsafe_code)]

use std::sync::Mutex;

use tch::{Device, Kind, Tensor};

use crate::shards::{Shards, lock};

/// Elements per task boundary (a multiple of every vector width).
const ALIGN: usize = 64;

/// A tensor's memory, checked for use as a slice.
struct Memory {
    ptr: *mut f32,
    len: usize,
}

impl Memory {
    fn of(t: &Tensor, what: &str) -> Self {
        assert!(
            t.defined()
                && t.kind() == Kind::Float
                && t.device() == Device::Cpu
                && t.is_contiguous(),
            "{what}: kernels need a defined, contiguous CPU f32 tensor"
        );
        Self {
            ptr: t.data_ptr().cast::<f32>(),
            len: t.numel(),
        }
    }

    fn range(&self) -> (usize, usize) {
        let start = self.ptr as usize;
        (start, start + self.len * size_of::<f32>())
    }
}

/// Checks that the memories have one length and pairwise disjoint bytes.
fn check(mems: &[&Memory]) -> usize {
    let len = mems[0].len;
    for (i, a) in mems.iter().enumerate() {
        assert_eq!(a.len, len, "kernels need tensors of one length");
        for b in &mems[i + 1..] {
            let ((a0, a1), (b0, b1)) = (a.range(), b.range());
            assert!(a1 <= b0 || b1 <= a0, "kernels need disjoint tensors");
        }
    }
    len
}

/// The slices of `[lo, hi)` of each task, and the task count.
fn split(len: usize, tasks: usize) -> Vec<(usize, usize)> {
    let per = len.div_ceil(tasks).div_ceil(ALIGN) * ALIGN;
    (0..tasks)
        .map(|i| ((i * per).min(len), ((i + 1) * per).min(len)))
        .filter(|(lo, hi)| lo < hi)
        .collect()
}

/// The coefficients of one Adam step, computed in `f64` and rounded to `f32` as PyTorch passes
/// Python floats to its kernels.
#[derive(Clone, Copy, Debug)]
pub struct AdamStep {
    /// `1 − β₁` (the `lerp` weight).
    pub one_minus_beta1: f32,
    /// `β₂`.
    pub beta2: f32,
    /// `1 − β₂`.
    pub one_minus_beta2: f32,
    /// `ε·sqrt(1 − β₂ᵗ)`.
    pub eps_c2: f32,
    /// `−lr·sqrt(1 − β₂ᵗ) / (1 − β₁ᵗ)`.
    pub neg_step_c2: f32,
}

impl AdamStep {
    /// Step `t` (from 1) of Adam with these hyper-parameters.
    pub fn new(lr: f64, (beta1, beta2): (f64, f64), eps: f64, t: u64) -> Self {
        let t = t as i32;
        let c2 = (1.0 - beta2.powi(t)).sqrt();
        Self {
            one_minus_beta1: (1.0 - beta1) as f32,
            beta2: beta2 as f32,
            one_minus_beta2: (1.0 - beta2) as f32,
            eps_c2: (eps * c2) as f32,
            neg_step_c2: (-lr * c2 / (1.0 - beta1.powi(t))) as f32,
        }
    }
}

/// PyTorch's `lerp` in `f32`: `a + w(b − a)` for `|w| < ½`, else `b − (b − a)(1 − w)`.
#[inline(always)]
fn lerp(a: f32, b: f32, w: f32) -> f32 {
    if w.abs() < 0.5 {
        a + w * (b - a)
    } else {
        b - (b - a) * (1.0 - w)
    }
}

/// The slices one Adam task works on: parameters, moments, the target network's slice with the
/// Polyak weight τ when the step moves it, the gradients to sum, and the bf16 copies to refresh.
struct AdamSlices<'a> {
    p: &'a mut [f32],
    m: &'a mut [f32],
    v: &'a mut [f32],
    target: Option<(&'a mut [f32], f32)>,
    grads: Vec<&'a [f32]>,
    halves: Halves<'a>,
}

/// Where the Adam loop puts the bf16 copy of a value it has just computed: into a copy, or
/// nowhere (monomorphised, so that a loop without copies is the loop it was before them).
trait Half {
    fn put(&mut self, i: usize, v: f32);
}

struct NoHalf;

impl Half for NoHalf {
    #[inline(always)]
    fn put(&mut self, _: usize, _: f32) {}
}

impl Half for &mut [u16] {
    #[inline(always)]
    fn put(&mut self, i: usize, v: f32) {
        self[i] = crate::bf16::from_f32(v);
    }
}

/// One Adam step on a slice: `g = Σ grads` (in order), PyTorch's update, then the target's
/// `lerp` towards the new parameters, and the bf16 copies of both, element by element in the
/// same loop (the copies' bits are [`crate::bf16::convert`]'s of the new values).
#[inline(always)]
fn adam_body(c: AdamStep, s: AdamSlices<'_>) {
    let n = s.p.len();
    let (p, m, v) = (s.p, &mut s.m[..n], &mut s.v[..n]);
    let t = s.target.map(|(t, tau)| (&mut t[..n], tau));
    let rows = (p, m, v, t);
    let Halves { params, target } = s.halves;
    let (hp, ht) = (params.map(|h| &mut h[..n]), target.map(|h| &mut h[..n]));
    let grads = s.grads.as_slice();
    match (hp, ht) {
        (None, None) => adam_grads(c, rows, grads, NoHalf, NoHalf),
        (Some(hp), None) => adam_grads(c, rows, grads, hp, NoHalf),
        (None, Some(ht)) => adam_grads(c, rows, grads, NoHalf, ht),
        (Some(hp), Some(ht)) => adam_grads(c, rows, grads, hp, ht),
    }
}

/// [`adam_loop`] monomorphised per gradient count, so that each loop vectorises.
#[inline(always)]
fn adam_grads(c: AdamStep, rows: Rows<'_>, grads: &[&[f32]], hp: impl Half, ht: impl Half) {
    let n = rows.0.len();
    match grads {
        [g] => {
            let g = &g[..n];
            adam_loop(c, rows, |i| g[i], (hp, ht));
        }
        [g0, g1] => {
            let (g0, g1) = (&g0[..n], &g1[..n]);
            adam_loop(c, rows, |i| g0[i] + g1[i], (hp, ht));
        }
        gs => adam_loop(
            c,
            rows,
            |i| gs.iter().fold(0.0f32, |acc, g| acc + g[i]),
            (hp, ht),
        ),
    }
}

type Rows<'a> = (
    &'a mut [f32],
    &'a mut [f32],
    &'a mut [f32],
    Option<(&'a mut [f32], f32)>,
);

#[inline(always)]
fn adam_loop(
    c: AdamStep,
    (p, m, v, t): Rows<'_>,
    grad: impl Fn(usize) -> f32,
    (mut hp, mut ht): (impl Half, impl Half),
) {
    let n = p.len();
    match t {
        Some((t, tau)) => {
            for i in 0..n {
                p[i] = adam_one(c, p[i], &mut m[i], &mut v[i], grad(i));
                t[i] = lerp(t[i], p[i], tau);
                hp.put(i, p[i]);
                ht.put(i, t[i]);
            }
        }
        None => {
            for i in 0..n {
                p[i] = adam_one(c, p[i], &mut m[i], &mut v[i], grad(i));
                hp.put(i, p[i]);
            }
        }
    }
}

/// One element: returns the new parameter.
#[inline(always)]
fn adam_one(c: AdamStep, p: f32, m: &mut f32, v: &mut f32, g: f32) -> f32 {
    *m = lerp(*m, g, c.one_minus_beta1);
    *v = *v * c.beta2 + c.one_minus_beta2 * g * g;
    p + c.neg_step_c2 * *m / (v.sqrt() + c.eps_c2)
}

fn adam_slice(c: AdamStep, s: AdamSlices<'_>) {
    simd(
        #[inline(always)]
        move || adam_body(c, s),
    );
}

/// The vector extensions [`simd`] chooses from, narrowest first.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Simd {
    /// The target's baseline (SSE2 on x86-64).
    Baseline,
    /// AVX2.
    Avx2,
    /// AVX-512 (F and VL).
    Avx512,
}

impl Simd {
    /// Whether this CPU has the extension.
    pub fn available(self) -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            match self {
                Self::Baseline => true,
                Self::Avx2 => std::arch::is_x86_feature_detected!("avx2"),
                Self::Avx512 => {
                    std::arch::is_x86_feature_detected!("avx512f")
                        && std::arch::is_x86_feature_detected!("avx512vl")
                }
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            self == Self::Baseline
        }
    }
}

thread_local! {
    static SIMD_LIMIT: std::cell::Cell<Simd> = const { std::cell::Cell::new(Simd::Avx512) };
}

/// Caps the extension [`simd`] uses on this thread (by default the widest the CPU has) and
/// returns the previous cap: the tests run each variant this way.
pub fn limit_simd(s: Simd) -> Simd {
    SIMD_LIMIT.with(|c| c.replace(s))
}

/// Runs `f` compiled for the widest vector extension the CPU has, up to this thread's
/// [`limit_simd`] (AVX-512, AVX2, or the baseline): Adam's pass and the update's elementwise
/// loops ([`crate::passes`]), which the baseline target runs four lanes wide. Only the instructions
/// change, not the arithmetic: Rust contracts no `a·b + c` into a fused multiply-add and
/// reorders no floating-point sum, so every variant computes the same bits (tested). `f` and
/// what it calls must be inlined into it to be compiled so (an `#[inline(always)]` closure
/// calling `#[inline(always)]` functions).
#[inline(always)]
pub fn simd<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        let limit = SIMD_LIMIT.with(std::cell::Cell::get);
        if limit >= Simd::Avx512 && Simd::Avx512.available() {
            // SAFETY: the CPU has the features the function is compiled for.
            return unsafe { simd_avx512(f) };
        }
        if limit >= Simd::Avx2 && Simd::Avx2.available() {
            // SAFETY: as above.
            return unsafe { simd_avx2(f) };
        }
    }
    f()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl")]
fn simd_avx512<R>(f: impl FnOnce() -> R) -> R {
    f()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn simd_avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
}

/// A pointer that may cross to a shard thread (each task touches its own range only).
#[derive(Clone, Copy)]
struct Ptr(*mut f32);
// SAFETY: the tasks of one pass write disjoint ranges, and the pass ends (the scope joins) before
// the tensors are used again.
unsafe impl Send for Ptr {}
unsafe impl Sync for Ptr {}

impl Ptr {
    /// # Safety
    /// `[lo, hi)` lies in the memory, and nothing else accesses it while the slice lives.
    unsafe fn slice<'a>(self, lo: usize, hi: usize) -> &'a mut [f32] {
        // SAFETY: per the function's contract.
        unsafe { std::slice::from_raw_parts_mut(self.0.add(lo), hi - lo) }
    }

    /// # Safety
    /// `[lo, hi)` lies in the memory, and nothing writes it while the slice lives.
    unsafe fn slice_ref<'a>(self, lo: usize, hi: usize) -> &'a [f32] {
        // SAFETY: per the function's contract.
        unsafe { std::slice::from_raw_parts(self.0.add(lo), hi - lo) }
    }
}

/// The bf16 copies an Adam pass refreshes from the values it writes, each task its own range
/// while it is still in cache: the parameters' and the target's (for the `bf16` precision's
/// products; [`crate::bf16::convert`]'s rounding, so the bits of a separate conversion after the
/// pass).
#[derive(Debug, Default)]
pub struct Halves<'a> {
    /// The parameters' bf16 copy.
    pub params: Option<&'a mut [u16]>,
    /// The target's bf16 copy (only with a target).
    pub target: Option<&'a mut [u16]>,
}

impl Halves<'_> {
    /// Panics unless each copy holds `len` values, and there is a target's copy only with a
    /// target.
    fn check(&self, len: usize, has_target: bool) {
        let fits = |h: &Option<&mut [u16]>| h.as_ref().is_none_or(|h| h.len() == len);
        assert!(
            fits(&self.params) && fits(&self.target),
            "a bf16 copy of another length"
        );
        assert!(
            self.target.is_none() || has_target,
            "a target's bf16 copy without a target"
        );
    }
}

/// One Adam step on `params` with moments `m`, `v` from the sum of `grads` (in order), split
/// over the shard threads; with `target` `(t, τ)`, also `t ← lerp(t, params, τ)` (PyTorch's
/// `lerp_`) with the new parameters; then the bf16 copies in `halves` of the new values. Panics
/// unless all are contiguous CPU `f32` tensors of one length with disjoint memory, or a bf16
/// copy's length is another (or it is the target's and there is no target).
///
/// # Safety
///
/// `params` (and the target) are written through shared handles: during the call nothing may
/// read or write their memory, or write the gradients', through any other handle (as for
/// [`with_memory`]).
pub unsafe fn adam(
    shards: &Shards,
    c: AdamStep,
    (params, m, v): (&Tensor, &mut Tensor, &mut Tensor),
    grads: &[Tensor],
    target: Option<(&mut Tensor, f64)>,
    halves: Halves<'_>,
) {
    let mut mems = vec![
        Memory::of(params, "params"),
        Memory::of(m, "adam.m"),
        Memory::of(v, "adam.v"),
    ];
    let tau = target.map(|(t, tau)| {
        mems.push(Memory::of(t, "target"));
        tau as f32
    });
    let first_grad = mems.len();
    mems.extend(grads.iter().map(|g| Memory::of(g, "gradient")));
    let len = check(&mems.iter().collect::<Vec<_>>());
    halves.check(len, tau.is_some());
    let ptrs: Vec<Ptr> = mems.iter().map(|m| Ptr(m.ptr)).collect();
    let ranges = split(len, shards.len());
    let (hp, ht) = (
        chunks(halves.params, &ranges),
        chunks(halves.target, &ranges),
    );
    shards.for_ranges(&ranges, &|lo, hi| {
        let task = ranges
            .iter()
            .position(|r| r.0 == lo)
            .expect("a task's range");
        // SAFETY: the memories are checked and disjoint, each task gets its own [lo, hi), and
        // the gradients are only read.
        let s = unsafe {
            AdamSlices {
                p: ptrs[0].slice(lo, hi),
                m: ptrs[1].slice(lo, hi),
                v: ptrs[2].slice(lo, hi),
                target: tau.map(|tau| (ptrs[3].slice(lo, hi), tau)),
                grads: ptrs[first_grad..]
                    .iter()
                    .map(|g| g.slice_ref(lo, hi))
                    .collect(),
                halves: Halves {
                    params: lock(&hp[task]).take(),
                    target: lock(&ht[task]).take(),
                },
            }
        };
        adam_slice(c, s);
    });
}

/// Each task's range of a bf16 copy (checked to cover them: [`Halves::check`]), for the task
/// that owns the range to take.
fn chunks<'a>(
    h: Option<&'a mut [u16]>,
    ranges: &[(usize, usize)],
) -> Vec<Mutex<Option<&'a mut [u16]>>> {
    let Some(mut h) = h else {
        return ranges.iter().map(|_| Mutex::new(None)).collect();
    };
    let mut out = Vec::with_capacity(ranges.len());
    let mut start = 0;
    for &(lo, hi) in ranges {
        let (_, rest) = std::mem::take(&mut h).split_at_mut(lo - start);
        let (mine, rest) = rest.split_at_mut(hi - lo);
        out.push(Mutex::new(Some(mine)));
        (h, start) = (rest, hi);
    }
    out
}

/// One Adam step on slices on the calling thread: [`adam`]'s arithmetic, for a parameter range
/// whose gradient one thread holds whole, with the bf16 copies in `halves` refreshed in the same
/// loop. Panics unless all slices have one length, or with a target's copy and no target.
pub fn adam_step(
    c: AdamStep,
    (p, m, v): (&mut [f32], &mut [f32], &mut [f32]),
    grads: &[&[f32]],
    target: Option<(&mut [f32], f32)>,
    halves: Halves<'_>,
) {
    let n = p.len();
    assert!(
        m.len() == n
            && v.len() == n
            && grads.iter().all(|g| g.len() == n)
            && target.as_ref().is_none_or(|(t, _)| t.len() == n),
        "kernels need slices of one length"
    );
    halves.check(n, target.is_some());
    adam_slice(
        c,
        AdamSlices {
            p,
            m,
            v,
            target,
            grads: grads.to_vec(),
            halves,
        },
    );
}

/// Lends the memory of `reads` (shared) and `writes` (unique) as slices for the duration of `f`,
/// for the update's passes ([`crate::passes`]). Panics unless every tensor is defined,
/// contiguous, CPU and `f32`, and every write is disjoint from every other tensor (reads may
/// share memory).
///
/// # Safety
///
/// A `Tensor` is a shared handle: other handles (shallow clones, views) may reach the same
/// memory. While `f` runs, nothing may write any
/// of these tensors' memory through another handle, or read a written one's, on this thread or
/// another: no libtorch op on them, and no other `with_memory` or [`adam`] over them.
pub unsafe fn with_memory<R>(
    reads: &[&Tensor],
    writes: &[&Tensor],
    f: impl FnOnce(&[&[f32]], Vec<&mut [f32]>) -> R,
) -> R {
    let r: Vec<Memory> = reads.iter().map(|t| Memory::of(t, "read")).collect();
    let w: Vec<Memory> = writes.iter().map(|t| Memory::of(t, "write")).collect();
    for (i, a) in w.iter().enumerate() {
        for b in w[i + 1..].iter().chain(&r) {
            let ((a0, a1), (b0, b1)) = (a.range(), b.range());
            assert!(a1 <= b0 || b1 <= a0, "kernels need disjoint tensors");
        }
    }
    // SAFETY: each memory is a live tensor's (checked above; the tensors outlive `f` because
    // the caller's borrows of them do), writes overlap nothing else, and per the function's
    // contract nothing else touches them meanwhile.
    let (r, w) = unsafe {
        (
            r.iter()
                .map(|m| {
                    if m.len == 0 {
                        &[][..]
                    } else {
                        Ptr(m.ptr).slice_ref(0, m.len)
                    }
                })
                .collect::<Vec<_>>(),
            w.iter()
                .map(|m| {
                    if m.len == 0 {
                        &mut [][..]
                    } else {
                        Ptr(m.ptr).slice(0, m.len)
                    }
                })
                .collect::<Vec<_>>(),
        )
    };
    f(&r, w)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_covers_the_range_once_in_aligned_pieces() {
        for (len, tasks) in [(0, 2), (1, 2), (100, 1), (1000, 3), (404_000, 2), (65, 8)] {
            let r = split(len, tasks);
            let mut next = 0;
            for &(lo, hi) in &r {
                assert_eq!(lo, next);
                assert!(lo % ALIGN == 0 && hi > lo);
                next = hi;
            }
            assert_eq!(next, len);
            assert!(r.len() <= tasks);
        }
    }

    /// A parameter's gradient goes to zero after one step: its first moment decays by β₁ per
    /// step into the subnormals (after some 800 steps), unless the update flushes them to zero.
    #[test]
    fn adam_moments_decay_through_the_subnormals_only_when_not_flushed() {
        let n = 64;
        let (one, zero) = (vec![1.0f32; n], vec![0.0f32; n]);
        let state = || (vec![0.5f32; n], vec![0.0f32; n], vec![0.0f32; n]);
        let (mut plain, mut flushed) = (state(), state());
        let mut first_subnormal = None;
        for t in 1..=2000u64 {
            let g: &[f32] = if t == 1 { &one } else { &zero };
            let c = AdamStep::new(1e-4, (0.9, 0.999), 1e-8, t);
            for (s, flush) in [(&mut plain, false), (&mut flushed, true)] {
                let _mode = crate::fpenv::Flush::set(flush);
                adam_step(
                    c,
                    (&mut s.0, &mut s.1, &mut s.2),
                    &[g],
                    None,
                    Halves::default(),
                );
            }
            if plain.1[0].is_subnormal() {
                first_subnormal.get_or_insert(t);
            }
            let subnormal = |x: &Vec<f32>| x.iter().any(|x| x.is_subnormal());
            assert!(!subnormal(&flushed.1) && !subnormal(&flushed.2), "step {t}");
            // Far from the subnormals both modes compute the same bits (flushed, the moment
            // stops decaying once its step would be subnormal: a normal value, then constant).
            if t <= 700 {
                assert_eq!(plain, flushed, "step {t}");
            }
        }
        let t = first_subnormal.expect("the moment reaches the subnormals");
        assert!((700..1000).contains(&t), "first subnormal at step {t}");
        // What those tiny moments still move is far below the parameter's rounding.
        assert_eq!(plain.0, flushed.0);
    }

    #[test]
    fn every_instruction_set_and_code_path_gives_the_same_bits() {
        let n = 1000;
        let f = |i: usize, s: f32| (i as f32 * s).sin() * 3.0;
        let c = AdamStep::new(0.01, (0.9, 0.999), 1e-8, 3);
        let g0: Vec<f32> = (0..n).map(|i| f(i, 0.7)).collect();
        let g1: Vec<f32> = (0..n).map(|i| f(i, 1.3)).collect();
        let zero = vec![0.0f32; n];
        type Run<'a> = &'a dyn Fn(AdamSlices<'_>);
        // With `copies` (which of the two bf16 copies to refresh in the loop), also the copies,
        // which must be the conversion of the values the step wrote.
        let run = |grads: Vec<&[f32]>, body: Run, copies: (bool, bool)| {
            let mut p: Vec<f32> = (0..n).map(|i| f(i, 0.1)).collect();
            let mut m: Vec<f32> = (0..n).map(|i| f(i, 0.2) * 0.1).collect();
            let mut v: Vec<f32> = (0..n).map(|i| f(i, 0.3).abs() * 0.01).collect();
            let mut t: Vec<f32> = (0..n).map(|i| f(i, 0.4)).collect();
            let (mut hp, mut ht) = (vec![0u16; n], vec![0u16; n]);
            v[3] = 0.0;
            let s = AdamSlices {
                p: &mut p,
                m: &mut m,
                v: &mut v,
                target: Some((&mut t, 0.005)),
                grads,
                halves: Halves {
                    params: copies.0.then_some(&mut hp[..]),
                    target: copies.1.then_some(&mut ht[..]),
                },
            };
            body(s);
            let converted = |x: &[f32]| {
                let mut h = vec![0u16; n];
                crate::bf16::convert(x, &mut h);
                h
            };
            assert!(!copies.0 || hp == converted(&p), "the parameters' copy");
            assert!(!copies.1 || ht == converted(&t), "the target's copy");
            (p, m, v, t)
        };
        let none = (false, false);
        let plain = run(vec![&g0, &g1], &|s| adam_body(c, s), none);
        for copies in [none, (true, false), (false, true), (true, true)] {
            assert_eq!(plain, run(vec![&g0, &g1], &|s| adam_slice(c, s), copies));
            // The general loops (three gradients) agree with the two-gradient one.
            let three = vec![&g0[..], &g1, &zero];
            assert_eq!(plain, run(three.clone(), &|s| adam_body(c, s), copies));
            assert_eq!(plain, run(three, &|s| adam_slice(c, s), copies));
        }
    }

    #[test]
    #[should_panic(expected = "disjoint")]
    fn overlapping_tensors_are_refused() {
        let (shards, c) = (Shards::new(1), AdamStep::new(0.1, (0.9, 0.999), 1e-8, 1));
        let zeros = || Tensor::zeros([8], (Kind::Float, Device::Cpu));
        let (p, mut m, mut v) = (zeros(), zeros(), zeros());
        let mut target = p.shallow_clone();
        // SAFETY: no other handle is used during the call, which refuses the overlap (the
        // target aliases the parameters) before it touches any memory.
        unsafe {
            adam(
                &shards,
                c,
                (&p, &mut m, &mut v),
                &[zeros()],
                Some((&mut target, 0.5)),
                Halves::default(),
            );
        }
    }

    #[test]
    #[should_panic(expected = "contiguous CPU f32")]
    fn other_kinds_are_refused() {
        let (shards, c) = (Shards::new(1), AdamStep::new(0.1, (0.9, 0.999), 1e-8, 1));
        let zeros = || Tensor::zeros([8], (Kind::Double, Device::Cpu));
        let (p, mut m, mut v) = (zeros(), zeros(), zeros());
        // SAFETY: the tensors are this test's alone, and refused before any access.
        unsafe {
            adam(
                &shards,
                c,
                (&p, &mut m, &mut v),
                &[zeros()],
                None,
                Halves::default(),
            )
        };
    }
}
