#!/usr/bin/env python3
"""Where the ball ends in a move task's trials, from `kinevo evaluate --json --per-trial` files.

Every trial is one of:
  placed          at the last step resting on the table within 3 cm of the goal (kinevo's rule,
                  trial::ball_placed; the evaluation's own "placed")
  held up         held through the table-off window and still above resting height at the end
                  (carried, hovering; the "carry and hover" minimum when it is near the goal)
  set down off    held through the window, resting on the table but more than 3 cm from the goal
  dropped         held through the window, ended below the table top (fell or was thrown)
  not held        not held through the table-off window (judged when the table comes back, step
                  220): it fell, which ends the trial — a grasp never made, or a grip that
                  slipped before or while the table was away (`grasp`, a mean over the steps
                  before the window, stays near 0.1 for a grip of 30 steps)
and, for each class, the mean horizontal distance of the ball from the goal at the last step
(balls not held: their mean `grasp` instead). A ball launched towards the goal (§4.7.4) is one not
held that ends near it: the table's absence ends such trials too, so it shows as not held.

usage: move_ends.py EVALUATION.json [EVALUATION.json ...]   (prints one table, all files pooled,
and one row per file)"""
import json, math, sys

# The scene's defaults (sim-core/src/scene.rs, experiment defaults): table top, ball radius, goal.
TABLE_TOP, R = -0.0826, 0.035
GOAL = (-0.43, 0.0)
REST = TABLE_TOP + R
CLASSES = ["placed", "held up", "set down off", "dropped", "not held"]


def classify(trial):
    end = trial["ball_end"]
    off_goal = math.hypot(end[0] - GOAL[0], end[1] - GOAL[1])
    held = trial["components"]["grasp_succ"] > 0
    if trial.get("placed"):
        return "placed", off_goal
    if held:
        if end[2] < TABLE_TOP:
            return "dropped", off_goal
        if end[2] > REST + 0.005:
            return "held up", off_goal
        return "set down off", off_goal
    return "not held", trial["components"]["grasp"]


def table(rows):
    counts = {c: [] for c in CLASSES}
    for trial in rows:
        c, d = classify(trial)
        counts[c].append(d)
    n = len(rows)
    cells = []
    for c in CLASSES:
        ds = counts[c]
        if not ds:
            mean = "–"
        elif c == "not held":
            mean = f"grasp {sum(ds) / len(ds):.2f}"
        else:
            mean = f"{100 * sum(ds) / len(ds):.1f} cm"
        cells.append(f"{c}: {len(ds)}/{n} ({mean})")
    return cells


def main(paths):
    pooled = []
    for p in paths:
        e = json.load(open(p))
        trials = e.get("trials")
        if not trials or "ball_end" not in trials[0]:
            sys.exit(f"{p}: no per-trial ball_end; run kinevo evaluate with --json --per-trial")
        pooled += trials
        print(f"{p}: " + "; ".join(table(trials)))
    print(f"all {len(paths)} files: " + "; ".join(table(pooled)))


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
