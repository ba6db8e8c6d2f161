"""What the per-seed table scripts (move_taught.py, move_evolution.py) share: mean ± sd over
seeds, formatted as EXPERIMENTS.md writes it, and where a table goes."""
import json
import statistics


def spread(values):
    mean = statistics.fmean(values)
    sd = statistics.stdev(values) if len(values) > 1 else 0.0
    return mean, sd


def mean_sd(rows, key, scale=1.0, fmt=".3f", unit=""):
    """`rows`' `key` (times `scale`) as "mean unit ± sd"; counts of 50 as per cent: scale 2."""
    m, sd = spread([r[key] * scale for r in rows])
    return f"{m:{fmt}}{unit} ± {sd:{fmt}}"


def emit(text, rows, txt=None, json_path=None):
    """Prints the table; writes it to `txt` and the rows to `json_path` when given."""
    print(text)
    if txt:
        txt.write_text(text + "\n")
    if json_path:
        json_path.write_text(json.dumps(rows, indent=1))
