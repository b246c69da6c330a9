#!/usr/bin/env bash
# The learning check that decides the trainer's default precision (docs/RESULTS.md, "f32 and
# bf16"): the paper's configuration at K = 25, 1680 episodes, trained in f32 and in bf16 with the
# same trainer seed, for each seed given. Runs go to results/precision/k25-<precision>[-seed<S>]
# (seed 0 without the suffix), one at a time; a finished run (its stop.json) is skipped, an
# interrupted one resumed from its checkpoint, and one shipped already (models/precision-<run>/
# with its stop.json) is not trained again. Each finished run is evaluated next to the
# baselines and shipped as models/precision-<run>/, and the summary of all runs is printed.
# Usage: scripts/precision-check.sh [SEED ...]   (default: 0 1)
# Environment: TRAINER (default target/release/trainer), THREADS (update threads, default 1).
set -euo pipefail
cd "$(dirname "$0")/.."
trainer=${TRAINER:-target/release/trainer}
threads=${THREADS:-1}
if [[ $# -eq 0 ]]; then
  set -- 0 1
fi
runs=()
for seed in "$@"; do
  for precision in f32 bf16; do
    name="k25-$precision"
    if [[ $seed != 0 ]]; then
      name="$name-seed$seed"
    fi
    dir="results/precision/$name"
    if [[ -f models/precision-$name/stop.json && ! -f $dir/stop.json ]]; then
      # Shipped by an earlier machine: its model folder carries the curve and the evaluation.
      echo "== $name: shipped already in models/precision-$name"
      runs+=("models/precision-$name")
      continue
    fi
    runs+=("$dir")
    if [[ -f $dir/stop.json ]]; then
      echo "== $name: finished already"
    else
      echo "== $(date -u +%FT%TZ) $name"
      if [[ -f $dir/checkpoint.safetensors ]]; then
        "$trainer" train --resume --run-dir "$dir" --threads "$threads" --no-progress
      else
        "$trainer" train --config configs/paper.toml --precision "$precision" --seed "$seed" \
          --run-dir "$dir" --episodes 1680 --threads "$threads" --no-progress
      fi
    fi
    if [[ ! -d models/precision-$name ]]; then
      "$trainer" eval --checkpoint "$dir" --baselines
      "$trainer" export --run-dir "$dir" --out "models/precision-$name"
      cp "$dir/eval-baselines.json" "models/precision-$name/"
    fi
  done
done
scripts/learning_summary.py "${runs[@]}"
