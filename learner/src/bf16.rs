//! bf16 values for the matrix products of the `bf16` precision: the conversion from `f32`, and
//! the check that the CPU multiplies them natively.
//!
//! A bf16 value is the upper half of an `f32` (sign, the 8 exponent bits, 7 mantissa bits),
//! stored here as its bit pattern in a `u16`, which is what MKL's `MKL_BF16` is. The conversion
//! rounds to nearest, ties to even, as `torch.Tensor.to(torch.bfloat16)` and the CPU's
//! `vcvtneps2bf16` do, keeps a NaN a (quiet) NaN and lets a value beyond bf16's largest round to
//! infinity. It is integer arithmetic on the bits, the same on every instruction set.

use std::fmt;

/// The precision of the learner's matrix products (`[td3] precision`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// Every product in single precision (the reference).
    #[default]
    F32,
    /// Every matrix product of the forward and backward passes takes bf16 operands and
    /// accumulates and returns `f32`; weights, moments, targets, losses, the replay buffer and
    /// every elementwise step stay `f32`.
    Bf16,
}

impl Precision {
    /// Its name in the config and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::F32 => "f32",
            Self::Bf16 => "bf16",
        }
    }

    /// Refuses a precision this CPU cannot run natively: `bf16` needs `avx512_bf16` or
    /// `amx_bf16` (nothing falls back to an emulation silently); and either needs its BLAS
    /// products in the process ([`crate::blas::check`]).
    pub fn check_supported(self) -> Result<(), String> {
        match self {
            Self::F32 => crate::blas::check(false),
            Self::Bf16 => {
                native_bf16().map_err(|missing| {
                    format!(
                        "precision \"bf16\" needs a CPU with native bf16 products, and this one has neither {missing}; use precision \"f32\""
                    )
                })?;
                crate::blas::check(true)
            }
        }
    }
}

impl fmt::Display for Precision {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Precision {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "f32" => Ok(Self::F32),
            "bf16" => Ok(Self::Bf16),
            _ => Err(format!(
                "unknown precision {s:?}: expected \"f32\" or \"bf16\""
            )),
        }
    }
}

/// `Ok` when the CPU has `avx512_bf16` or `amx_bf16`; else the features it lacks, by name.
#[cfg(target_arch = "x86_64")]
fn native_bf16() -> Result<(), &'static str> {
    // CPUID leaf 7, sub-leaf 0, EDX bit 22: AMX-BF16 (whose detection macro is not stable yet).
    let amx_bf16 = std::arch::x86_64::__cpuid_count(7, 0).edx & (1 << 22) != 0;
    if std::arch::is_x86_feature_detected!("avx512bf16") || amx_bf16 {
        Ok(())
    } else {
        Err("avx512_bf16 nor amx_bf16")
    }
}

#[cfg(not(target_arch = "x86_64"))]
fn native_bf16() -> Result<(), &'static str> {
    Err("avx512_bf16 nor amx_bf16 (an x86-64 CPU's)")
}

/// `x` rounded to the nearest bf16 (ties to even), as its bit pattern.
#[inline(always)]
pub fn from_f32(x: f32) -> u16 {
    let b = x.to_bits();
    let rounded = b.wrapping_add(0x7fff + ((b >> 16) & 1));
    // A NaN's payload may round into the exponent: keep it a quiet NaN instead.
    let v = if x.is_nan() { b | 0x0040_0000 } else { rounded };
    (v >> 16) as u16
}

/// The `f32` a bf16 bit pattern stands for (exact).
#[inline(always)]
pub fn to_f32(h: u16) -> f32 {
    f32::from_bits(u32::from(h) << 16)
}

/// `dst ← bf16(src)`, elementwise over the shorter of the two.
#[inline(always)]
pub fn convert(src: &[f32], dst: &mut [u16]) {
    for (d, s) in dst.iter_mut().zip(src) {
        *d = from_f32(*s);
    }
}

/// `cols` columns of `rows` rows of `src` (row stride `lds`) into `dst` (row stride `ldd`).
#[inline(always)]
pub fn convert_rows(
    (src, lds): (&[f32], usize),
    (dst, ldd): (&mut [u16], usize),
    rows: usize,
    cols: usize,
) {
    for r in 0..rows {
        convert(
            &src[r * lds..r * lds + cols],
            &mut dst[r * ldd..r * ldd + cols],
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Kind, Tensor};

    /// The conversion rounds as libtorch's `to(bfloat16)` on every kind of value.
    #[test]
    fn rounds_as_libtorch_does() {
        let mut xs: Vec<f32> = (0..20_000)
            .map(|i| ((i as f32) * 0.731).sin() * 10f32.powi((i % 13) - 6))
            .collect();
        xs.extend([
            0.0,
            -0.0,
            1.0,
            f32::MAX,
            f32::MIN,
            f32::MIN_POSITIVE,
            1e-40,
            -1e-40,
            f32::INFINITY,
            f32::NEG_INFINITY,
            // Ties: halfway between two bf16 values, to the even one.
            f32::from_bits(0x3f80_8000),
            f32::from_bits(0x3f81_8000),
            f32::from_bits(0x3f80_7fff),
        ]);
        let want = Tensor::from_slice(&xs)
            .to_kind(Kind::BFloat16)
            .to_kind(Kind::Float);
        let want = crate::nets::to_vec(&want);
        for (x, w) in xs.iter().zip(&want) {
            let got = to_f32(from_f32(*x));
            assert_eq!(got.to_bits(), w.to_bits(), "{x:e}: {got:e} vs {w:e}");
        }
        assert!(to_f32(from_f32(f32::NAN)).is_nan());
        assert!(to_f32(from_f32(f32::from_bits(0x7fff_ffff))).is_nan());
        assert!(to_f32(from_f32(f32::from_bits(0x7f80_0001))).is_nan());
    }

    #[test]
    fn precisions_parse_and_print_by_name() {
        for p in [Precision::F32, Precision::Bf16] {
            assert_eq!(p.name().parse::<Precision>(), Ok(p));
        }
        let e = "fp16".parse::<Precision>().unwrap_err();
        assert!(e.contains("\"f32\" or \"bf16\""), "{e}");
        assert_eq!(Precision::F32.check_supported(), Ok(()));
    }
}
