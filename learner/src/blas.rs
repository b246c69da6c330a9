//! Matrix products by the BLAS that libtorch carries (MKL, exported by `libtorch_cpu`), called on
//! Rust slices: the update's passes ([`crate::passes`]) run on their own buffers and need neither
//! a tensor per product nor libtorch's dispatch around it. Two products: single precision
//! ([`gemm`], MKL's `sgemm_`), and bf16 operands with `f32` accumulation and output
//! ([`gemm_bf16`], MKL's `cblas_gemm_bf16bf16f32`, which runs on the AMX tiles or the
//! `avx512_bf16` dot products where the CPU has them).
//!
//! Matrices are row-major. Both products check that every slice covers the elements the product
//! reads or writes before handing raw pointers to the BLAS, which is what makes the call sound.
#![allow(unsafe_code)]

use std::ffi::c_char;

/// The Fortran BLAS `sgemm` (column-major, LP64 integers).
type Sgemm = unsafe extern "C" fn(
    transa: *const c_char,
    transb: *const c_char,
    m: *const i32,
    n: *const i32,
    k: *const i32,
    alpha: *const f32,
    a: *const f32,
    lda: *const i32,
    b: *const f32,
    ldb: *const i32,
    beta: *const f32,
    c: *mut f32,
    ldc: *const i32,
);

/// MKL's mixed-precision product: `C ← α·op(A)·op(B) + β·C` with bf16 `A` and `B` (as their bit
/// patterns) and `f32` `C`, accumulated in `f32`. CBLAS enums as C `int`s, LP64 integers.
type GemmBf16 = unsafe extern "C" fn(
    layout: i32,
    transa: i32,
    transb: i32,
    m: i32,
    n: i32,
    k: i32,
    alpha: f32,
    a: *const u16,
    lda: i32,
    b: *const u16,
    ldb: i32,
    beta: f32,
    c: *mut f32,
    ldc: i32,
);

/// MKL's thread count for the calling thread only (0: back to the global setting); returns the
/// previous local value. The C interface: the lower-case symbol is Fortran's, which takes its
/// argument by reference.
type SetNumThreadsLocal = unsafe extern "C" fn(nt: i32) -> i32;

/// The threads MKL would use for a call on the calling thread.
type GetMaxThreads = unsafe extern "C" fn() -> i32;

/// The BLAS entry points, looked up by name in the process (libtorch_cpu, which the trainer
/// links, exports its MKL's) rather than linked: a libtorch without one of them then fails with a
/// message naming it ([`check`]) instead of the loader refusing the program.
struct Symbols {
    sgemm: Option<Sgemm>,
    gemm_bf16: Option<GemmBf16>,
    set_local: Option<SetNumThreadsLocal>,
    max_threads: Option<GetMaxThreads>,
}

/// The address of `name` among the process's loaded libraries, if any exports it.
fn lookup(name: &std::ffi::CStr) -> Option<std::ptr::NonNull<std::ffi::c_void>> {
    // SAFETY: dlsym reads the NUL-terminated name and searches the loaded objects; it writes
    // nothing we hold.
    std::ptr::NonNull::new(unsafe { libc::dlsym(libc::RTLD_DEFAULT, name.as_ptr()) })
}

fn symbols() -> &'static Symbols {
    static SYMBOLS: std::sync::OnceLock<Symbols> = std::sync::OnceLock::new();
    SYMBOLS.get_or_init(|| {
        // SAFETY: each symbol, where present, is the MKL function of that name, whose C signature
        // the type it is cast to spells out (MKL's LP64 interface, the one libtorch links).
        unsafe {
            Symbols {
                sgemm: lookup(c"sgemm_").map(|p| std::mem::transmute::<_, Sgemm>(p.as_ptr())),
                gemm_bf16: lookup(c"cblas_gemm_bf16bf16f32")
                    .map(|p| std::mem::transmute::<_, GemmBf16>(p.as_ptr())),
                set_local: lookup(c"MKL_Set_Num_Threads_Local")
                    .map(|p| std::mem::transmute::<_, SetNumThreadsLocal>(p.as_ptr())),
                max_threads: lookup(c"MKL_Get_Max_Threads")
                    .map(|p| std::mem::transmute::<_, GetMaxThreads>(p.as_ptr())),
            }
        }
    })
}

