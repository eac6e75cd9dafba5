#!/usr/bin/env python3
"""The fit of examples/fit/log.csv (the built-in turn at 50 km/h, 100 Hz, no acceleration
columns) with its stamps moved, against a running service (docs/fidelity.md, "Timestamps that
are off"). Each row after the first moves by a uniform +-j of the 10 ms step, for each j and
seed, two ways: the stamps alone (values on the nominal clock, a logger stamping on arrival),
and the values taken at the moved stamps (linear interpolation of the rows: irregular
sampling with true stamps). Prints K_sen, the fit's status, `clock_disagreement` and whether
the stamps' warning was given.

    target/release/tdsteer serve --addr 127.0.0.1:18778 --database sqlite:///tmp/j.db \
        --insecure-no-auth &
    python3 benches/load/stamp_jitter.py http://127.0.0.1:18778
"""

import bisect
import csv
import json
import random
import sys
import urllib.error
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
STEP = 0.01


def call(base, method, path, body):
    req = urllib.request.Request(base + path, data=json.dumps(body).encode(), method=method,
                                 headers={"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(req, timeout=300) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read())


def main():
    base = sys.argv[1] if len(sys.argv) > 1 else "http://127.0.0.1:18778"
    env = json.loads((ROOT / "examples/fit/environment.json").read_text())
    with (ROOT / "examples/fit/log.csv").open(newline="") as f:
        rows = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]
    times = [r["t"] for r in rows]

    def at(t):
        i = min(max(bisect.bisect_right(times, t) - 1, 0), len(rows) - 2)
        a, b = rows[i], rows[i + 1]
        w = (t - a["t"]) / (b["t"] - a["t"])
        return {k: a[k] + (b[k] - a[k]) * w for k in a if k not in ("t", "steering_wheel_angle")}

    _, profile = call(base, "POST", "/v1/drivers", {"name": "stamp jitter"})
    path = f"/v1/drivers/{profile['id']}/fits"
    print("| j | seed | kind | K_sen | status | clock_disagreement us | warned |")
    print("|---|---|---|---|---|---|---|")
    for j in [0.0, 0.001, 0.0025, 0.005, 0.01, 0.05, 0.1]:
        for seed in [1, 2, 3]:
            rng = random.Random(seed)
            moves = [rng.uniform(-j, j) * STEP if i else 0.0 for i in range(len(rows))]
            stamps = [dict(r, t=r["t"] + m) for r, m in zip(rows, moves)]
            sampled = [dict(at(r["t"] + m) if i else r, t=r["t"] + m,
                            steering_wheel_angle=r["steering_wheel_angle"])
                       for i, (r, m) in enumerate(zip(rows, moves))]
            for kind, samples in (("stamps moved", stamps), ("sampled at the stamps", sampled)):
                status, fit = call(base, "POST", path, {"environment": env, "samples": samples})
                if status != 201:
                    print(f"| {j} | {seed} | {kind} | HTTP {status} | | | |")
                    continue
                d = fit["logs"][0].get("clock_disagreement")
                warned = any("stamps disagree" in w for w in fit.get("warnings", []))
                print(f"| {j} | {seed} | {kind} | {fit['parameters']['sensitivity_gain']:.4f} | "
                      f"{fit['status']} | {1e6 * d if d is not None else float('nan'):.2f} | "
                      f"{'yes' if warned else 'no'} |")


if __name__ == "__main__":
    main()
