#!/usr/bin/env bash
# The taught run's speed on the two backends, side by side: configs/teacher-k25.toml (the Oracle
# as teacher, labels of every state the learner visits, the cloning term at weight 100) cut to a
# short run (20 demonstrations, a 300-step clone, 10 episodes, no validation), flown on the fused
# and on the reference backend in alternating rounds on one thread each. Prints, per run, the
# updates per second of the online episodes after the first (the teacher's labelling included,
# which costs both backends the same).
#
#   scripts/taught-speed.sh [ROUNDS]        (default 2; needs target/release/trainer)
set -euo pipefail
cd "$(dirname "$0")/.."
rounds="${1:-2}"
trainer="${TRAINER:-target/release/trainer}"
[ -x "$trainer" ] || { echo "no $trainer: build it with 'cargo release-bins'" >&2; exit 1; }
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
for b in fused reference; do
  sed -e "s|^run_dir = .*|run_dir = \"$work/run-$b\"|" \
      -e 's|^episodes = 400$|episodes = 10|' \
      -e "s|^backend = \"reference\"$|backend = \"$b\"|" \
      -e 's|^demos = 200$|demos = 20|' \
      -e 's|^pretrain_steps = 5000$|pretrain_steps = 300|' \
      -e 's|^every = 10$|every = 0|' \
      -e 's|^patience = 8$|patience = 0|' \
      configs/teacher-k25.toml > "$work/$b.toml"
  grep -q "^backend = \"$b\"$" "$work/$b.toml" && grep -q '^episodes = 10$' "$work/$b.toml" \
    || { echo "configs/teacher-k25.toml changed: this script's edits no longer apply" >&2; exit 1; }
done
for round in $(seq 1 "$rounds"); do
  for b in fused reference; do
    rm -rf "$work/run-$b"
    if ! "$trainer" train --config "$work/$b.toml" --threads 1 --no-progress --log warn \
        > "$work/$b.log" 2>&1; then
      echo "$b: the run failed" >&2
      tail -n 20 "$work/$b.log" >&2
      exit 1
    fi
    python3 - "$b" "$round" "$work/run-$b/metrics.csv" <<'PY'
import csv
import sys

backend, round_, path = sys.argv[1:]
rows = list(csv.DictReader(open(path)))
first, last = rows[0], rows[-1]
updates = int(last["updates"]) - int(first["updates"])
seconds = float(last["wall_s"]) - float(first["wall_s"])
print(
    f"round {round_} {backend:>9}: {updates} updates in {seconds:.1f} s over episodes "
    f"{int(first['episode']) + 1} to {last['episode']}: {updates / seconds:.1f} updates/s"
)
PY
  done
done
