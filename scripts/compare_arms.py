#!/usr/bin/env python3
"""Arms of trainer seeds compared on one mission set, with intervals: for each arm (a name and its
run directories or model folders, one per trainer seed) the missions completed (pooled, with the
Wilson 95 % interval, and per seed), the IQM of the per-mission time over the Oracle's (rliable's
stratified bootstrap over the seeds, through `trainer aggregate`), its median, and the probability
that the first arm is faster on a mission than each other arm. Reads each folder's
`eval-<set>.json` (`trainer eval --checkpoint DIR --set test` writes it); every report must be of
the same missions. Standard library only.

    scripts/compare_arms.py fourier=models/k25-fourier,models/k25-fourier-s1 \\
        paper=models/k25,models/k25-s1 [--set test] [--trainer target/release/trainer]
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path


def wilson(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval of k successes in n trials."""
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return c - h, c + h


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("arms", nargs="+", help="NAME=DIR[,DIR...]: an arm and its seeds' folders")
    p.add_argument("--set", default="test", help="the mission set (eval-<set>.json): test, validation, paper")
    p.add_argument("--trainer", default="target/release/trainer", help="the trainer binary (for `aggregate`)")
    a = p.parse_args()
    arms: dict[str, list[dict]] = {}
    missions = None
    for spec in a.arms:
        name, sep, dirs = spec.partition("=")
        if not sep or not name or not dirs:
            p.error(f"{spec!r}: an arm is NAME=DIR[,DIR...]")
        if name in arms:
            p.error(f"{name}: named twice")
        arms[name] = []
        for d in dirs.split(","):
            f = Path(d) / f"eval-{a.set}.json"
            try:
                r = json.loads(f.read_text())
            except (OSError, ValueError) as e:
                p.error(f"{f}: {e} (trainer eval --checkpoint {d} --set {a.set} writes it)")
            v = r.get("versus_oracle")
            if v is None:
                p.error(f"{f}: no paired Oracle flights (evaluated with --no-oracle)")
            if missions is None:
                missions = (f, r["missions"])
            elif r["missions"] != missions[1]:
                p.error(f"{f}: missions {r['missions']}, not {missions[0]}'s {missions[1]}")
            arms[name].append({"dir": d, "ratios": v["ratios"], "completed": v["completed"], "n": v["missions"]})
    scores = {"arms": {n: [s["ratios"] for s in seeds] for n, seeds in arms.items()}, "taus": [1.0]}
    out = subprocess.run(
        [a.trainer, "--log", "warn", "aggregate", "--scores", "-"],
        input=json.dumps(scores),
        capture_output=True,
        text=True,
    )
    if out.returncode != 0:
        sys.exit(f"compare_arms: {a.trainer} aggregate failed: {out.stderr.strip()}")
    agg = json.loads(out.stdout)
    names = list(arms)
    print(f"missions: {missions[1]}")
    print()
    print(
        "| arm | seeds | completed | 95 % interval | per seed | time / Oracle's (IQM) | 95 % interval (over) "
        f"| median | P({names[0]} better) |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for n in names:
        seeds, s = arms[n], agg["arms"][n]
        k, m = sum(x["completed"] for x in seeds), sum(x["n"] for x in seeds)
        lo, hi = wilson(k, m)
        iqm = s["iqm"]
        imp = agg["improvement"].get(f"{names[0]}<{n}")
        better = f"{imp['point']:.2f} [{imp['lo']:.2f}, {imp['hi']:.2f}]" if imp and n != names[0] else "–"
        print(
            f"| {n} | {len(seeds)} | {k}/{m} | {100 * lo:.1f}–{100 * hi:.1f} % | "
            f"{', '.join(str(x['completed']) for x in seeds)} | {iqm['point']:.3f} | "
            f"{iqm['lo']:.3f}–{iqm['hi']:.3f} ({s['interval_over']}) | {s['median']:.3f} | {better} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
