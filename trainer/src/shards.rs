//! The update's threads: a TD3 update gives each thread a long run of work (a shard of the
//! minibatch's rows, or one critic) with libtorch, and the BLAS under it, single-threaded there.
//!
//! Splitting the work this way, rather than letting every product fork onto all threads, keeps
//! each thread on a long run of products with no synchronisation in between: MKL's
//! single-threaded `sgemm` runs these 128- and 256-row products close to one core's peak, where
//! the two-threaded one loses a fifth to the fork and join of every call. Results are combined in
//! a fixed order, so a run is bit-identical for the same seeds and the same number of threads.

use std::sync::{Mutex, MutexGuard};

/// One thread per shard (none for a single shard, which runs on the caller's thread with the
/// caller's libtorch thread setting).
#[derive(Debug)]
pub struct Shards {
    pool: Option<rayon::ThreadPool>,
    n: usize,
}

impl Shards {
    /// `n` shard threads (at least one), each with libtorch set to one thread.
    pub fn new(n: usize) -> Self {
        let n = n.max(1);
        if n == 1 {
            return Self { pool: None, n };
        }
        // libtorch keeps its thread setting per thread, initialised on a thread's first op from
        // a process-wide value that `set_num_threads` also writes: settle the caller's first,
        // set the shard threads to one, then put the process-wide value back.
        let caller = tch::get_num_threads();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .thread_name(|i| format!("td3-shard-{i}"))
            .start_handler(|_| {
                let _ = tch::get_num_threads();
                tch::set_num_threads(1);
            })
            .build()
            .unwrap_or_else(|e| panic!("cannot start {n} update threads: {e}"));
        // Returns once every thread has run its start handler.
        pool.broadcast(|_| ());
        tch::set_num_threads(caller);
        Self {
            pool: Some(pool),
            n,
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

    /// Runs `f(i)` for every shard `i` on its thread and returns the results in shard order.
    pub fn each<R: Send>(&self, f: &(dyn Fn(usize) -> R + Sync)) -> Vec<R> {
        match &self.pool {
            None => vec![f(0)],
            Some(p) => p.broadcast(|ctx| f(ctx.index())),
        }
    }

    /// Runs `f(lo, hi)` for each range, the i-th on shard i's thread; at most [`len`](Self::len)
    /// ranges.
    pub fn for_ranges(&self, ranges: &[(usize, usize)], f: &(dyn Fn(usize, usize) + Sync)) {
        assert!(ranges.len() <= self.n, "more ranges than shards");
        match &self.pool {
            None => ranges.iter().for_each(|&(lo, hi)| f(lo, hi)),
            Some(p) => {
                p.broadcast(|ctx| {
                    if let Some(&(lo, hi)) = ranges.get(ctx.index()) {
                        f(lo, hi);
                    }
                });
            }
        }
    }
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
    fn shard_threads_run_libtorch_single_threaded_and_leave_the_caller_alone() {
        tch::set_num_threads(2);
        let s = Shards::new(2);
        assert_eq!(s.each(&|i| (i, tch::get_num_threads())), [(0, 1), (1, 1)]);
        assert_eq!(tch::get_num_threads(), 2);
        let one = Shards::new(1);
        assert_eq!(one.each(&|i| (i, tch::get_num_threads())), [(0, 2)]);
    }
}
