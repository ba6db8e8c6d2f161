#!/usr/bin/env python3
"""A move evolution's per-seed table (EXPERIMENTS.md, "kinevo's move"), from run directories
DIR/PREFIX-K (K the seed) that hold the run's history.jsonl and best-50.json (`kinevo evaluate
--placements 50 --json --per-trial` of the last best), with PREFIX-K.seconds beside them (the
run's wall time), and the taught network's held-out figures in TAUGHT/seed-K/taught-50.json.
  python3 experiments/move_evolution.py DIR PREFIX TAUGHT [--json out.json] [--txt out.txt]"""
import argparse
import json
import pathlib

from seed_tables import emit, mean_sd


def seed_row(run, taught):
    best = json.loads((run / "best-50.json").read_text())
    t = json.loads(taught.read_text())
    history = [json.loads(line) for line in (run / "history.jsonl").open()]
    names = history[0]["component_names"]
    held_at = names.index("grasp_succ")
    trials = held = 0
    for g in history:
        for ind in g["individuals"]:
            for trial in ind["trials"]:
                trials += 1
                held += trial["components"][held_at] > 0
    seconds = run.parent / f"{run.name}.seconds"
    return {
        "seed": int(run.name.rsplit("-", 1)[1]),
        "run_s": float(seconds.read_text()) if seconds.exists() else None,
        "generations": len(history),
        "best_held": best["held"],
        "best_placed": best["placed"],
        "best_move": best["components"]["move"]["mean"],
        "best_grasp": best["components"]["grasp"]["mean"],
        "best_fitness": best["fitness"]["mean"],
        "taught_held": t["held"],
        "taught_placed": t["placed"],
        "taught_move": t["components"]["move"]["mean"],
        "final_best": history[-1]["best_fitness"],
        "trials_held": held,
        "trials": trials,
    }


def main():
    p = argparse.ArgumentParser()
    p.add_argument("dir", type=pathlib.Path)
    p.add_argument("prefix")
    p.add_argument("taught", type=pathlib.Path)
    p.add_argument("--json", type=pathlib.Path)
    p.add_argument("--txt", type=pathlib.Path)
    a = p.parse_args()
    runs = sorted((d for d in a.dir.glob(f"{a.prefix}-*")
                   if d.is_dir() and (d / "best-50.json").exists()),
                  key=lambda d: int(d.name.rsplit("-", 1)[1]))
    rows = [seed_row(d, a.taught / f"seed-{d.name.rsplit('-', 1)[1]}" / "taught-50.json")
            for d in runs]
    out = ["| seed | run s | last best, held out: held · placed (of 50) · `move` · `grasp` · fitness "
           "| its taught network: held · placed · `move` | final best (own placements) "
           "| trials that held |", "|---|---|---|---|---|---|"]
    for r in rows:
        s = "" if r["run_s"] is None else f"{r['run_s']:.0f}"
        out.append(
            f"| {r['seed']} | {s} | {r['best_held']} · {r['best_placed']} · {r['best_move']:.3f} · "
            f"{r['best_grasp']:.3f} · {r['best_fitness']:.3f} | {r['taught_held']} · "
            f"{r['taught_placed']} · {r['taught_move']:.3f} | {r['final_best']:.3f} | "
            f"{r['trials_held']:,} of {r['trials']:,} |")
    if rows:
        def ms(key, *args):
            return mean_sd(rows, key, *args)
        out.append(
            f"| mean ± sd | | {ms('best_held', 2, '.0f', ' %')} · {ms('best_placed', 2, '.0f', ' %')} · "
            f"{ms('best_move')} · {ms('best_grasp')} · {ms('best_fitness')} | "
            f"{ms('taught_held', 2, '.0f', ' %')} · {ms('taught_placed', 2, '.0f', ' %')} · "
            f"{ms('taught_move')} | {ms('final_best')} | |")
    emit("\n".join(out), rows, a.txt, a.json)


if __name__ == "__main__":
    main()
