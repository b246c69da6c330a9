//! Job locks: one process works on a job (or writes an experiment's tables) at a time.

use std::path::Path;

use anyhow::Context;
use tracing::warn;

/// The lock a process holds on a job folder while it trains the job, evaluates its baselines and
/// ships its model: one process works on a job at a time (experiments share runs, and a cluster or
/// the campaign's lanes may start two that need the same one). The lock goes with the file, so
/// with the process if it dies.
pub(super) struct JobLock {
    _file: std::fs::File,
}

/// Takes `dir`'s job lock (creating the folder), or returns `None` while another process holds it.
pub(super) fn try_claim(dir: &Path) -> anyhow::Result<Option<JobLock>> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let path = dir.join(LOCK);
    let lock = open_lock(&path)?;
    match lock.try_lock() {
        Ok(()) => Ok(Some(JobLock { _file: lock })),
        Err(std::fs::TryLockError::WouldBlock) => Ok(None),
        // A file system without locks (some network or FUSE volumes): go on unlocked, as one
        // process alone would.
        Err(std::fs::TryLockError::Error(e)) => {
            warn!(lock = %path.display(), error = %e, "cannot lock: going on without the lock");
            Ok(Some(JobLock { _file: lock }))
        }
    }
}

/// Takes `dir`'s lock, waiting for another process's hold on it to end (saying so, of `what`).
pub(super) fn claim(dir: &Path, what: &str) -> anyhow::Result<JobLock> {
    if let Some(l) = try_claim(dir)? {
        return Ok(l);
    }
    println!("{what}: another process is working on it; waiting for it to finish");
    let path = dir.join(LOCK);
    let lock = open_lock(&path)?;
    lock.lock()
        .with_context(|| format!("cannot lock {}", path.display()))?;
    Ok(JobLock { _file: lock })
}

/// A job folder's lock file.
pub(super) const LOCK: &str = ".lock";

fn open_lock(path: &Path) -> anyhow::Result<std::fs::File> {
    std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(path)
        .with_context(|| format!("cannot open {}", path.display()))
}

/// Whether another process holds the lock on `path` now.
pub(super) fn held_elsewhere(path: &Path) -> bool {
    path.exists()
        && open_lock(path)
            .is_ok_and(|f| matches!(f.try_lock(), Err(std::fs::TryLockError::WouldBlock)))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// A job's lock keeps out every other holder, even another file handle of the same process
    /// (the locks are per open file, as for two processes), and goes when its holder drops it.
    #[test]
    fn a_claimed_job_is_skipped_by_try_claim_and_shown_as_held() {
        let dir = std::env::temp_dir().join(format!("uavdc-claim-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        assert!(!held_elsewhere(&dir.join(LOCK)), "no lock file yet");
        let lock = try_claim(&dir).unwrap().expect("free");
        assert!(try_claim(&dir).unwrap().is_none(), "claimed twice");
        assert!(held_elsewhere(&dir.join(LOCK)));
        drop(lock);
        assert!(!held_elsewhere(&dir.join(LOCK)));
        let again = claim(&dir, "j").unwrap();
        assert!(try_claim(&dir).unwrap().is_none());
        drop(again);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
