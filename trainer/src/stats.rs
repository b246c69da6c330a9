//! The statistics every result reports (MODEL §6, "Against the yardstick"), in the one place they are computed:
//! completion as k/n with its Wilson interval, and the aggregates of `rliable` (Agarwal et al.,
//! "Deep RL at the Edge of the Statistical Precipice", NeurIPS 2021) over a score matrix of runs ×
//! tasks: the interquartile mean, stratified-bootstrap intervals, the probability of improvement
//! and performance profiles.
//!
//! Here a *score* is a mission's completion time over the Oracle's on the same mission (lower is
//! better); a missed mission enters with its time at the step cap, as the means do. With several
//! trainer seeds the matrix is rliable's: a run per seed, a task per mission, and the bootstrap
//! resamples the seeds within each mission. With one seed, each mission is a run of one task (a
//! plain bootstrap over the missions): its interval says how the figure would move with other
//! missions, not with other seeds.
//!
//! `client-py/tests/test_rliable_agreement.py` checks these against the `rliable` package on fixed
//! data (`trainer aggregate`).

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// A figure with its interval (95 % unless said otherwise).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    /// The figure on the data.
    pub point: f64,
    /// The interval's lower end.
    pub lo: f64,
    /// The interval's upper end.
    pub hi: f64,
}

impl Estimate {
    /// `1.234 [1.100, 1.350]`.
    pub fn show(&self, digits: usize) -> String {
        format!(
            "{:.d$} [{:.d$}, {:.d$}]",
            self.point,
            self.lo,
            self.hi,
            d = digits
        )
    }

    /// Whether this interval and `other` share a point.
    pub fn overlaps(&self, other: &Estimate) -> bool {
        self.lo <= other.hi && other.lo <= self.hi
    }
}

/// The Wilson score interval of a proportion `k` of `n` at `z` (1.96 for 95 %).
pub fn wilson(k: usize, n: usize, z: f64) -> Estimate {
    if n == 0 {
        return Estimate {
            point: f64::NAN,
            lo: 0.0,
            hi: 1.0,
        };
    }
    let (k, n) = (k as f64, n as f64);
    let p = k / n;
    let z2 = z * z;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = z / (1.0 + z2 / n) * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    // At k = 0 and k = n the ends are exactly 0 and 1 (rounding would leave 1 − 1e-16).
    Estimate {
        point: p,
        lo: if k == 0.0 {
            0.0
        } else {
            (centre - half).max(0.0)
        },
        hi: if k == n {
            1.0
        } else {
            (centre + half).min(1.0)
        },
    }
}

/// The mean of the middle half of `v`: `scipy.stats.trim_mean(v, 0.25)`, which rliable's
/// `aggregate_iqm` is (⌊n/4⌋ values cut from each end; NaN for none).
pub fn iqm(v: &[f64]) -> f64 {
    let mut s: Vec<f64> = v.to_vec();
    s.sort_by(f64::total_cmp);
    let cut = s.len() / 4;
    let mid = &s[cut..s.len() - cut];
    if mid.is_empty() {
        return f64::NAN;
    }
    mid.iter().sum::<f64>() / mid.len() as f64
}

/// The median (the mean of the middle two for an even count; NaN for none).
pub fn median(v: &[f64]) -> f64 {
    let mut s: Vec<f64> = v.to_vec();
    s.sort_by(f64::total_cmp);
    match s.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => s[n / 2],
        n => 0.5 * (s[n / 2 - 1] + s[n / 2]),
    }
}

/// The mean (NaN for none).
pub fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// Scores of `runs` runs on `tasks` tasks, row by row (`at(run, task)`), as rliable's
/// `(num_runs, num_tasks)` arrays.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scores {
    /// Runs (rows).
    pub runs: usize,
    /// Tasks (columns).
    pub tasks: usize,
    /// `runs × tasks` values, row-major.
    pub values: Vec<f64>,
}