/// Whether the BLAS the learner needs is in the process and takes the integers it is called with:
/// `sgemm_` and MKL's two thread settings always, `cblas_gemm_bf16bf16f32` for bf16 products (the
/// error names every missing symbol), `sgemm_` with LP64 (32-bit) integers ([`probe_lp64`]), and
/// the bf16 product computing a known one right.
pub fn check(bf16: bool) -> Result<(), String> {
    let s = symbols();
    let mut missing = Vec::new();
    for (name, there) in [
        ("sgemm_", s.sgemm.is_some()),
        ("MKL_Set_Num_Threads_Local", s.set_local.is_some()),
        ("MKL_Get_Max_Threads", s.max_threads.is_some()),
        ("cblas_gemm_bf16bf16f32", !bf16 || s.gemm_bf16.is_some()),
    ] {
        if !there {
            missing.push(name);
        }
    }
    if !missing.is_empty() {
        return Err(missing_message(&missing));
    }
    probe_lp64(need(s.sgemm, "sgemm_"))?;
    if bf16 {
        probe_bf16()?;
    }
    Ok(())
}

/// An integer argument stored in 64 bits: `[low, high]` as two `i32`s, aligned for an `i64`.
/// An LP64 BLAS reads the first `i32`; an ILP64 one reads all 64 bits.
#[repr(C, align(8))]
struct Int64Slot([i32; 2]);

/// Whether `sgemm` takes LP64 (32-bit) integers, as every call here passes them: a 2 × 2 product
/// whose `m` is stored with its high word set and whose `lda` is 2. Read as 32 bits (LP64), `m` is
/// 2 and the product comes out right; read as 64 bits (ILP64, on this little-endian target),
/// `m` exceeds `lda`, the BLAS refuses the call as invalid and `C` keeps its marker.
fn probe_lp64(sgemm: Sgemm) -> Result<(), String> {
    let two = Int64Slot([2, 0]);
    let m = Int64Slot([2, 1]);
    let no = b'N' as c_char;
    // Column-major A = [[1, 2], [3, 4]] and B = [[5, 6], [7, 8]] (rows), so C = A·B.
    let a = [1.0f32, 3.0, 2.0, 4.0];
    let b = [5.0f32, 7.0, 6.0, 8.0];
    let mut c = [-1.0f32; 4];
    let (alpha, beta) = (1.0f32, 0.0f32);
    // SAFETY: the operands are 2 × 2 with leading dimension 2 for an LP64 BLAS; an ILP64 one
    // reads each integer from its 8-byte slot, finds m > lda and returns without touching C.
    unsafe {
        sgemm(
            &no,
            &no,
            m.0.as_ptr(),
            two.0.as_ptr(),
            two.0.as_ptr(),
            &alpha,
            a.as_ptr(),
            two.0.as_ptr(),
            b.as_ptr(),
            two.0.as_ptr(),
            &beta,
            c.as_mut_ptr(),
            two.0.as_ptr(),
        );
    }
    if c == [19.0, 43.0, 22.0, 50.0] {
        Ok(())
    } else {
        Err(format!(
            "the BLAS's sgemm_ does not take LP64 (32-bit) integers, the interface the learner calls (a known 2 × 2 product gave {c:?}): it needs the LP64 MKL that PyTorch's x86-64 wheels build into libtorch_cpu (scripts/setup.sh installs it)"
        ))
    }
}

/// Whether `cblas_gemm_bf16bf16f32` computes a known product of small integers (exact in bf16).
fn probe_bf16() -> Result<(), String> {
    let bf = |v: &[f32]| -> Vec<u16> { v.iter().map(|x| (x.to_bits() >> 16) as u16).collect() };
    let (a, b) = (bf(&[1.0, 2.0, 3.0, 4.0]), bf(&[5.0, 6.0, 7.0, 8.0]));
    let mut c = [-1.0f32; 4];
    gemm_bf16(
        2,
        2,
        2,
        1.0,
        Mat::new(&a, 2),
        Mat::new(&b, 2),
        0.0,
        &mut c,
        2,
    );
    if c == [19.0, 22.0, 43.0, 50.0] {
        Ok(())
    } else {
        Err(format!(
            "the BLAS's cblas_gemm_bf16bf16f32 computed a known 2 × 2 product as {c:?}: it is not the LP64 MKL the learner assumes (scripts/setup.sh installs it)"
        ))
    }
}

