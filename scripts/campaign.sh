#!/usr/bin/env bash
# The reproduction campaign of docs/RESULTS.md: the paper preset of every experiment, one training
# run at a time, into results/ (runs under results/jobs/paper/<name>/) with every finished run
# shipped as models/<name>/. Resumable: run it again after an interruption and it continues the
# unfinished run from its last checkpoint (every 100 episodes) and skips finished ones.
# Usage: scripts/campaign.sh [EXPERIMENT ...]   (default: e2 e3 e5 e6 e8 e4 e1 e6-nlos e7 e9 e10,
# in that order)
# Environment: TRAINER (default target/release/trainer), THREADS (update threads per run,
# default 1 so that the machine stays usable beside it; 0: all cores), PRECISION (f32, the
# default, or bf16; a job keeps the precision it started in).
set -euo pipefail
cd "$(dirname "$0")/.."
trainer=${TRAINER:-target/release/trainer}
threads=${THREADS:-1}
precision=${PRECISION:-f32}
if [[ $# -eq 0 ]]; then
  set -- e2 e3 e5 e6 e8 e4 e1 e6-nlos e7 e9 e10
fi
for e in "$@"; do
  echo "== $(date -u +%FT%TZ) $e"
  "$trainer" experiment "$e" --preset paper --out "results/$e-paper" --models models \
    --threads "$threads" --precision "$precision"
done
echo "== $(date -u +%FT%TZ) campaign finished"
