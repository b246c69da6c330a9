"""scripts/compare_arms.py on the shipped K = 25 seed runs: its pooled completions and IQM are the
reports' and ``trainer aggregate``'s, its Wilson interval is the trainer's, and reports of other
missions or a malformed arm are refused."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
from conftest import trainer_binary

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "compare_arms.py"
FOURIER = [ROOT / "models" / n for n in ("k25-fourier", "k25-fourier-s1", "k25-fourier-s2")]
PAPER = [ROOT / "models" / n for n in ("k25", "k25-s1")]


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(SCRIPT), *args, "--trainer", str(trainer_binary())],
        capture_output=True,
        text=True,
    )


def arm(name: str, dirs: list[Path]) -> str:
    return f"{name}=" + ",".join(str(d) for d in dirs)


def rows(out: str) -> dict[str, list[str]]:
    return {
        cells[0]: cells
        for line in out.splitlines()
        if line.startswith("| ") and not line.startswith("| arm") and not line.startswith("| ---")
        for cells in [[c.strip() for c in line.strip("|").split("|")]]
    }


def test_pools_the_seeds_reports_as_the_trainer_does():
    out = run(arm("fourier", FOURIER), arm("paper", PAPER))
    assert out.returncode == 0, out.stderr
    table = rows(out.stdout)
    for name, dirs in (("fourier", FOURIER), ("paper", PAPER)):
        reports = [json.loads((d / "eval-test.json").read_text())["versus_oracle"] for d in dirs]
        got = table[name]
        assert got[1] == str(len(dirs))
        assert got[2] == f"{sum(r['completed'] for r in reports)}/{sum(r['missions'] for r in reports)}"
        assert got[4] == ", ".join(str(r["completed"]) for r in reports)
        # rliable's IQM: the 25 %-trimmed mean of every run's ratios together.
        x = np.sort(np.concatenate([r["ratios"] for r in reports]))
        cut = int(0.25 * len(x))
        iqm = x[cut : len(x) - cut].mean()
        assert got[5] == f"{iqm:.3f}"
        assert got[6].endswith("(seeds)")
        lo, hi = (float(x) for x in got[6].split(" ")[0].split("–"))
        assert lo <= iqm <= hi
    assert table["fourier"][8] == "–"
    p = float(table["paper"][8].split(" ")[0])
    assert 0.0 <= p <= 1.0


def test_one_seeds_wilson_interval_is_the_trainers():
    out = run(arm("one", PAPER[:1]))
    assert out.returncode == 0, out.stderr
    got = rows(out.stdout)["one"]
    c = json.loads((PAPER[0] / "eval-test.json").read_text())["versus_oracle"]["completion"]
    assert got[3] == f"{100 * c['lo']:.1f}–{100 * c['hi']:.1f} %"
    assert got[6].endswith("(missions)")


def test_refuses_other_missions_and_malformed_arms(tmp_path):
    other = tmp_path / "other"
    shutil.copytree(PAPER[1], other)
    report = json.loads((other / "eval-test.json").read_text())
    report["missions"]["first_seed"] += 1
    (other / "eval-test.json").write_text(json.dumps(report))
    out = run(arm("a", PAPER[:1]), arm("b", [other]))
    assert out.returncode != 0 and "missions" in out.stderr and str(other) in out.stderr
    out = run("no-equals-sign")
    assert out.returncode != 0 and "NAME=DIR" in out.stderr
    out = run(arm("a", [tmp_path / "missing"]))
    assert out.returncode != 0 and "eval-test.json" in out.stderr
