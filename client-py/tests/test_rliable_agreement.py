"""The trainer's aggregates (``trainer aggregate``: the one implementation behind every table) agree
with the ``rliable`` package on fixed data: the same IQM, median and probability of improvement,
and intervals and performance profiles within the bootstrap's tolerance.

The trainer is $UAVDC_TRAINER, else the trainer beside $UAVDC_ENV_SERVER, else
../target/release/trainer (relative to client-py/).
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import trainer_binary

REPS = 4_000
# Two bootstraps of 4 000 resamples each: their IQM interval ends differed by at most 0.0005 here
# (intervals about 0.015 wide); an unstratified resample, or another statistic, moves them by more
# than the tolerance. A profile's fractions move in steps of 1/200 (5 runs x 40 missions): two
# steps of tolerance.
TOLERANCE = 0.002
PROFILE_TOLERANCE = 0.0101
# rliable's probability of improvement runs a Mann-Whitney U per mission and resample in Python:
# its interval is checked on a pair of few missions (SMALL), where it is wide.
POI_TOLERANCE = 0.01


@pytest.fixture(scope="module")
def data() -> dict[str, np.ndarray]:
    """Ratios to the Oracle, runs x missions: three arms of five seeds on 40 missions, skewed (a
    few slow missions) as real ratios are."""
    rng = np.random.default_rng(20261224)
    base = 1.0 + rng.gamma(2.0, 0.06, size=40)
    arms = {}
    for name, shift, spread in (("a", 0.00, 0.05), ("b", 0.04, 0.08), ("c", 0.10, 0.03)):
        seeds = rng.normal(shift, spread, size=(5, 1))
        arms[name] = base + seeds + rng.gamma(1.5, 0.03, size=(5, 40))
    return arms


@pytest.fixture(scope="module")
def ours(data, tmp_path_factory) -> dict:
    taus = [1.05, 1.1537, 1.2519, 1.4011]
    path = tmp_path_factory.mktemp("agg") / "scores.json"
    path.write_text(json.dumps({"arms": {k: v.tolist() for k, v in data.items()}, "taus": taus}))
    result = aggregate(path)
    result["taus"] = taus
    return result


def aggregate(path: Path) -> dict:
    out = subprocess.run(
        [str(trainer_binary()), "aggregate", "--scores", str(path), "--reps", str(REPS)],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout)


def test_iqm_and_its_interval_agree_with_rliable(data, ours):
    from rliable import library as rly
    from rliable import metrics

    points, cis = rly.get_interval_estimates(
        data, lambda s: np.array([metrics.aggregate_iqm(s)]), reps=REPS
    )
    for name in data:
        mine = ours["arms"][name]
        assert mine["interval_over"] == "seeds"
        assert mine["iqm"]["point"] == pytest.approx(points[name][0], abs=1e-12)
        assert mine["median"] == pytest.approx(float(np.median(data[name])), abs=1e-12)
        lo, hi = cis[name][:, 0]
        assert abs(mine["iqm"]["lo"] - lo) < TOLERANCE, (name, mine["iqm"], lo, hi)
        assert abs(mine["iqm"]["hi"] - hi) < TOLERANCE, (name, mine["iqm"], lo, hi)
        # Not a degenerate interval: the seeds spread it.
        assert hi - lo > 4 * TOLERANCE


def test_probability_of_improvement_agrees_with_rliable(data, ours, tmp_path):
    from rliable import library as rly
    from rliable import metrics

    # Lower is better here, higher in rliable: negate.
    for x in data:
        for y in data:
            if x != y:
                theirs = metrics.probability_of_improvement(-data[x], -data[y])
                assert ours["improvement"][f"{x}<{y}"]["point"] == pytest.approx(float(theirs), abs=1e-12), (x, y)
    assert ours["improvement"]["a<c"]["point"] > 0.8
    # The interval, on 6 missions of two arms: each arm resampled on its own within each mission
    # (rliable's StratifiedIndependentBootstrap). Resampling the two with the same indices instead
    # moves the lower end by about 0.02 here (measured with numpy: [0.693, 0.927] against
    # [0.713, 0.940]).
    small = {k: v[:, :6] for k, v in data.items() if k in ("a", "b")}
    path = tmp_path / "small.json"
    path.write_text(json.dumps({"arms": {k: v.tolist() for k, v in small.items()}}))
    mine = aggregate(path)["improvement"]["a<b"]
    pair = {"a<b": (-small["a"], -small["b"])}
    _, cis = rly.get_interval_estimates(pair, metrics.probability_of_improvement, reps=REPS)
    lo, hi = np.ravel(cis["a<b"])
    assert abs(mine["lo"] - lo) < POI_TOLERANCE and abs(mine["hi"] - hi) < POI_TOLERANCE, (mine, lo, hi)
    assert hi - lo > 10 * POI_TOLERANCE


def test_performance_profile_agrees_with_rliable(data, ours):
    from rliable import library as rly

    taus = np.array(ours["taus"])
    # rliable counts scores above τ; the fraction of ratios at most τ is that of -ratio above -τ
    # (no ratio equals a τ here).
    dists, cis = rly.create_performance_profile({k: -v for k, v in data.items()}, -taus, reps=REPS)
    for name in data:
        mine = ours["arms"][name]["profile"]
        assert [p["point"] for p in mine] == pytest.approx(list(dists[name]), abs=1e-12)
        for p, lo, hi in zip(mine, cis[name][0], cis[name][1], strict=True):
            assert abs(p["lo"] - lo) < PROFILE_TOLERANCE and abs(p["hi"] - hi) < PROFILE_TOLERANCE, (name, p, lo, hi)


def test_bad_scores_are_refused_naming_the_arm(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps({"arms": {"a": [[1.0, 2.0], [1.0]]}}))
    out = subprocess.run([str(trainer_binary()), "aggregate", "--scores", str(path)], capture_output=True, text=True)
    assert out.returncode == 64, out
    assert "arms.a" in out.stderr and "row 1 has 1 scores" in out.stderr, out.stderr