fn missing_message(missing: &[&str]) -> String {
    format!(
        "the BLAS in this process lacks {}: the learner calls the MKL that PyTorch's x86-64 wheels build into libtorch_cpu (scripts/setup.sh installs it; another libtorch, or LIBTORCH pointing elsewhere, may not carry it)",
        missing.join(", ")
    )
}

/// The symbol, or a panic naming it (every command checks the BLAS at start, [`check`]).
fn need<T>(f: Option<T>, name: &str) -> T {
    f.unwrap_or_else(|| panic!("{}", missing_message(&[name])))
}

/// Sets the threads the BLAS uses for products called from this thread only (0: the process-wide
/// setting again) and returns the previous local value, for [`set_local_threads`] to restore.
pub fn set_local_threads(n: usize) -> usize {
    let n = i32::try_from(n).unwrap_or(i32::MAX);
    // SAFETY: MKL's thread setting takes an integer and touches only MKL's thread-local state.
    let prev = unsafe { need(symbols().set_local, "MKL_Set_Num_Threads_Local")(n) };
    usize::try_from(prev).unwrap_or(0)
}

/// The threads the BLAS would use for a product called from this thread.
pub fn local_threads() -> usize {
    // SAFETY: a query of MKL's thread setting, no arguments.
    usize::try_from(unsafe { need(symbols().max_threads, "MKL_Get_Max_Threads")() }).unwrap_or(1)
}

/// A row-major matrix operand: its elements (`f32`, or bf16 bit patterns as `u16`), leading
/// dimension (row stride) and whether the product uses its transpose.
#[derive(Debug)]
pub struct Mat<'a, T = f32> {
    /// The elements, from the matrix's first one.
    pub data: &'a [T],
    /// Row stride.
    pub ld: usize,
    /// Use the transpose.
    pub t: bool,
}

impl<T> Clone for Mat<'_, T> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<T> Copy for Mat<'_, T> {}

impl<'a, T> Mat<'a, T> {
    /// `data` as a matrix with row stride `ld`.
    pub fn new(data: &'a [T], ld: usize) -> Self {
        Self { data, ld, t: false }
    }

    /// The transpose.
    pub fn t(self) -> Self {
        Self { t: !self.t, ..self }
    }

    /// Checks that the stored matrix behind an operand of `rows × cols` (after the transpose)
    /// lies in `data`.
    fn check(&self, rows: usize, cols: usize, what: &str) {
        let (r, c) = if self.t { (cols, rows) } else { (rows, cols) };
        assert!(
            self.ld >= c.max(1),
            "{what}: row stride {} < {c} columns",
            self.ld
        );
        if r > 0 && c > 0 {
            let need = (r - 1) * self.ld + c;
            assert!(
                self.data.len() >= need,
                "{what}: {} elements < {need}",
                self.data.len()
            );
        }
    }
}

fn int(v: usize, what: &str) -> i32 {
    i32::try_from(v).unwrap_or_else(|_| panic!("{what} = {v} exceeds the BLAS's 32-bit range"))
}

/// Checks a product's operands (see [`Mat::check`]) and `C`; false when the product is empty.
fn checked<T>(
    (m, n, k): (usize, usize, usize),
    a: Mat<'_, T>,
    b: Mat<'_, T>,
    (c, ldc): (&[f32], usize),
) -> bool {
    if m == 0 || n == 0 {
        return false;
    }
    a.check(m, k, "gemm A");
    b.check(k, n, "gemm B");
    assert!(ldc >= n, "gemm C: row stride {ldc} < {n} columns");
    assert!(
        c.len() >= (m - 1) * ldc + n,
        "gemm C: {} elements < {}",
        c.len(),
        (m - 1) * ldc + n
    );
    true
}

