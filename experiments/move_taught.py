#!/usr/bin/env python3
"""A move teaching's per-seed table (EXPERIMENTS.md, "kinevo's move"): the taught network alone
on 50 held-out placements — held through the table-off window, placed at the goal, `move`,
`grasp`, fitness — and the teaching's seconds, from the run directories that
experiments/teaching-ablation.sh leaves (DIR/seed-K/taught-50.json and teaching-seconds).
Seeds named in UNTUNED are listed apart and left out of the mean of the others.
  python3 experiments/move_taught.py DIR [--untuned 6,7] [--json out.json] [--txt out.txt]"""
import argparse
import json
import pathlib

from seed_tables import emit, mean_sd, spread


def row(run):
    e = json.loads((run / "taught-50.json").read_text())
    seconds = run / "teaching-seconds"
    return {
        "seed": int(run.name.removeprefix("seed-")),
        "held": e["held"],
        "placed": e["placed"],
        "move": e["components"]["move"]["mean"],
        "grasp": e["components"]["grasp"]["mean"],
        "fitness": e["fitness"]["mean"],
        "teaching_seconds": float(seconds.read_text()) if seconds.exists() else None,
    }


def line(r):
    s = r["teaching_seconds"]
    return (f"| {r['seed']} | {r['held']} | {r['placed']} | {r['move']:.3f} | {r['grasp']:.3f} | "
            f"{r['fitness']:.3f} | {'' if s is None else round(s)} |")


def mean_line(label, rows):
    def ms(key, *args):
        return mean_sd(rows, key, *args)
    seconds = [r["teaching_seconds"] for r in rows if r["teaching_seconds"] is not None]
    s = "" if not seconds else "{:.0f} ± {:.0f}".format(*spread(seconds))
    return (f"| {label} | {ms('held', 2, '.0f', ' %')} | {ms('placed', 2, '.0f', ' %')} | "
            f"{ms('move')} | {ms('grasp')} | {ms('fitness')} | {s} |")


def main():
    p = argparse.ArgumentParser()
    p.add_argument("dir", type=pathlib.Path)
    p.add_argument("--untuned", default="")
    p.add_argument("--json", type=pathlib.Path)
    p.add_argument("--txt", type=pathlib.Path)
    a = p.parse_args()
    untuned = {int(s) for s in a.untuned.split(",") if s}
    rows = sorted((row(d) for d in a.dir.glob("seed-*") if (d / "taught-50.json").exists()),
                  key=lambda r: r["seed"])
    tuned = [r for r in rows if r["seed"] not in untuned]
    apart = [r for r in rows if r["seed"] in untuned]
    out = ["| seed | held (of 50) | placed (of 50) | move | grasp | fitness | teaching s |",
           "|---|---|---|---|---|---|---|"]
    out += [line(r) for r in tuned]
    if tuned:
        out.append(mean_line("mean ± sd", tuned))
    out += [line(r).replace(f"| {r['seed']} |", f"| {r['seed']} (untuned) |", 1) for r in apart]
    if len(apart) > 1:
        out.append(mean_line("untuned mean ± sd", apart))
    emit("\n".join(out), rows, a.txt, a.json)


if __name__ == "__main__":
    main()