impl Scores {
    /// From rows of equal length; an error names the row of another length.
    pub fn from_rows(rows: &[Vec<f64>]) -> Result<Self, String> {
        let tasks = rows.first().map_or(0, Vec::len);
        if let Some((i, r)) = rows.iter().enumerate().find(|(_, r)| r.len() != tasks) {
            return Err(format!(
                "row {i} has {} scores, row 0 has {tasks}: every run needs a score on every task",
                r.len()
            ));
        }
        if rows.is_empty() || tasks == 0 {
            return Err("no scores".into());
        }
        Ok(Self {
            runs: rows.len(),
            tasks,
            values: rows.concat(),
        })
    }

    /// One run per value, one task: what a single seed's missions are (a plain bootstrap
    /// resamples them).
    pub fn pooled(v: &[f64]) -> Self {
        Self {
            runs: v.len(),
            tasks: 1,
            values: v.to_vec(),
        }
    }

    /// Run `r`'s score on task `t`.
    pub fn at(&self, r: usize, t: usize) -> f64 {
        self.values[r * self.tasks + t]
    }

    /// The scores with run `idx[t][r]` in place of run r on task t: one stratified resample.
    fn resampled(&self, idx: &[usize]) -> Self {
        let mut values = vec![0.0; self.values.len()];
        for r in 0..self.runs {
            for t in 0..self.tasks {
                values[r * self.tasks + t] = self.at(idx[t * self.runs + r], t);
            }
        }
        Self {
            values,
            ..self.clone()
        }
    }

    /// Draws one stratified resample's indices: for every task, `runs` runs with replacement.
    fn draw(&self, rng: &mut ChaCha8Rng) -> Vec<usize> {
        (0..self.runs * self.tasks)
            .map(|_| rng.random_range(0..self.runs))
            .collect()
    }
}

/// How the bootstrap intervals are drawn.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Bootstrap {
    /// Resamples (rliable's default is 50 000; the tables use 10 000: the ends move by about
    /// 0.001 of a ratio near 1 between seeds of the resampling).
    pub reps: usize,
    /// The interval's coverage.
    pub level: f64,
    /// The resampling's seed: the same data and seed give the same interval.
    pub seed: u64,
}

impl Default for Bootstrap {
    fn default() -> Self {
        Self {
            reps: 10_000,
            level: 0.95,
            seed: 0,
        }
    }
}

/// The `q`-quantile of sorted `s`, by linear interpolation (numpy's default).
fn quantile(s: &[f64], q: f64) -> f64 {
    let pos = q * (s.len() - 1) as f64;
    let (i, f) = (pos.floor() as usize, pos.fract());
    if i + 1 < s.len() {
        s[i] + f * (s[i + 1] - s[i])
    } else {
        s[i]
    }
}

/// `stat` on each of the score matrices `xs` with a percentile interval from `b.reps` stratified
/// resamples (each task's runs drawn with replacement). With `paired`, every matrix (all of one
/// shape) takes the same indices: the missions of one run each, resampled together. Without it
/// each matrix is resampled on its own, as rliable's `StratifiedIndependentBootstrap` does for
/// two arms. Several statistics from one resample come out together (`stat` returns one value
/// each).
pub fn stratified_bootstrap<F>(xs: &[&Scores], stat: F, b: Bootstrap, paired: bool) -> Vec<Estimate>
where
    F: Fn(&[&Scores]) -> Vec<f64>,
{
    let point = stat(xs);
    let mut rng = ChaCha8Rng::seed_from_u64(b.seed);
    let mut draws: Vec<Vec<f64>> = vec![Vec::with_capacity(b.reps); point.len()];
    assert!(
        !paired
            || xs
                .iter()
                .all(|x| x.runs == xs[0].runs && x.tasks == xs[0].tasks),
        "a paired resample needs matrices of one shape"
    );
    for _ in 0..b.reps {
        let shared = paired.then(|| xs[0].draw(&mut rng));
        let resampled: Vec<Scores> = xs
            .iter()
            .map(|x| match &shared {
                Some(idx) => x.resampled(idx),
                None => x.resampled(&x.draw(&mut rng)),
            })
            .collect();
        let refs: Vec<&Scores> = resampled.iter().collect();
        for (d, v) in draws.iter_mut().zip(stat(&refs)) {
            d.push(v);
        }
    }
    let tail = (1.0 - b.level) / 2.0;
    point
        .into_iter()
        .zip(draws)
        .map(|(p, mut d)| {
            d.sort_by(f64::total_cmp);
            Estimate {
                point: p,
                lo: quantile(&d, tail),
                hi: quantile(&d, 1.0 - tail),
            }
        })
        .collect()
}

