#!/usr/bin/env bash
# Evolution ablations from teaching that already ran (EXPERIMENTS.md, "kinevo's move"): each
# variant of experiments/evolution-ablation/ evolved on seeds 1-3 from TAUGHT/seed-K/teaching.json
# (a run of experiments/teaching-ablation.sh, so nothing is taught twice), with 2 workers; its
# last best then scored on 50 held-out placements (kinevo evaluate --per-trial) into
# OUT/VARIANT/seed-K/best-50.json, the run's wall time in OUT/VARIANT/seed-K.seconds, as
# experiments/move_evolution.py reads them.
#   experiments/evolution-ablation.sh TAUGHT_DIR [OUT_DIR]    (default runs/evolution-ablation)
# The variant's [teaching.*] tables are replaced by `[teaching] file = ...`: the teaching is the
# file's, and every other line of the variant is what runs. GENERATIONS=N runs N generations
# instead of the variant's (kinevo run -g N).
set -euo pipefail
cd "$(dirname "$0")/.."
taught=${1:?the teaching runs: DIR/seed-K/teaching.json}
out=${2:-runs/evolution-ablation}
kinevo=${KINEVO:-target/release/kinevo}
seeds=${SEEDS:-"1 2 3"}
variants=${VARIANTS:?which variants of experiments/evolution-ablation/}
length=()
if [ -n "${GENERATIONS:-}" ]; then length=(-g "$GENERATIONS"); fi
mkdir -p "$out"
for v in $variants; do
  for s in $seeds; do
    dir="$out/$v/seed-$s"
    if [ ! -f "$dir/best-50.json" ]; then
      rm -rf "$dir"; mkdir -p "$(dirname "$dir")"
      file=$(realpath "$taught/seed-$s/teaching.json")
      # Drop every [teaching...] table, then name the teaching file.
      awk '/^\[/{skip = ($0 ~ /^\[teaching/)} !skip' "experiments/evolution-ablation/$v.toml" \
        > "$dir.toml"
      printf '\n[teaching]\nfile = "%s"\n' "$file" >> "$dir.toml"
      start=$(date +%s.%N)
      "$kinevo" run -e "$dir.toml" --seed "$s" ${length[@]+"${length[@]}"} --workers 2 --run-dir "$dir" > "$dir.log" 2>&1
      python3 -c "import time; print(round(time.time() - $start, 1))" > "$dir.seconds"
      "$kinevo" evaluate --run-dir "$dir" --placements 50 --json --per-trial > "$dir/best-50.json"
      echo "$v seed $s: $(python3 -c "import json; e=json.load(open('$dir/best-50.json')); print('held', e['held'], 'placed', e.get('placed'), 'of', e['placements'], 'move %.3f' % e['components']['move']['mean'])")"
    fi
  done
done
