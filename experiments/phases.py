#!/usr/bin/env python3
"""Follows the recurrent phase units of a run's generation-0 candidate 0 (close to the taught
network: zero genes) and of the last best, trial by trial: when the phase code first leaves
approach (every unit below 0.5), when the palm first touches the ball, and the codes it goes
through (each unit read as on above 0.5). The teacher's sequence is approach 000, close 001,
lift 011, carry 010, lower 110, hold 111, release 101 (network::phase_code, Gray code over 3).
usage: phases.py KINEVO RUN_DIR [RUN_DIR...]"""
import csv, glob, json, os, subprocess, sys, tempfile
kinevo = sys.argv[1]
for run in sys.argv[2:]:
    last = sum(1 for _ in open(os.path.join(run, "history.jsonl"))) - 1
    for generation, individual in ((0, "0"), (last, "best")):
        out = tempfile.mkdtemp(prefix="phases-")
        p = subprocess.run([kinevo, "replay", "--run-dir", run, "-g", str(generation), "-i", individual,
                            "--out-dir", out], capture_output=True, text=True)
        if p.returncode != 0:
            sys.exit(f"{run}: replay failed: {p.stderr[-300:]}")
        for f in sorted(glob.glob(os.path.join(out, "*.csv"))):
            rows = list(csv.DictReader(open(f)))
            units = sorted(c for c in rows[0] if c.startswith("phase_"))
            code = lambda r: "".join("1" if float(r[u]) > 0.5 else "0" for u in units)
            codes = []
            for r in rows:
                if not codes or codes[-1] != code(r):
                    codes.append(code(r))
            leave = next((int(r["step"]) for r in rows if code(r) != "0" * len(units)), None)
            touch = next((int(r["step"]) for r in rows
                          if any(float(r[c]) > 0.5 for c in r if c.startswith("touch_palm"))), None)
            trial = f.rsplit("-t", 1)[1].removesuffix(".csv")
            print(json.dumps({"run": run, "generation": generation, "individual": individual,
                              "trial": int(trial), "steps": len(rows), "leaves_approach_at": leave,
                              "first_palm_touch": touch, "codes": codes[:8]}))
