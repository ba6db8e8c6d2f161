#!/usr/bin/env python3
"""The default run's table (EXPERIMENTS.md, "kinevo's grasp"): per seed, the run's wall time, the
taught network and the last best individual on the 50 held-out placements, the final best on
evolution's own placements, and how many of evolution's trials held the ball. Reads run
directories that hold taught-50.json and best-50.json (kinevo evaluate --json) beside a
RUN_DIR.seconds file with the run's wall time:
  python3 experiments/default_run.py runs/default/seed-1 runs/default/seed-2 ... [--json out]"""
import json
import pathlib
import statistics
import sys


def spread(values, digits=3):
    sd = statistics.stdev(values) if len(values) > 1 else 0.0
    return f"{statistics.fmean(values):.{digits}f} ± {sd:.{digits}f}"


def main():
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    if "--json" in sys.argv:
        out = sys.argv[sys.argv.index("--json") + 1]
        args.remove(out)
    else:
        out = None
    rows = []
    for d in map(pathlib.Path, args):
        taught = json.loads((d / "taught-50.json").read_text())
        best = json.loads((d / "best-50.json").read_text())
        held = trials = 0
        final = None
        for line in (d / "history.jsonl").read_text().splitlines():
            r = json.loads(line)
            at = r["component_names"].index("grasp_succ")
            for i in r["individuals"]:
                for t in i["trials"]:
                    trials += 1
                    held += t["components"][at] > 0
            final = r["best_fitness"]
        evolution = sum(json.loads(l)["wall_time_s"] for l in (d / "timing.jsonl").read_text().splitlines())
        rows.append({
            "seed": int(d.name.split("-")[-1]),
            "run_seconds": float(pathlib.Path(f"{d}.seconds").read_text()),
            "evolution_seconds": evolution,
            "taught_held": taught["held"], "taught_grasp": taught["components"]["grasp"]["mean"],
            "taught_fitness": taught["fitness"]["mean"],
            "best_held": best["held"], "best_grasp": best["components"]["grasp"]["mean"],
            "best_fitness": best["fitness"]["mean"], "placements": best["placements"],
            "final_best": final, "trials_held": held, "trials": trials,
        })
    print("| seed | run s (evolution s) | taught: held (of 50) · `grasp` · fitness | last best: held (of 50) · `grasp` · fitness | final best (own placements) | trials that held |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['seed']} | {r['run_seconds']:.0f} ({r['evolution_seconds']:.0f}) | "
              f"{r['taught_held']} · {r['taught_grasp']:.3f} · {r['taught_fitness']:.3f} | "
              f"{r['best_held']} · {r['best_grasp']:.3f} · {r['best_fitness']:.3f} | "
              f"{r['final_best']:.3f} | {r['trials_held']:,} of {r['trials']:,} |")
    pct = lambda k: [100 * r[k] / r["placements"] for r in rows]
    print(f"| mean ± sd | | {spread(pct('taught_held'), 0)} % · {spread([r['taught_grasp'] for r in rows])} | "
          f"{spread(pct('best_held'), 0)} % · {spread([r['best_grasp'] for r in rows])} · "
          f"{spread([r['best_fitness'] for r in rows])} | {spread([r['final_best'] for r in rows])} | |")
    if out:
        pathlib.Path(out).write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
