#!/usr/bin/env bash
# The teaching ablation of EXPERIMENTS.md ("Teaching that survives closed loop"): every variant
# of experiments/teaching-ablation/ taught on seeds 1-3, its taught network alone scored on 50
# held-out placements (kinevo evaluate -i taught). One generation of evolution runs only so that
# the run directory is complete; the figures are the taught network's.
#   experiments/teaching-ablation.sh [OUT_DIR]    (default runs/teaching-ablation)
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-runs/teaching-ablation}
kinevo=${KINEVO:-target/release/kinevo}
seeds=${SEEDS:-"1 2 3"}
variants=${VARIANTS:-"thesis finger dagger dagger-h30 dagger-finger-h30 dagger-finger-h30-offset"}
mkdir -p "$out"
for v in $variants; do
  for s in $seeds; do
    dir="$out/$v/seed-$s"
    if [ ! -f "$dir/taught-50.json" ]; then
      rm -rf "$dir"; mkdir -p "$(dirname "$dir")"
      start=$(date +%s.%N)
      "$kinevo" run -e "experiments/teaching-ablation/$v.toml" --seed "$s" -g 1 --workers 1 --run-dir "$dir" \
        > "$dir.log" 2>&1
      "$kinevo" evaluate --run-dir "$dir" -i taught --placements 50 --json --per-trial > "$dir/taught-50.json"
      # The teaching's own cost, from kinevo teach's summary line ("..., 12.3 s").
      grep -o 'MSE [^,]*, [0-9.]* s' "$dir.log" | tail -1 | grep -o '[0-9.]* s$' \
        | tr -d ' s' > "$dir/teaching-seconds"
      echo "$v seed $s: $(python3 -c "import json,sys; e=json.load(open('$dir/taught-50.json')); print('held', e['held'], 'of', e['placements'])")"
    fi
  done
done
python3 experiments/teaching_ablation.py "$out"