/// The IQM over every run's every task, with its stratified-bootstrap interval.
pub fn iqm_estimate(x: &Scores, b: Bootstrap) -> Estimate {
    stratified_bootstrap(&[x], |s| vec![iqm(&s[0].values)], b, false)[0]
}

/// The probability that a run of `x` scores *lower* (better, for a ratio to the Oracle) than a
/// run of `y` on the same task, ties counted half, averaged over the tasks: rliable's
/// `probability_of_improvement` (the Mann-Whitney U over runs, per task) with lower taken as
/// better. `x` and `y` need the same tasks.
pub fn probability_lower(x: &Scores, y: &Scores) -> f64 {
    assert_eq!(x.tasks, y.tasks, "the same tasks");
    let mut sum = 0.0;
    for t in 0..x.tasks {
        let mut u = 0.0;
        for i in 0..x.runs {
            for j in 0..y.runs {
                u += lower(x.at(i, t), y.at(j, t));
            }
        }
        sum += u / (x.runs * y.runs) as f64;
    }
    sum / x.tasks as f64
}

/// 1 when `a` scores lower than `b`, ½ on a tie, else 0: the Mann-Whitney count of one pair.
fn lower(a: f64, b: f64) -> f64 {
    if a < b {
        1.0
    } else if a == b {
        0.5
    } else {
        0.0
    }
}

/// [`probability_lower`] with its stratified-bootstrap interval: each arm's runs resampled within
/// each task, the two arms independently (rliable's).
pub fn probability_lower_estimate(x: &Scores, y: &Scores, b: Bootstrap) -> Estimate {
    stratified_bootstrap(&[x, y], |s| vec![probability_lower(s[0], s[1])], b, false)[0]
}

/// The fraction of all scores at most `tau`, for each τ of `taus`: the performance profile
/// (rliable's score distribution, with "at most" for a ratio where lower is better).
pub fn profile(x: &Scores, taus: &[f64]) -> Vec<f64> {
    taus.iter()
        .map(|&tau| x.values.iter().filter(|&&v| v <= tau).count() as f64 / x.values.len() as f64)
        .collect()
}

/// [`profile`] with a stratified-bootstrap band, one estimate per τ.
pub fn profile_estimate(x: &Scores, taus: &[f64], b: Bootstrap) -> Vec<Estimate> {
    stratified_bootstrap(&[x], |s| profile(s[0], taus), b, false)
}

/// What an interval of [`ratio_iqm`] and [`improvement`] is over.
pub fn interval_over(runs: usize) -> &'static str {
    if runs >= 2 { "seeds" } else { "missions" }
}

/// The IQM of a runs × missions matrix with its interval: with two runs or more, rliable's
/// (each mission a task, the runs resampled within it: how the figure moves with other trainer
/// seeds); with one run, a plain bootstrap over its missions ([`interval_over`] says which).
pub fn ratio_iqm(x: &Scores, b: Bootstrap) -> Estimate {
    iqm_estimate(&resampled_as(x), b)
}

/// The performance profile of a runs × missions matrix with its bands, resampled as
/// [`ratio_iqm`]'s interval is (over the seeds with two runs or more, else over the missions).
pub fn ratio_profile(x: &Scores, taus: &[f64], b: Bootstrap) -> Vec<Estimate> {
    profile_estimate(&resampled_as(x), taus, b)
}

