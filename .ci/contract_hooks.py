"""Schemathesis hooks for .ci/contract: logs a driver could have produced, for the fit.

A fit refuses a log that no driver could have written: its times must increase on a clock no
coarser than the driver's step (jitter up to 10 % of the log's own step), and it must hold
steering that answers a task difficulty (at least three usable steps; rows whose values a
schema allows one by one refuse as "the steering wheel never moves" or "only 1 usable
samples"). A JSON schema can say
neither, so the rows schemathesis draws from LogSampleDto are refused every time, and the fit
behind the parser is never reached. This hook gives half of the positive cases of
`POST /v1/drivers/{id}/fits` a log made from the two committed example logs (examples/), varied
as logs from other tools vary: a stretch of the drive, steering-sensor noise, timestamp jitter
and, where nothing in the environment moves, an offset, the columns in another order with an unknown one beside them, a number format,
and for JSON one to three logs pooled. The generated body is the variation's seed; its
`steering_timing` and `options` are kept, and negative cases are left exactly as drawn.
"""

from __future__ import annotations

import csv
import io
import json
import math
import random
import zlib
from pathlib import Path

import schemathesis
from schemathesis import GenerationMode

ROOT = Path(__file__).resolve().parent.parent
FIT_PATH = "/v1/drivers/{id}/fits"
COLUMNS = ["t", "x", "y", "yaw", "vx", "vy", "yaw_rate", "steering_wheel_angle"]


def _read(environment: str, samples: str) -> tuple[dict, list[dict[str, float]]]:
    env = json.loads((ROOT / environment).read_text())
    with (ROOT / samples).open(newline="") as f:
        rows = [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]
    return env, rows


# (environment, rows, the log's own step in s)
SOURCES = [
    (*_read("examples/fit-environment.json", "examples/fit-samples.csv"), 1 / 24),
    (*_read("examples/fit/environment.json", "examples/fit/log.csv"), 0.01),
]


def driver_log(seed: int) -> tuple[dict, list[dict[str, float]]]:
    """One log varied from an example by `seed`: the environment and the rows."""
    rng = random.Random(seed)
    environment, rows, step = SOURCES[rng.randrange(len(SOURCES))]
    n = len(rows)
    # A stretch of the drive, from a driver step on: the steering lies in the middle of both
    # examples, so the first or last fifth may go.
    steps = [k for k in range(n // 5) if abs(rows[k]["t"] * 24 - round(rows[k]["t"] * 24)) < 1e-6]
    start = rng.choice(steps)
    end = n - rng.randrange(0, n // 5)
    noise = rng.choice([0.0, 0.0, 0.001, 0.003, 0.005])  # rad of steering wheel
    jitter = rng.choice([0.0, 0.0, 0.01, 0.05]) * step  # at most 10 % of the step
    # The clock may start anywhere where nothing in the environment moves (the turn's edges);
    # the tight gap's obstacle moves on the environment's clock, which is the log's.
    offset = rng.choice([0.0, 12.5, 1000.0]) - rows[start]["t"] if "tight_gap" not in json.dumps(environment) else 0.0
    out = []
    for k, row in enumerate(rows[start:end]):
        r = dict(row)
        r["t"] = row["t"] + offset + (rng.uniform(-jitter, jitter) if k > 0 else 0.0)
        r["steering_wheel_angle"] = row["steering_wheel_angle"] + rng.gauss(0.0, noise)
        out.append(r)
    return environment, out


def _csv(rows: list[dict[str, float]], rng: random.Random) -> bytes:
    columns = COLUMNS[:]
    rng.shuffle(columns)
    extra = rng.random() < 0.5
    digits = rng.choice([6, 9, 17])
    lines = [",".join(columns + (["comment"] if extra else []))]
    for r in rows:
        cells = [f"{r[c]:.{digits}g}" for c in columns]
        lines.append(",".join(cells + (["x"] if extra else [])))
    return ("\n".join(lines) + "\n").encode()


def _seed(body: object) -> int:
    return zlib.crc32(json.dumps(body, sort_keys=True, default=repr).encode())


def _positive_fit(case) -> bool:
    meta = case.meta
    return (
        case.operation.method.upper() == "POST"
        and case.operation.path == FIT_PATH
        and meta is not None
        and meta.generation.mode == GenerationMode.POSITIVE
        and isinstance(case.body, dict)
    )


def varied_body(body: dict, media_type: str) -> dict:
    """The positive body `body` with its log(s) made from the examples (seeded by `body`)."""
    seed = _seed(body)
    rng = random.Random(seed)
    kept = {k: body[k] for k in ("steering_timing", "options") if k in body and body[k] is not None}
    if media_type.startswith("multipart/"):
        environment, rows = driver_log(seed)
        out = {k: v for k, v in kept.items() if k == "steering_timing"}
        out["environment"] = environment
        out["samples"] = _csv(rows, rng)
        return out
    logs = [driver_log(seed + i) for i in range(rng.choice([1, 1, 2, 3]))]
    for _, rows in logs:
        if rng.random() < 0.3:
            for r in rows:
                r["unknown"] = 1.0
    if len(logs) == 1:
        environment, rows = logs[0]
        return {**kept, "environment": environment, "samples": rows}
    return {**kept, "logs": [{"environment": e, "samples": r} for e, r in logs]}


@schemathesis.hook
def map_case(context, case):
    # Half of the positive cases, chosen by the body's own hash: the other half keeps the
    # drawn rows, so that the parser still meets them.
    if _positive_fit(case) and _seed(case.body) % 2 == 0:
        case.body = varied_body(case.body, case.media_type or "application/json")
    return case


if __name__ == "__main__":
    # Post varied logs to a running server: `python .ci/contract_hooks.py BASE KEY N`.
    import sys
    import urllib.request

    base, key, count = sys.argv[1], sys.argv[2], int(sys.argv[3])
    headers = {"Authorization": f"Bearer {key}"} if key else {}

    def call(method, path, data=None, content_type="application/json"):
        req = urllib.request.Request(base + path, data=data, method=method,
                                     headers={**headers, "Content-Type": content_type})
        try:
            with urllib.request.urlopen(req, timeout=120) as r:
                return r.status, json.loads(r.read())
        except urllib.error.HTTPError as e:
            return e.code, json.loads(e.read())

    _, profile = call("POST", "/v1/drivers", json.dumps({"name": "hooks"}).encode())
    path = f"/v1/drivers/{profile['id']}/fits"
    failed = 0
    for i in range(count):
        body = varied_body({"i": i}, "application/json")
        status, answer = call("POST", path, json.dumps(body).encode())
        if status != 201:
            failed += 1
            print(i, status, json.dumps(answer.get("errors", answer))[:300])
        else:
            print(i, status, answer["status"], json.dumps(answer["parameters"])[:200])
    sys.exit(1 if failed else 0)
