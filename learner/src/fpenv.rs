//! The floating-point mode of the update's threads: whether subnormal `f32` values are flushed
//! to zero (`[td3] flush_denormals`, on by default).
//!
//! Why it matters here: Adam's moments of a parameter whose gradient is zero for a while (the
//! weights of a ReLU unit that is off for the whole minibatch, say) decay geometrically, `m` by
//! β1 = 0.9 and `v` by β2 = 0.999 per step, and on their way to zero they cross the subnormal
//! range (below 1.2 · 10⁻³⁸): `m` for about 150 steps, `v` for about 16 000. On x86 every vector
//! instruction that reads or writes a subnormal takes a microcode assist of a hundred cycles or
//! more. A checkpoint of a K = 25 run at episode 800 held 28 195 subnormal values in its Adam
//! moments (4.5 % of the actor's first moment), and in the profiler the update took 1.6 times
//! as long after its first thousand steps as at the start (`cargo run --release -p
//! uavdc-learner --example prof`, bf16). With flushing, a result that would be subnormal is
//! written as zero and a subnormal operand is read as zero (MXCSR's FTZ and DAZ bits), which
//! costs nothing; the arithmetic of every normal value is unchanged.
//! `torch.set_flush_denormal(True)` is PyTorch's switch for the same bits.
//!
//! The mode is per thread. [`Flush`] sets it on the calling thread for a scope, and
//! [`crate::shards::Shards`] runs every shard in its caller's mode, so an update entered in one
//! mode computes in it on all its threads. On other architectures than x86-64 the mode is never
//! set ([`SUPPORTED`] is false) and flushing is a no-op.

/// Whether this architecture has the switch (x86-64's MXCSR); elsewhere [`Flush`] changes nothing.
pub const SUPPORTED: bool = cfg!(target_arch = "x86_64");

/// MXCSR's flush-to-zero (bit 15) and denormals-are-zero (bit 6) bits.
#[cfg(target_arch = "x86_64")]
const FTZ_DAZ: u32 = (1 << 15) | (1 << 6);

#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
fn mxcsr() -> u32 {
    let mut v = 0u32;
    // SAFETY: stores the calling thread's MXCSR into a local; no other effect.
    unsafe {
        std::arch::asm!("stmxcsr [{}]", in(reg) &raw mut v, options(nostack, preserves_flags));
    }
    v
}

#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
fn set_mxcsr(v: u32) {
    // SAFETY: loads a value read from MXCSR with only the FTZ/DAZ bits changed: valid (no
    // reserved bit set), and those bits change the rounding of subnormals only.
    unsafe {
        std::arch::asm!("ldmxcsr [{}]", in(reg) &raw const v, options(nostack, preserves_flags));
    }
}

/// Whether the calling thread flushes subnormals to zero now.
pub fn flushing() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        mxcsr() & FTZ_DAZ == FTZ_DAZ
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The calling thread's mode set to flush (or not) until this guard drops, which restores the
/// mode it found. Guards nest; a guard must drop on the thread that made it (it is not `Send`).
#[derive(Debug)]
pub struct Flush {
    #[cfg(target_arch = "x86_64")]
    saved: u32,
    _not_send: std::marker::PhantomData<*const ()>,
}

impl Flush {
    /// Flushes subnormals on this thread while the guard lives if `on`, else computes with them.
    pub fn set(on: bool) -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            let saved = mxcsr();
            let want = if on {
                saved | FTZ_DAZ
            } else {
                saved & !FTZ_DAZ
            };
            if want != saved {
                set_mxcsr(want);
            }
            Self {
                saved,
                _not_send: std::marker::PhantomData,
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = on;
            Self {
                _not_send: std::marker::PhantomData,
            }
        }
    }
}

impl Drop for Flush {
    fn drop(&mut self) {
        #[cfg(target_arch = "x86_64")]
        if mxcsr() != self.saved {
            set_mxcsr(self.saved);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::hint::black_box;

    /// The smallest normal `f32` halved (subnormal) and the smallest subnormal times one.
    fn probes() -> (f32, f32) {
        let halved = black_box(f32::MIN_POSITIVE) * black_box(0.5);
        let read = black_box(f32::from_bits(1)) * black_box(1.0);
        (halved, read)
    }

    #[test]
    #[cfg(target_arch = "x86_64")]
    fn a_guard_flushes_results_and_operands_and_restores_the_mode_it_found() {
        let plain = Flush::set(false);
        assert!(!flushing());
        let (h, r) = probes();
        assert!(h.is_subnormal() && r.to_bits() == 1, "{h:e} {r:e}");
        {
            let _on = Flush::set(true);
            assert!(flushing());
            assert_eq!(probes(), (0.0, 0.0));
            // Normal values are untouched.
            assert_eq!(black_box(3.0f32) * black_box(0.5), 1.5);
            {
                let _off = Flush::set(false);
                assert!(!flushing());
                assert!(probes().0.is_subnormal());
            }
            assert!(flushing(), "the inner guard restored the outer mode");
        }
        assert!(!flushing());
        drop(plain);
    }

    #[test]
    fn the_mode_is_the_calling_threads_own() {
        let _off = Flush::set(false);
        let other = std::thread::spawn(|| {
            let _on = Flush::set(true);
            flushing()
        });
        assert_eq!(other.join().expect("thread"), SUPPORTED);
        assert!(!flushing(), "another thread's mode leaves this one's alone");
        // A thread starts in the mode of the thread that started it (Linux copies it), so a
        // thread pool started while flushing would flush for good: the shards set it per job.
        let _on = Flush::set(true);
        let started = std::thread::spawn(flushing).join().expect("thread");
        assert_eq!(started, SUPPORTED && cfg!(target_os = "linux"));
    }
}
