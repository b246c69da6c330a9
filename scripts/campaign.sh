#!/usr/bin/env bash
# The reproduction campaign of docs/RESULTS.md: the paper preset of every experiment, into
# results/ (runs under results/jobs/paper/<name>/) with every finished run shipped as
# models/<name>/. Resumable: run it again after an interruption and it continues each unfinished
# run from its last checkpoint (every 100 episodes) and skips finished ones.
# Usage: scripts/campaign.sh [EXPERIMENT ...]   (default: e2 e3 e5 e6 e8 e4 e1 e6-nlos e7 e9 e10,
# in that order)
# Environment:
#   TRAINER    the trainer binary (default target/release/trainer)
#   THREADS    update threads per run (default 1, so that the machine stays usable beside it; 0: all
#              cores)
#   PRECISION  f32 (the default) or bf16; a job keeps the precision it started in
#   LANES      training runs at once (default 1). With N > 1 the campaign runs as N processes
#              (lanes), each going through the experiments in order with `trainer experiment
#              --no-wait`: a lane skips a job another lane is working on (its lock) and takes the
#              next, in this experiment or the next one, so no lane idles while jobs are left.
#              A lane writes an experiment's tables when it finds all its jobs done; once every
#              lane is done, one more pass runs each experiment again, training only what the
#              lanes left (normally nothing) and writing every experiment's tables, those whose
#              last job ended in another experiment's lane among them. On a 2-core AMD EPYC two
#              lanes of one thread made 1.6 times the updates per second of one run on two
#              threads (trainer bench, docs/RESULTS.md).
#   PRESET     paper (the default) or quick (minutes: checks the machinery; nothing is shipped)
#   SEEDS      trainer seeds per job (default: the preset's, paper 5 and quick 1); seed s > 0 of a
#              job is <job>-s<s>
set -euo pipefail
cd "$(dirname "$0")/.."
trainer=${TRAINER:-target/release/trainer}
threads=${THREADS:-1}
precision=${PRECISION:-f32}
lanes=${LANES:-1}
preset=${PRESET:-paper}
seeds=()
if [[ -n ${SEEDS:-} ]]; then
  if ! [[ $SEEDS =~ ^[1-9][0-9]*$ ]]; then
    echo "campaign: SEEDS must be a positive integer, not '$SEEDS'" >&2
    exit 2
  fi
  seeds=(--seeds "$SEEDS")
fi
if ! [[ $lanes =~ ^[1-9][0-9]*$ ]]; then
  echo "campaign: LANES must be a positive integer, not '$lanes'" >&2
  exit 2
fi
case $preset in
  paper) ship=(--models models) ;;
  quick) ship=() ;;
  *)
    echo "campaign: PRESET must be paper or quick, not '$preset'" >&2
    exit 2
    ;;
esac
if [[ $# -eq 0 ]]; then
  set -- e2 e3 e5 e6 e8 e4 e1 e6-nlos e7 e9 e10
fi
args_of() {
  args=(experiment "$1" --preset "$preset" --out "results/$1-$preset" "${ship[@]}"
    --threads "$threads" --precision "$precision" "${seeds[@]}")
}
if ((lanes == 1)); then
  for e in "$@"; do
    echo "== $(date -u +%FT%TZ) $e"
    args_of "$e"
    "$trainer" "${args[@]}"
  done
  echo "== $(date -u +%FT%TZ) campaign finished"
  exit 0
fi
pids=()
for ((l = 0; l < lanes; l++)); do
  (
    for e in "$@"; do
      echo "== $(date -u +%FT%TZ) $e (lane $l)"
      args_of "$e"
      "$trainer" "${args[@]}" --no-wait
    done
  ) &
  pids+=($!)
done
failed=0
for p in "${pids[@]}"; do
  wait "$p" || failed=1
done
if ((failed)); then
  echo "campaign: a lane failed (its output above); rerun to resume" >&2
  exit 1
fi
# Every lane is done: this pass trains only what they left (normally nothing) and writes every
# experiment's tables.
for e in "$@"; do
  echo "== $(date -u +%FT%TZ) $e (tables)"
  args_of "$e"
  "$trainer" "${args[@]}"
done
echo "== $(date -u +%FT%TZ) campaign finished"
