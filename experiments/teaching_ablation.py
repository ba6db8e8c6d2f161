#!/usr/bin/env python3
"""The teaching ablation's table (EXPERIMENTS.md): per variant, over its seeds, the taught
network alone on 50 held-out placements — touched, held, grasp, fitness (mean ± sd over seeds)
and the teaching's cost in seconds. Reads what experiments/teaching-ablation.sh left:
  python3 experiments/teaching_ablation.py runs/teaching-ablation [--json summary.json]"""
import json
import pathlib
import statistics
import sys


def spread(values):
    mean = statistics.fmean(values)
    sd = statistics.stdev(values) if len(values) > 1 else 0.0
    return mean, sd


def main():
    root = pathlib.Path(sys.argv[1])
    rows = {}
    order = ["thesis", "finger", "dagger", "dagger-h30", "dagger-finger-h30", "dagger-finger-h30-offset"]
    for variant in sorted(p for p in root.iterdir() if p.is_dir()):
        per_seed = []
        for seed in sorted(p for p in variant.glob("seed-*") if (p / "taught-50.json").exists()):
            e = json.loads((seed / "taught-50.json").read_text())
            trials = e["placements"]
            cost = float((seed / "teaching-seconds").read_text() or "nan")
            per_seed.append({
                "seed": int(seed.name.split("-")[1]),
                "held": e["held"] / trials,
                "touched": sum(t["components"]["touch"] > 0 for t in e["trials"]),
                "grasp": e["components"]["grasp"]["mean"],
                "touch": e["components"]["touch"]["mean"],
                "fitness": e["fitness"]["mean"],
                "seconds": cost,
            })
        if per_seed:
            rows[variant.name] = per_seed
    names = [n for n in order if n in rows] + [n for n in rows if n not in order]
    print("| teaching | seeds | touched (of 50) | held (of 50) | held % | grasp | fitness | teaching s |")
    print("|---|---|---|---|---|---|---|---|")
    summary = {}
    for name in names:
        r = rows[name]
        held = [x["held"] * 100 for x in r]
        cells = {k: spread([x[k] for x in r]) for k in ("grasp", "fitness", "seconds")}
        hm, hs = spread(held)
        print(f"| {name} | {','.join(str(x['seed']) for x in r)} | "
              f"{' / '.join(str(x['touched']) for x in r)} | "
              f"{' / '.join(str(round(x['held'] * 50)) for x in r)} | {hm:.0f} ± {hs:.0f} | "
              f"{cells['grasp'][0]:.3f} ± {cells['grasp'][1]:.3f} | "
              f"{cells['fitness'][0]:.3f} ± {cells['fitness'][1]:.3f} | "
              f"{cells['seconds'][0]:.0f} ± {cells['seconds'][1]:.0f} |")
        summary[name] = r
    if "--json" in sys.argv:
        out = sys.argv[sys.argv.index("--json") + 1]
        pathlib.Path(out).write_text(json.dumps(summary, indent=1) + "\n")


if __name__ == "__main__":
    main()