/// `C ← α·op(A)·op(B) + β·C` for row-major `C` of `m × n` with row stride `ldc`, `op(A)` of
/// `m × k` and `op(B)` of `k × n`. With `β = 0`, `C` is only written (its old values, even NaN,
/// do not matter).
#[allow(clippy::too_many_arguments)]
pub fn gemm(
    m: usize,
    n: usize,
    k: usize,
    alpha: f32,
    a: Mat<'_>,
    b: Mat<'_>,
    beta: f32,
    c: &mut [f32],
    ldc: usize,
) {
    if !checked((m, n, k), a, b, (c, ldc)) {
        return;
    }
    // Row-major C = op(A)·op(B) is column-major Cᵀ = op(B)ᵀ·op(A)ᵀ: the BLAS's first operand is
    // B, with the roles of m and n swapped.
    let tr = |t: bool| if t { b'T' as c_char } else { b'N' as c_char };
    let (ta, tb) = (tr(b.t), tr(a.t));
    let (mm, nn, kk) = (int(n, "n"), int(m, "m"), int(k.max(1), "k"));
    let (lda, ldb, ldc) = (int(b.ld, "ldb"), int(a.ld, "lda"), int(ldc, "ldc"));
    let alpha = if k == 0 { 0.0 } else { alpha };
    // SAFETY: every operand's accessed elements lie in its slice (checked above), C is a unique
    // borrow, and sgemm_ reads its scalar arguments through the pointers only during the call.
    let sgemm = need(symbols().sgemm, "sgemm_");
    unsafe {
        sgemm(
            &ta,
            &tb,
            &mm,
            &nn,
            &kk,
            &alpha,
            b.data.as_ptr(),
            &lda,
            a.data.as_ptr(),
            &ldb,
            &beta,
            c.as_mut_ptr(),
            &ldc,
        );
    }
}

