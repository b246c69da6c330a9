//! The update's threads: a TD3 update gives each thread a long run of work (a shard of the
//! minibatch's rows, or one critic), with the BLAS single-threaded on each.
//!
//! Splitting the work this way, rather than letting every product fork onto all threads, keeps
//! each thread on a long run of products with no synchronisation in between: MKL's
//! single-threaded `sgemm` runs these 128- and 256-row products close to one core's peak, where
//! the two-threaded one loses a fifth to the fork and join of every call. Results are combined in
//! a fixed order, so a run is bit-identical for the same seeds and the same number of threads.
//!
//! An update forks and joins four or five times, a millisecond or less apart, so the hand-off is
//! built for latency: the calling thread runs shard 0 itself, the other shards' threads spin for
//! a while after a job before they sleep, and the caller spins for their results. A general pool
//! (rayon's broadcast, which this replaced) parks the caller on a condition variable: measured
//! in the update, its threads started 10–50 µs after the fork and the caller resumed 15–25 µs
//! after the last of them finished, 3–4 % of an update in all; here 4–15 µs and 2–7 µs.
#![allow(unsafe_code)]

use std::any::Any;
use std::panic::{self, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, TryLockError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::{blas, fpenv};

/// How long an idle shard thread spins for the next job before it sleeps: longer than the gaps
/// between an update's phases, shorter than a training step's environment round trip, during
/// which a spinning thread would take a core from the environment server.
const IDLE_SPIN: Duration = Duration::from_micros(100);

/// How long the caller spins for the other shards before it yields its core between checks (a
/// loaded machine may have descheduled a shard thread), and how long it yields before it sleeps
/// between checks instead.
const JOIN_SPIN: Duration = Duration::from_micros(200);
const JOIN_YIELD: Duration = Duration::from_millis(2);

/// One thread per shard: the caller's for shard 0, and `n − 1` of the pool's.
#[derive(Debug)]
pub struct Shards {
    pool: Option<Pool>,
    n: usize,
    /// Held by the thread running [`each`](Self::each): one job at a time.
    caller: Mutex<()>,
}

impl Shards {
    /// `n` shards (at least one): `n − 1` threads beside the caller's, each with the BLAS set to
    /// one thread. A single shard runs on the caller's thread with the caller's BLAS setting.
    pub fn new(n: usize) -> Self {
        let n = n.max(1);
        Self {
            pool: (n > 1).then(|| Pool::new(n - 1)),
            n,
            caller: Mutex::new(()),
        }
    }

    /// Number of shards.
    pub fn len(&self) -> usize {
        self.n
    }

    /// Always false: there is at least one shard.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Runs `f(i)` for every shard `i` on its thread (shard 0 on the calling thread, with the
    /// BLAS single-threaded there for the call), each in the caller's floating-point mode
    /// ([`fpenv`]), and returns the results in shard order. A panic
    /// in any shard reaches the caller once every shard has finished. Not reentrant: `f` must not
    /// call `each` or [`for_ranges`](Self::for_ranges) of the same shards.
    pub fn each<R: Send>(&self, f: &(dyn Fn(usize) -> R + Sync)) -> Vec<R> {
        let Some(pool) = &self.pool else {
            return vec![f(0)];
        };
        let _one = match self.caller.try_lock() {
            Ok(g) => g,
            Err(TryLockError::Poisoned(e)) => e.into_inner(),
            Err(TryLockError::WouldBlock) => {
                panic!("Shards::each called while another call on the same shards runs")
            }
        };
        let slots: Vec<Mutex<Option<R>>> = (0..self.n).map(|_| Mutex::new(None)).collect();
        // Every shard computes in the caller's floating-point mode.
        let flush = fpenv::flushing();
        let task = |i: usize| {
            let _mode = fpenv::Flush::set(flush);
            let r = f(i);
            *lock(&slots[i]) = Some(r);
        };
        pool.run(&task);
        slots
            .into_iter()
            .map(|s| {
                s.into_inner()
                    .unwrap_or_else(|e| e.into_inner())
                    .expect("every shard ran")
            })
            .collect()
    }

    /// Runs `f(lo, hi)` for each range, the i-th on shard i's thread; at most [`len`](Self::len)
    /// ranges.
    pub fn for_ranges(&self, ranges: &[(usize, usize)], f: &(dyn Fn(usize, usize) + Sync)) {
        assert!(ranges.len() <= self.n, "more ranges than shards");
        self.each(&|i| {
            if let Some(&(lo, hi)) = ranges.get(i) {
                f(lo, hi);
            }
        });
    }
}

/// The job of one [`Pool::run`]: shard index → work, with its lifetime erased (see `run`).
type Task<'a> = dyn Fn(usize) + Sync + 'a;

#[derive(Clone, Copy)]
struct TaskPtr(*const Task<'static>);

// SAFETY: the pointee is `Sync`, and `Pool::run` keeps it alive while any thread can use it.
unsafe impl Send for TaskPtr {}

/// State shared by the caller and the shard threads.
struct Shared {
    /// Bumped after `task` is set: a thread that sees a new value runs the task once.
    generation: AtomicU64,
    /// The current job.
    task: Mutex<Option<TaskPtr>>,
    /// Shard threads done with the current generation.
    done: AtomicUsize,
    /// The first panic of a shard thread in the current job.
    panic: Mutex<Option<Box<dyn Any + Send>>>,
    /// Shard threads asleep (or about to be) on `wake`.
    sleepers: AtomicUsize,
    sleep: Mutex<()>,
    wake: Condvar,
    stop: AtomicBool,
}

/// The `n − 1` threads beside the caller's.
struct Pool {
    shared: Arc<Shared>,
    threads: Vec<JoinHandle<()>>,
}

impl std::fmt::Debug for Pool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Pool")
            .field("threads", &self.threads.len())
            .finish()
    }
}

