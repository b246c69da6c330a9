#!/usr/bin/env bash
# The main job on the embedded default: installs what it needs (scripts/setup.sh: the lean set-up,
# only the libtorch the trainer links), then a short TD3-TDCTM training run
# (configs/quickstart.toml) against an env-server the trainer starts for you, the paper's
# 25-episode evaluation of the trained policy next to Scan, ACO, RRT, Greedy and the Oracle on the
# same scenario and episodes, the best learner we ship (models/k25-fourier) flown beside the
# paper's (models/k25) on the 100 test missions, and the plots (learning curves, a trajectory).
# Usage: ./run.sh [RUN_DIR]   (default: runs/quickstart-<date>-<time>)
set -euo pipefail
cd "$(dirname "$0")"
scripts/setup.sh
cargo release-bins   # the alias in .cargo/config.toml: trainer, env-server, env-demo in one build
run_dir=${1:-runs/quickstart-$(date +%Y%m%d-%H%M%S)}
trainer=target/release/trainer
echo "== training (configs/quickstart.toml) into $run_dir"
"$trainer" train --config configs/quickstart.toml --run-dir "$run_dir"
echo "== evaluation: 25 episodes, deterministic policy, next to the baselines on the same episodes"
"$trainer" eval --checkpoint "$run_dir" --baselines
echo "== the best learner we ship, beside the paper's TD3-TDCTM: K = 25, the 100 test missions (each"
echo "   run's config took 13-15 min on one thread, too long for this quickstart: docs/RESULTS.md)"
for model in models/k25 models/k25-fourier; do
  echo "-- $model"
  "$trainer" --log warn eval --checkpoint "$model" --set test --out "$run_dir/eval-test-${model#models/}.json" \
    | grep -E '^policy|completed |IQM'
done
echo "== plots"
"$trainer" plot --run-dir "$run_dir"
echo "done: $run_dir holds config.toml, checkpoint.safetensors, metrics.{jsonl,csv}, TensorBoard event files, eval.json, eval-baselines.json, eval-test-k25*.json and the PNGs"