/// [`gemm`] with bf16 operands (bit patterns, see [`crate::bf16`]): each product of two bf16
/// values is exact in `f32`, and the sums are accumulated in `f32`.
#[allow(clippy::too_many_arguments)]
pub fn gemm_bf16(
    m: usize,
    n: usize,
    k: usize,
    alpha: f32,
    a: Mat<'_, u16>,
    b: Mat<'_, u16>,
    beta: f32,
    c: &mut [f32],
    ldc: usize,
) {
    if !checked((m, n, k), a, b, (c, ldc)) {
        return;
    }
    const ROW_MAJOR: i32 = 101;
    let tr = |t: bool| if t { 112 } else { 111 };
    let alpha = if k == 0 { 0.0 } else { alpha };
    // SAFETY: every operand's accessed elements lie in its slice (checked above) and C is a
    // unique borrow; the call reads and writes nothing else.
    let gemm = need(symbols().gemm_bf16, "cblas_gemm_bf16bf16f32");
    unsafe {
        gemm(
            ROW_MAJOR,
            tr(a.t),
            tr(b.t),
            int(m, "m"),
            int(n, "n"),
            int(k.max(1), "k"),
            alpha,
            a.data.as_ptr(),
            int(a.ld, "lda"),
            b.data.as_ptr(),
            int(b.ld, "ldb"),
            beta,
            c.as_mut_ptr(),
            int(ldc, "ldc"),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Tensor;

    #[test]
    fn the_blas_symbols_are_found_and_a_missing_one_is_named() {
        assert_eq!(check(false), Ok(()));
        assert_eq!(lookup(c"uavdc_no_such_blas_symbol"), None);
        let e = missing_message(&["cblas_gemm_bf16bf16f32"]);
        assert!(
            e.contains("lacks cblas_gemm_bf16bf16f32") && e.contains("setup.sh"),
            "{e}"
        );
    }

    /// A column-major sgemm over LP64 integers (no transposes), like the real one.
    unsafe extern "C" fn lp64_sgemm(
        _ta: *const c_char,
        _tb: *const c_char,
        m: *const i32,
        n: *const i32,
        k: *const i32,
        alpha: *const f32,
        a: *const f32,
        lda: *const i32,
        b: *const f32,
        ldb: *const i32,
        beta: *const f32,
        c: *mut f32,
        ldc: *const i32,
    ) {
        // SAFETY: the probe's arguments, read as the LP64 interface defines them.
        unsafe {
            let (m, n, k) = (*m as usize, *n as usize, *k as usize);
            let (lda, ldb, ldc) = (*lda as usize, *ldb as usize, *ldc as usize);
            for j in 0..n {
                for i in 0..m {
                    let dot: f32 = (0..k)
                        .map(|l| *a.add(i + l * lda) * *b.add(l + j * ldb))
                        .sum();
                    let out = c.add(i + j * ldc);
                    *out = *alpha * dot + *beta * if *beta == 0.0 { 0.0 } else { *out };
                }
            }
        }
    }

    /// What an ILP64 sgemm does with the probe: each integer read as 64 bits, and a call with
    /// `m > lda` refused as invalid (the reference BLAS's parameter check) without touching C.
    unsafe extern "C" fn ilp64_sgemm(
        _ta: *const c_char,
        _tb: *const c_char,
        m: *const i32,
        _n: *const i32,
        _k: *const i32,
        _alpha: *const f32,
        _a: *const f32,
        lda: *const i32,
        _b: *const f32,
        _ldb: *const i32,
        _beta: *const f32,
        c: *mut f32,
        _ldc: *const i32,
    ) {
        // SAFETY: the probe stores every integer in an 8-byte, 8-aligned slot.
        let (m, lda) = unsafe { (*m.cast::<i64>(), *lda.cast::<i64>()) };
        if m > lda.max(1) {
            return;
        }
        // SAFETY: not reached by the probe; a valid call would write C.
        unsafe { *c = f32::NAN };
    }

    #[test]
    fn the_probe_tells_an_lp64_blas_from_an_ilp64_one() {
        assert_eq!(probe_lp64(lp64_sgemm), Ok(()));
        let e = probe_lp64(ilp64_sgemm).unwrap_err();
        assert!(
            e.contains("LP64") && e.contains("[-1.0, -1.0, -1.0, -1.0]"),
            "{e}"
        );
        // The BLAS in this process (libtorch's MKL) passes both probes.
        assert_eq!(probe_lp64(need(symbols().sgemm, "sgemm_")), Ok(()));
        if symbols().gemm_bf16.is_some() {
            assert_eq!(probe_bf16(), Ok(()));
        }
    }

    fn vals(n: usize, s: f32) -> Vec<f32> {
        (0..n).map(|i| ((i as f32) * s).sin()).collect()
    }

    #[test]
    fn products_match_libtorch_in_every_orientation() {
        let (m, n, k) = (5, 7, 3);
        for (ta, tb) in [(false, false), (true, false), (false, true), (true, true)] {
            let a = vals(m * k, 0.3);
            let b = vals(k * n, 0.7);
            let ta_ = |t: Tensor, r: i64, c: i64, tr: bool| {
                if tr {
                    t.view([c, r]).tr()
                } else {
                    t.view([r, c])
                }
            };
            let want = ta_(Tensor::from_slice(&a), m as i64, k as i64, ta).mm(&ta_(
                Tensor::from_slice(&b),
                k as i64,
                n as i64,
                tb,
            ));
            // C with a wider row stride and a β term.
            let ldc = n + 2;
            let mut c = vec![1.0f32; m * ldc];
            let am = Mat {
                data: &a,
                ld: if ta { m } else { k },
                t: ta,
            };
            let bm = Mat {
                data: &b,
                ld: if tb { k } else { n },
                t: tb,
            };
            gemm(m, n, k, 2.0, am, bm, 0.5, &mut c, ldc);
            let want = crate::nets::to_vec(&(want * 2.0 + 0.5));
            for i in 0..m {
                for j in 0..n {
                    let (g, w) = (c[i * ldc + j], want[i * n + j]);
                    assert!((g - w).abs() < 1e-5, "{ta} {tb} ({i},{j}): {g} vs {w}");
                }
                assert_eq!(&c[i * ldc + n..(i + 1) * ldc], &[1.0, 1.0]);
            }
        }
    }

    #[test]
    #[should_panic(expected = "gemm A")]
    fn short_operands_are_refused() {
        let mut c = vec![0.0; 4];
        gemm(
            2,
            2,
            2,
            1.0,
            Mat::new(&[0.0; 3], 2),
            Mat::new(&[0.0; 4], 2),
            0.0,
            &mut c,
            2,
        );
    }
}