impl Pool {
    fn new(workers: usize) -> Self {
        let shared = Arc::new(Shared {
            generation: AtomicU64::new(0),
            task: Mutex::new(None),
            done: AtomicUsize::new(0),
            panic: Mutex::new(None),
            sleepers: AtomicUsize::new(0),
            sleep: Mutex::new(()),
            wake: Condvar::new(),
            stop: AtomicBool::new(false),
        });
        let threads = (1..=workers)
            .map(|i| {
                let shared = Arc::clone(&shared);
                std::thread::Builder::new()
                    .name(format!("td3-shard-{i}"))
                    .spawn(move || worker(&shared, i))
                    .unwrap_or_else(|e| panic!("cannot start update thread {i}: {e}"))
            })
            .collect();
        Self { shared, threads }
    }

    /// Runs `task(0)` here and `task(i)` on thread `i`, and returns when all have finished,
    /// resuming the first panic.
    fn run<'a>(&self, task: &'a Task<'a>) {
        let s = &*self.shared;
        // SAFETY: only the lifetime changes. The pointer is published to the shard threads
        // below and cleared before this function returns, and it returns (or unwinds) only
        // after every shard thread has counted itself done with this job, after which none of
        // them dereferences it again: the borrow outlives every use.
        let erased = unsafe { std::mem::transmute::<&'a Task<'a>, &'static Task<'static>>(task) };
        *lock(&s.task) = Some(TaskPtr(erased));
        s.done.store(0, Ordering::Relaxed);
        s.generation.fetch_add(1, Ordering::SeqCst);
        if s.sleepers.load(Ordering::SeqCst) > 0 {
            let _g = lock(&s.sleep);
            s.wake.notify_all();
        }
        let prev = blas::set_local_threads(1);
        let own = panic::catch_unwind(AssertUnwindSafe(|| task(0)));
        blas::set_local_threads(prev);
        let workers = self.threads.len();
        let start = Instant::now();
        while s.done.load(Ordering::Acquire) < workers {
            let waited = start.elapsed();
            if waited < JOIN_SPIN {
                for _ in 0..64 {
                    std::hint::spin_loop();
                }
            } else if waited < JOIN_YIELD {
                std::thread::yield_now();
            } else {
                std::thread::sleep(Duration::from_micros(50));
            }
        }
        *lock(&s.task) = None;
        let theirs = lock(&s.panic).take();
        if let Err(p) = own {
            panic::resume_unwind(p);
        }
        if let Some(p) = theirs {
            panic::resume_unwind(p);
        }
    }
}

impl Drop for Pool {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        {
            let _g = lock(&self.shared.sleep);
            self.shared.wake.notify_all();
        }
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// A shard thread: waits for each new generation, runs its shard of the job, counts itself done.
fn worker(s: &Shared, index: usize) {
    blas::set_local_threads(1);
    let mut seen = 0;
    while let Some(g) = wait_past(s, seen) {
        seen = g;
        let task = (*lock(&s.task)).expect("a job is set before its generation");
        // SAFETY: `Pool::run` set this pointer before bumping the generation and keeps its
        // pointee alive until this thread has counted itself done below.
        let f = unsafe { &*task.0 };
        if let Err(p) = panic::catch_unwind(AssertUnwindSafe(|| f(index))) {
            lock(&s.panic).get_or_insert(p);
        }
        s.done.fetch_add(1, Ordering::Release);
    }
}

/// The first generation after `seen`, or `None` once the pool stops: spins for [`IDLE_SPIN`],
/// then sleeps.
fn wait_past(s: &Shared, seen: u64) -> Option<u64> {
    let start = Instant::now();
    loop {
        for _ in 0..64 {
            if s.stop.load(Ordering::Relaxed) {
                return None;
            }
            let g = s.generation.load(Ordering::Acquire);
            if g != seen {
                return Some(g);
            }
            std::hint::spin_loop();
        }
        if start.elapsed() > IDLE_SPIN {
            break;
        }
    }
    let mut guard = lock(&s.sleep);
    // Counted before the generation is read again: `run` bumps the generation and then reads
    // this count (both sequentially consistent), so either it sees this sleeper and notifies
    // under the lock, or this thread sees the new generation.
    s.sleepers.fetch_add(1, Ordering::SeqCst);
    let out = loop {
        if s.stop.load(Ordering::SeqCst) {
            break None;
        }
        let g = s.generation.load(Ordering::SeqCst);
        if g != seen {
            break Some(g);
        }
        guard = s.wake.wait(guard).unwrap_or_else(|e| e.into_inner());
    };
    s.sleepers.fetch_sub(1, Ordering::SeqCst);
    out
}

/// `[lo, lo + len)` row ranges splitting `rows` into at most `n` near-equal shards.
pub fn row_ranges(rows: i64, n: usize) -> Vec<(i64, i64)> {
    let n = (n as i64).min(rows).max(1);
    (0..n)
        .map(|i| {
            let lo = rows * i / n;
            (lo, rows * (i + 1) / n - lo)
        })
        .collect()
}

/// Locks a mutex that a panicking shard may have poisoned (the panic itself propagates).
pub fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn row_ranges_cover_the_batch_once() {
        for (rows, n) in [(256, 2), (255, 2), (7, 3), (1, 4), (256, 1)] {
            let r = row_ranges(rows, n);
            assert_eq!(r.len() as i64, (n as i64).min(rows));
            let mut next = 0;
            for (lo, len) in r {
                assert_eq!(lo, next);
                assert!(len > 0);
                next = lo + len;
            }
            assert_eq!(next, rows);
        }
    }