/// The matrix whose runs a seed-or-mission interval resamples: `x` with two runs or more, else its
/// missions as the runs of one task.
fn resampled_as(x: &Scores) -> std::borrow::Cow<'_, Scores> {
    if x.runs >= 2 {
        std::borrow::Cow::Borrowed(x)
    } else {
        std::borrow::Cow::Owned(Scores::pooled(&x.values))
    }
}

/// The probability that `x` improves on (scores lower than) `y` on the same missions (runs ×
/// missions matrices with the same missions), with its interval: with two runs or more on either
/// side, rliable's ([`probability_lower_estimate`]); with one run each, the fraction of missions on
/// which `x` is lower (ties half), its interval from a paired bootstrap over the missions.
pub fn improvement(x: &Scores, y: &Scores, b: Bootstrap) -> Estimate {
    assert_eq!(x.tasks, y.tasks, "the same missions");
    if x.runs >= 2 || y.runs >= 2 {
        return probability_lower_estimate(x, y, b);
    }
    let (px, py) = (Scores::pooled(&x.values), Scores::pooled(&y.values));
    stratified_bootstrap(
        &[&px, &py],
        |s| {
            let wins: f64 = s[0]
                .values
                .iter()
                .zip(&s[1].values)
                .map(|(&a, &b)| lower(a, b))
                .sum();
            vec![wins / s[0].values.len() as f64]
        },
        b,
        true,
    )[0]
}

/// What `trainer aggregate` reads: arms' score matrices (runs × tasks, lower is better) and the
/// profile's τ.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AggregateInput {
    /// Each arm's scores, one row per run (every row a score per task).
    pub arms: std::collections::BTreeMap<String, Vec<Vec<f64>>>,
    /// τ of the performance profiles (none: no profile).
    #[serde(default)]
    pub taus: Vec<f64>,
}

/// One arm's aggregates.
#[derive(Clone, Debug, Serialize)]
pub struct ArmAggregate {
    /// Runs and tasks.
    pub runs: usize,
    /// Tasks.
    pub tasks: usize,
    /// The IQM over every run's every task ([`ratio_iqm`]).
    pub iqm: Estimate,
    /// `seeds` or `missions` ([`interval_over`]).
    pub interval_over: &'static str,
    /// The median of every score.
    pub median: f64,
    /// The mean of every score.
    pub mean: f64,
    /// The fraction of scores at most each τ, with its band.
    pub profile: Vec<Estimate>,
}

/// What `trainer aggregate` writes.
#[derive(Clone, Debug, Serialize)]
pub struct AggregateOutput {
    /// Per arm.
    pub arms: std::collections::BTreeMap<String, ArmAggregate>,
    /// For every ordered pair `x` ≠ `y` (key `x<y`): the probability that `x` improves on
    /// (scores lower than) `y` ([`improvement`]).
    pub improvement: std::collections::BTreeMap<String, Estimate>,
}

