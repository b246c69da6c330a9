//! The early-stop rule of [`ConvergenceConfig`]: has a run converged after the episodes it
//! has done? A pure function of the per-episode history, so a resumed run decides exactly as
//! an uninterrupted one.

use crate::config::ConvergenceConfig;

/// One episode as the rule sees it: completed, and its completion time (s).
pub type Episode = (bool, f64);

/// `Some(why)` when `history` (every episode of the run, in order) satisfies `rule` at its last
/// episode; `None` otherwise, and always when the rule is off.
pub fn converged(rule: &ConvergenceConfig, history: &[Episode]) -> Option<String> {
    let w = usize::try_from(rule.window).ok()?;
    if !rule.enabled || w == 0 || history.len() < 2 * w {
        return None;
    }
    let n = history.len();
    let (before, last) = (&history[n - 2 * w..n - w], &history[n - w..]);
    let rate = last.iter().filter(|e| e.0).count() as f64 / w as f64;
    if rate < rule.completion {
        return None;
    }
    let mean = |eps: &[Episode]| {
        let done: Vec<f64> = eps.iter().filter(|e| e.0).map(|e| e.1).collect();
        (!done.is_empty()).then(|| done.iter().sum::<f64>() / done.len() as f64)
    };
    let (now, then) = (mean(last)?, mean(before)?);
    let gain = (then - now) / then;
    (gain <= rule.improvement).then(|| {
        format!(
            "converged: completion {:.1}% over episodes {}–{} (rule: ≥ {:.1}%), mean completion time {now:.2} s against {then:.2} s over episodes {}–{}, an improvement of {:.2}% (rule: ≤ {:.2}%)",
            100.0 * rate,
            n - w + 1,
            n,
            100.0 * rule.completion,
            n - 2 * w + 1,
            n - w,
            100.0 * gain,
            100.0 * rule.improvement,
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rule(window: u64) -> ConvergenceConfig {
        ConvergenceConfig {
            enabled: true,
            window,
            completion: 0.95,
            improvement: 0.01,
        }
    }

    #[test]
    fn needs_two_full_windows_and_the_rule_on() {
        let flat = vec![(true, 100.0); 39];
        assert!(converged(&rule(20), &flat).is_none());
        let flat = vec![(true, 100.0); 40];
        let why = converged(&rule(20), &flat).expect("flat and complete: converged");
        assert!(why.contains("episodes 21–40"), "{why}");
        let off = ConvergenceConfig {
            enabled: false,
            ..rule(20)
        };
        assert!(converged(&off, &flat).is_none());
    }

    #[test]
    fn still_improving_or_incomplete_is_not_converged() {
        // The last window is 2 % faster than the one before: still learning.
        let mut h = vec![(true, 100.0); 20];
        h.extend(vec![(true, 98.0); 20]);
        assert!(converged(&rule(20), &h).is_none());
        // 0.5 % faster: converged.
        let mut h = vec![(true, 100.0); 20];
        h.extend(vec![(true, 99.5); 20]);
        assert!(converged(&rule(20), &h).is_some());
        // Slower counts as converged too (no improvement).
        let mut h = vec![(true, 100.0); 20];
        h.extend(vec![(true, 120.0); 20]);
        assert!(converged(&rule(20), &h).is_some());
        // Two failures in the last 20 episodes: 90 % < 95 %.
        let mut h = vec![(true, 100.0); 38];
        h.extend([(false, 400.0), (false, 400.0)]);
        assert!(converged(&rule(20), &h).is_none());
        // Incomplete episodes' times do not enter the means.
        let mut h = vec![(true, 100.0); 20];
        h.extend(vec![(true, 100.0); 19]);
        h.push((false, 1.0));
        assert!(converged(&rule(20), &h).is_some());
        // Nothing completed in the earlier window: no mean to compare with.
        let mut h = vec![(false, 400.0); 20];
        h.extend(vec![(true, 100.0); 20]);
        assert!(converged(&rule(20), &h).is_none());
    }
}
