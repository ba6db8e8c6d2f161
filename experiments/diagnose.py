#!/usr/bin/env python3
"""Replays the last generation's elite (candidates 0..9: the previous generation's ten best, best
first) on that generation's placements and says where the ball went.
usage: diagnose.py KINEVO RUN_DIR [RUN_DIR...]"""
import csv, math, os, re, subprocess, sys, tempfile, tomllib
TABLE_TOP, R = -0.0826, 0.035  # the scene's defaults (sim-core/src/experiment.rs)
TABLE_X, TABLE_Y = (-0.676, -0.276), (-0.35, 0.35)
GOAL = (-0.43, 0.0)
kinevo = sys.argv[1]

def replay(run, ind):
    out = tempfile.mkdtemp(prefix="replay-")
    p = subprocess.run([kinevo, "replay", "--run-dir", run, "-i", str(ind), "--out-dir", out],
                       capture_output=True, text=True)
    if p.returncode != 0:
        sys.exit(f"{run} -i {ind}: replay failed: {p.stderr[-300:]}")
    comps = {}
    for line in p.stdout.splitlines():
        m = re.match(r"trial (\d+): (.*) — (.*)", line)
        if m:
            comps[int(m.group(1))] = {kv.split()[0]: float(kv.split()[1]) for kv in m.group(2).split(", ")}
            if "DIFFERENT" in m.group(3):
                print(f"{run} -i {ind}: trial {m.group(1)} replays DIFFERENT from its record")
    task = tomllib.load(open(os.path.join(run, "experiment.toml"), "rb"))["task"]
    # The step before the table goes away: what the arm did with the ball while it could.
    off = task.get("table_off_at", task["steps"] - task.get("table_off_steps", 0))
    near = task.get("grasp_success_distance", 0.08)
    trials = []
    for f in sorted(f for f in os.listdir(out) if f.endswith(".csv")):
        k = int(re.search(r"-t(\d+)\.csv", f).group(1))
        rows = list(csv.DictReader(open(os.path.join(out, f))))
        ball = [[float(r[c]) for c in ("ball_x", "ball_y", "ball_z")] for r in rows]
        palm = [[float(r[c]) for c in ("palm_x", "palm_y", "palm_z")] for r in rows]
        before = min(off - 1, len(rows) - 1)
        b0, bt, b1 = ball[0], ball[before], ball[-1]
        on = TABLE_X[0] < bt[0] < TABLE_X[1] and TABLE_Y[0] < bt[1] < TABLE_Y[1]
        half = rows[len(rows) // 2:]
        trials.append(dict(
            c=comps[k],
            # where the ball was at the last step with the table there
            off_table=bt[2] < TABLE_TOP - 0.03 or not on,
            in_hand=math.dist(bt, palm[before]) < near,
            lifted=max(b[2] for b in ball[:before + 1]) > TABLE_TOP + R + 0.03,
            # towards the body is +x: the robot stands at x = 0, the table lies at x < 0
            pulled=max(b[0] for b in ball[:before + 1]) - b0[0],
            goal=math.hypot(b1[0] - GOAL[0], b1[1] - GOAL[1]),
            wrist=math.degrees(sum(float(r["wrist_prosup"]) for r in half) / len(half)),
        ))
    return trials

mean = lambda v: sum(v) / len(v) if v else float("nan")
for run in sys.argv[2:]:
    for label, inds in (("best", ["best"]), ("elite 0-9", range(10))):
        t = [x for i in inds for x in replay(run, i)]
        n = len(t)
        comps = ", ".join(f"{k} {mean([x['c'][k] for x in t]):.3f}" for k in ("dist", "touch", "grasp", "grasp_succ", "force", "move"))
        print(f"{run} [{label}, {n} trials] at the last step with the table: ball off the table "
              f"{sum(x['off_table'] for x in t)}, in the hand (within the grasp_succ distance) "
              f"{sum(x['in_hand'] for x in t)}, lifted > 3 cm at some step {sum(x['lifted'] for x in t)}; "
              f"held through the table-off test {sum(x['c']['grasp_succ'] >= 1 for x in t)}; "
              f"ball pulled towards the body by {mean([x['pulled'] for x in t])*100:.1f} cm (mean of the maxima); "
              f"at the end {mean([x['goal'] for x in t])*100:.1f} cm from the move goal; "
              f"wrist pro/supination over the 2nd half {mean([x['wrist'] for x in t]):.0f}° "
              f"({min(x['wrist'] for x in t):.0f}..{max(x['wrist'] for x in t):.0f}); {comps}")