/// The aggregates of `input` (the tables' statistics, for scores from elsewhere).
pub fn aggregate(input: &AggregateInput, b: Bootstrap) -> Result<AggregateOutput, String> {
    let mut scores = std::collections::BTreeMap::new();
    for (name, rows) in &input.arms {
        scores.insert(
            name.clone(),
            Scores::from_rows(rows).map_err(|e| format!("arms.{name}: {e}"))?,
        );
    }
    let mut arms = std::collections::BTreeMap::new();
    for (name, x) in &scores {
        let profile = if input.taus.is_empty() {
            Vec::new()
        } else {
            ratio_profile(x, &input.taus, b)
        };
        arms.insert(
            name.clone(),
            ArmAggregate {
                runs: x.runs,
                tasks: x.tasks,
                iqm: ratio_iqm(x, b),
                interval_over: interval_over(x.runs),
                median: median(&x.values),
                mean: mean(&x.values),
                profile,
            },
        );
    }
    let mut improvement = std::collections::BTreeMap::new();
    for (a, x) in &scores {
        for (c, y) in &scores {
            if a == c {
                continue;
            }
            if x.tasks != y.tasks {
                return Err(format!(
                    "arms.{a} has {} tasks and arms.{c} {}: the probability of improvement needs the same tasks",
                    x.tasks, y.tasks
                ));
            }
            improvement.insert(format!("{a}<{c}"), self::improvement(x, y, b));
        }
    }
    Ok(AggregateOutput { arms, improvement })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn wilson_matches_the_textbook_values() {
        // 24/25 and 1/25: the figures quoted for one miss in 25 (about 0.7–20 %).
        let w = wilson(24, 25, 1.96);
        assert!(
            (w.lo - 0.8046).abs() < 1e-3 && (w.hi - 0.9929).abs() < 1e-3,
            "{w:?}"
        );
        let miss = wilson(1, 25, 1.96);
        assert!((miss.lo - 0.0071).abs() < 1e-3 && (miss.hi - 0.1954).abs() < 1e-3);
        let all = wilson(100, 100, 1.96);
        assert_eq!(all.hi, 1.0);
        assert!((all.lo - 0.963).abs() < 1e-3, "{all:?}");
        assert!(wilson(0, 0, 1.96).point.is_nan());
    }

    #[test]
    fn iqm_is_scipys_trim_mean_at_a_quarter() {
        // n = 8: two cut from each end; n = 10: two cut (⌊2.5⌋).
        assert_eq!(iqm(&[8.0, 1.0, 7.0, 2.0, 6.0, 3.0, 5.0, 4.0]), 4.5);
        let v: Vec<f64> = (1..=10).map(f64::from).collect();
        assert_eq!(iqm(&v), (3..=8).map(f64::from).sum::<f64>() / 6.0);
        assert_eq!(iqm(&[3.0]), 3.0);
        assert!(iqm(&[]).is_nan());
        assert_eq!(median(&[3.0, 1.0, 2.0, 10.0]), 2.5);
    }

    #[test]
    fn the_bootstrap_is_seeded_and_covers_the_point() {
        let rows: Vec<Vec<f64>> = (0..5)
            .map(|r| {
                (0..40)
                    .map(|t| 1.0 + 0.01 * f64::from(r * 7 + t % 13))
                    .collect()
            })
            .collect();
        let s = Scores::from_rows(&rows).unwrap();
        let b = Bootstrap {
            reps: 2000,
            ..Bootstrap::default()
        };
        let e = iqm_estimate(&s, b);
        assert_eq!(e, iqm_estimate(&s, b), "same seed, same interval");
        assert!(e.lo < e.point && e.point < e.hi, "{e:?}");
        let other = iqm_estimate(&s, Bootstrap { seed: 1, ..b });
        assert!((other.lo - e.lo).abs() < 0.01);
        // Constant data: a zero-width interval.
        let flat = Scores::pooled(&[1.5; 30]);
        let f = iqm_estimate(&flat, b);
        assert_eq!((f.lo, f.point, f.hi), (1.5, 1.5, 1.5));
        assert!(Scores::from_rows(&[vec![1.0, 2.0], vec![1.0]]).is_err());
    }

    #[test]
    fn probability_of_improvement_and_profile() {
        let x = Scores::from_rows(&[vec![1.0, 1.0], vec![2.0, 1.0]]).unwrap();
        let y = Scores::from_rows(&[vec![1.5, 1.0], vec![1.5, 3.0]]).unwrap();
        // Task 0: x's 1.0 beats both, 2.0 neither: 1/2. Task 1: 1.0 ties 1.0 (½) and beats 3.0,
        // twice: 3/4. Mean 5/8.
        assert_eq!(probability_lower(&x, &y), 0.625);
        assert_eq!(probability_lower(&x, &x), 0.5);
        assert_eq!(profile(&x, &[0.5, 1.0, 2.0]), vec![0.0, 0.75, 1.0]);
        let e = probability_lower_estimate(&x, &y, Bootstrap::default());
        assert!(e.lo <= 0.625 && 0.625 <= e.hi);
    }
}
