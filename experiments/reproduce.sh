#!/usr/bin/env bash
# Re-runs every experiment of EXPERIMENTS.md and redraws experiments/results/ from the runs.
#
#   experiments/reproduce.sh                  the lengths EXPERIMENTS.md reports (219 minutes
#                                             of evolution on one core, plus teaching)
#   KINEVO_FULL=1 experiments/reproduce.sh    every preset at its own, the thesis', length
#
# Environment:
#   KINEVO    the kinevo binary (default: target/release/kinevo, built here)
#   SWEEPS    where the sweeps' run directories go (default: runs/sweeps)
#   SEEDS     the seeds of every sweep (default: 1..3)
#   WORKERS   worker threads per run (default: every core)
#   RESULTS   where the figures and summaries go (default: experiments/results)
#
# Every step can be repeated: a sweep skips its finished seeds and resumes an unfinished one,
# so a stopped reproduction is continued by running this again. On a cluster, run each sweep
# as a job array instead (deploy/slurm/sweep.sbatch) and then only the report part below
# (KINEVO_REPORT_ONLY=1).
set -euo pipefail
shopt -s nullglob
cd "$(dirname "$0")/.."

if [ -z "${KINEVO:-}" ]; then
  cargo build --release --locked
  KINEVO=target/release/kinevo
fi
sweeps=${SWEEPS:-runs/sweeps}
seeds=${SEEDS:-1..3}
results=${RESULTS:-experiments/results}
workers=()
if [ -n "${WORKERS:-}" ]; then workers=(--workers "$WORKERS"); fi
mkdir -p "$sweeps" "$results"

# The generations this machine ran (EXPERIMENTS.md says why each is shorter than the thesis').
declare -A generations=(
  [grasp-pure]=40
  [grasp-combined]=100
  [grasp-combined-small]=50
  [grasp-combined-force]=50
  [move-combined]=40
  [move-combined-mixed]=20
  [move-recurrent]=40
  [move-alternating]=20
  [grasp-demo-distance]=50
)
presets=(reach-taught grasp-pure grasp-combined grasp-combined-small grasp-combined-force move-combined move-combined-mixed move-recurrent move-alternating grasp-demo-distance)

if [ -z "${KINEVO_REPORT_ONLY:-}" ]; then
  for p in "${presets[@]}"; do
    length=()
    if [ -z "${KINEVO_FULL:-}" ] && [ -n "${generations[$p]:-}" ]; then length=(--generations "${generations[$p]}"); fi
    "$KINEVO" sweep --experiment "$p" --seeds "$seeds" "${length[@]}" "${workers[@]}" --run-dir "$sweeps/$p"
  done
fi

# Reaching: the taught network against the untaught (zero-weight) one, on 100 held-out placements.
for dir in "$sweeps"/reach-taught/seed-*; do
  seed=${dir##*/seed-}
  for network in taught zero; do
    "$KINEVO" evaluate --run-dir "$dir" --individual "$network" --placements 100 --json > "$results/reach-taught-$network-seed$seed.json"
  done
done

# Grasping: what the taught network does before any evolution (the combined runs' starting
# point; small and force share its teaching, which depends on the task and the seed only).
for dir in "$sweeps"/grasp-combined/seed-*; do
  seed=${dir##*/seed-}
  "$KINEVO" evaluate --run-dir "$dir" --individual taught --placements 100 --json > "$results/grasp-taught-seed$seed.json"
done

# Where the ball went: the last generation's elite of every run replayed (EXPERIMENTS.md's
# explanations of where kinevo and the thesis differ).
for p in "${presets[@]}"; do
  [ "$p" = reach-taught ] && continue
  case $p in move-recurrent|move-alternating|grasp-demo-distance) continue ;; esac   # beyond the thesis: below
  python3 experiments/diagnose.py "$KINEVO" "$sweeps/$p"/seed-*
done > "$results/replays.txt"
python3 experiments/offspring.py "$sweeps"/grasp-* "$sweeps"/move-* > "$results/offspring.txt"

# The figures, the tables (text and JSON) and the per-generation summaries they are drawn from.
report() {
  local name=$1
  shift
  "$KINEVO" report "$@" --out "$results/$name.png" --csv "$results/$name.csv" \
    --json-file "$results/$name.json" > "$results/$name.txt"
  cat "$results/$name.txt"
}
report grasp "$sweeps/grasp-pure" "$sweeps/grasp-combined" "$sweeps/grasp-combined-small" "$sweeps/grasp-combined-force"
report move "$sweeps/move-combined" "$sweeps/move-combined-mixed"
report reach "$sweeps/reach-taught"

# Beyond the thesis (EXPERIMENTS.md): each chapter-5 preset beside its baseline at the same budget,
# the taught network and the last best of every seed on 50 held-out placements, and the recurrent elite replayed.
for p in move-combined move-recurrent move-combined-mixed move-alternating grasp-combined-small grasp-demo-distance; do
  for dir in "$sweeps/$p"/seed-*; do
    seed=${dir##*/seed-}
    for network in taught best; do
      "$KINEVO" evaluate --run-dir "$dir" --individual "$network" --placements 50 --json > "$results/beyond-$p-$network-seed$seed.json"
    done
  done
done
python3 experiments/diagnose.py "$KINEVO" "$sweeps/move-recurrent"/seed-* > "$results/beyond-move-recurrent-replays.txt"
python3 experiments/phases.py "$KINEVO" "$sweeps/move-recurrent"/seed-* > "$results/beyond-move-recurrent-phases.jsonl"
report beyond-move-recurrent "$sweeps/move-combined" "$sweeps/move-recurrent"
python3 experiments/diagnose.py "$KINEVO" "$sweeps/move-alternating"/seed-* > "$results/beyond-move-alternating-replays.txt"
report beyond-move-alternating "$sweeps/move-combined-mixed" "$sweeps/move-alternating"
report beyond-grasp-demo-distance "$sweeps/grasp-combined-small" "$sweeps/grasp-demo-distance"