    #[test]
    fn every_shard_runs_once_per_call_on_its_own_thread_in_order() {
        let s = Shards::new(3);
        let caller = std::thread::current().id();
        for round in 0..2000usize {
            let out = s.each(&|i| (i, round, std::thread::current().id()));
            assert_eq!(
                out.iter().map(|o| (o.0, o.1)).collect::<Vec<_>>(),
                [(0, round), (1, round), (2, round)]
            );
            assert_eq!(out[0].2, caller);
            assert!(out[1].2 != caller && out[2].2 != caller && out[1].2 != out[2].2);
            // Now and then long enough apart for the shard threads to fall asleep.
            if round % 500 == 0 {
                std::thread::sleep(Duration::from_millis(2));
            }
        }
        let sum = std::sync::atomic::AtomicUsize::new(0);
        s.for_ranges(&[(0, 10), (10, 15)], &|lo, hi| {
            sum.fetch_add((lo..hi).sum::<usize>(), Ordering::Relaxed);
        });
        assert_eq!(sum.into_inner(), (0..15).sum::<usize>());
    }

    #[test]
    fn every_shard_computes_in_the_callers_floating_point_mode() {
        let s = Shards::new(3);
        for on in [true, false, true] {
            let _mode = fpenv::Flush::set(on);
            let tiny = |_| std::hint::black_box(f32::MIN_POSITIVE) * std::hint::black_box(0.5);
            let flushed = on && fpenv::SUPPORTED;
            for r in s.each(&tiny) {
                assert_eq!(r == 0.0, flushed, "{r:e} with flushing {on}");
            }
        }
        // The pool's threads keep no mode of their own between calls.
        assert_eq!(s.each(&|_| fpenv::flushing()), [false; 3]);
    }

    #[test]
    fn the_caller_waits_for_a_slow_shard() {
        let s = Shards::new(2);
        let slow = |i: usize| {
            if i == 1 {
                std::thread::sleep(Duration::from_millis(10));
            }
            i
        };
        let start = Instant::now();
        assert_eq!(s.each(&slow), [0, 1]);
        assert!(start.elapsed() >= Duration::from_millis(10));
    }

    #[test]
    fn shards_run_the_blas_single_threaded_and_leave_the_caller_alone() {
        let before = blas::local_threads();
        let s = Shards::new(2);
        assert_eq!(s.each(&|i| (i, blas::local_threads())), [(0, 1), (1, 1)]);
        assert_eq!(blas::local_threads(), before);
        // One shard keeps the caller's setting.
        assert_eq!(Shards::new(1).each(&|_| blas::local_threads()), [before]);
    }

    #[test]
    fn a_panic_in_any_shard_reaches_the_caller_and_the_shards_stay_usable() {
        let s = Shards::new(2);
        for bad in [0, 1] {
            let r = panic::catch_unwind(AssertUnwindSafe(|| {
                s.each(&|i| {
                    assert!(i != bad, "shard {i} failed");
                    i
                })
            }));
            let msg = r.expect_err("the panic propagates");
            let msg = msg.downcast_ref::<String>().cloned().unwrap_or_default();
            assert_eq!(msg, format!("shard {bad} failed"));
            assert_eq!(s.each(&|i| i * 10), [0, 10]);
        }
    }

    #[test]
    #[should_panic(expected = "another call on the same shards")]
    fn a_nested_call_is_refused() {
        let s = Shards::new(2);
        s.each(&|i| if i == 0 { s.each(&|j| j).len() } else { 0 });
    }
}
