#!/usr/bin/env python3
"""The learning curve of training runs in figures: for each run directory given, its episodes,
wall-clock, the first completed episode, the first episode at which the completion rate over the
last 100 episodes reaches 90 %, and the completion rate and mean completion time over its last 100
episodes. Reads each run's metrics.jsonl, or the metrics.csv that a shipped model (models/<name>/)
carries instead (standard library only).

    scripts/learning_summary.py results/precision/k25-f32 results/precision/k25-bf16
"""

import csv
import json
import sys
from pathlib import Path

WINDOW = 100


def records(run: Path) -> tuple[Path, list[dict]]:
    """The run's episodes, from metrics.jsonl or else metrics.csv (numbers and booleans parsed)."""
    jsonl, csv_path = run / "metrics.jsonl", run / "metrics.csv"
    try:
        if jsonl.exists() or not csv_path.exists():
            return jsonl, [json.loads(line) for line in jsonl.read_text().splitlines() if line.strip()]
        with csv_path.open(newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError as e:
        sys.exit(f"learning_summary: {e.filename}: {e.strerror}")

    def value(v: str):
        if v in ("true", "false"):
            return v == "true"
        try:
            return int(v)
        except ValueError:
            return float(v) if v else None

    return csv_path, [{k: value(v) for k, v in r.items()} for r in rows]


def summary(run: Path) -> dict:
    path, recs = records(run)
    if not recs:
        sys.exit(f"learning_summary: {path}: no episodes")
    done = [bool(r["completed"]) for r in recs]
    first = next((r["episode"] for r, d in zip(recs, done, strict=True) if d), None)
    to90 = None
    for i in range(WINDOW, len(recs) + 1):
        if sum(done[i - WINDOW : i]) >= 0.9 * WINDOW:
            to90 = recs[i - 1]["episode"]
            break
    last = recs[-WINDOW:]
    times = [r["completion_time"] for r in last if r["completed"]]
    return {
        "run": str(run),
        "episodes": recs[-1]["episode"],
        "wall_s": recs[-1]["wall_s"],
        "first_completion": first,
        "episode_90pct": to90,
        "last100_completion": sum(r["completed"] for r in last) / len(last),
        "last100_mean_time_s": sum(times) / len(times) if times else None,
    }


def main() -> None:
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    rows = [summary(Path(a)) for a in sys.argv[1:]]
    cols = list(rows[0])
    print("| " + " | ".join(cols) + " |")
    print("|" + " --- |" * len(cols))
    for r in rows:
        cells = []
        for c in cols:
            v = r[c]
            cells.append(f"{v:.2f}" if isinstance(v, float) else str(v))
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
