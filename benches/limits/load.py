#!/usr/bin/env python3
"""Load generator for the server's limits (docs/performance.md, "Slow and idle clients").

Two scenarios against a running `tdsteer serve`, standard library only:

  slowloris  N connections that send a request head one header line every few seconds and
             never finish it, while normal `GET /healthz` requests go at a fixed rate over
             keep-alive connections. Prints the normal requests' latency percentiles and how
             long the server took to close each slow connection.
  idle       N connections opened and left silent (the server may run under a small
             `ulimit -n`); then one new request, timed.

Used by benches/limits/run.sh, which starts the server; run alone as
  python3 benches/limits/load.py slowloris --port 8080 --slow 1000 --rate 1000 --seconds 20
  python3 benches/limits/load.py idle --port 8080 --idle 5000
"""

import argparse
import asyncio
import resource
import time

REQUEST = b"GET /healthz HTTP/1.1\r\nHost: localhost\r\n\r\n"


async def read_response(reader):
    """Read one HTTP/1.1 response with a Content-Length body; return the status code."""
    head = await reader.readuntil(b"\r\n\r\n")
    status = int(head.split(b" ", 2)[1])
    length = 0
    for line in head.split(b"\r\n"):
        if line.lower().startswith(b"content-length:"):
            length = int(line.split(b":", 1)[1])
    if length:
        await reader.readexactly(length)
    return status


async def slow_client(port, interval, opened, closed_after):
    try:
        reader, writer = await asyncio.open_connection("127.0.0.1", port)
    except OSError:
        return
    start = time.monotonic()
    opened.append(start)
    writer.write(b"GET /healthz HTTP/1.1\r\nHost: localhost\r\n")
    i = 0
    try:
        while True:
            # Closed by the server: the read ends (EOF or a 408 then EOF).
            try:
                data = await asyncio.wait_for(reader.read(1024), timeout=interval)
                if not data:
                    break
            except asyncio.TimeoutError:
                pass
            writer.write(f"X-Slow-{i}: 1\r\n".encode())
            await writer.drain()
            i += 1
    except (ConnectionError, OSError):
        pass
    closed_after.append(time.monotonic() - start)
    writer.close()


async def normal_load(port, rate, seconds, connections):
    """GET /healthz at `rate` per second over `connections` keep-alive connections."""
    latencies = []
    errors = 0
    queue = asyncio.Queue()

    async def worker():
        nonlocal errors
        reader = writer = None
        while True:
            due = await queue.get()
            if due is None:
                break
            try:
                if writer is None:
                    reader, writer = await asyncio.open_connection("127.0.0.1", port)
                writer.write(REQUEST)
                await writer.drain()
                status = await read_response(reader)
                if status != 200:
                    errors += 1
                # Latency from when the request was due (coordinated omission counted).
                latencies.append(time.monotonic() - due)
            except (ConnectionError, OSError, asyncio.IncompleteReadError):
                errors += 1
                writer = None

    workers = [asyncio.create_task(worker()) for _ in range(connections)]
    start = time.monotonic()
    n = int(rate * seconds)
    for i in range(n):
        due = start + i / rate
        delay = due - time.monotonic()
        if delay > 0:
            await asyncio.sleep(delay)
        queue.put_nowait(due)
    for _ in workers:
        queue.put_nowait(None)
    await asyncio.gather(*workers)
    return latencies, errors, time.monotonic() - start


def percentile(values, p):
    if not values:
        return float("nan")
    s = sorted(values)
    return s[min(len(s) - 1, int(p / 100 * len(s)))]


async def slowloris(args):
    opened, closed_after = [], []
    slow = [
        asyncio.create_task(slow_client(args.port, args.interval, opened, closed_after))
        for _ in range(args.slow)
    ]
    await asyncio.sleep(2)
    latencies, errors, took = await normal_load(args.port, args.rate, args.seconds, args.connections)
    # Let the slow ones finish being cut.
    await asyncio.wait(slow, timeout=args.header_timeout + 10)
    ms = [x * 1e3 for x in latencies]
    print(f"normal requests: {len(ms)} in {took:.1f} s ({len(ms) / took:.0f}/s), errors {errors}")
    print(f"latency ms: p50 {percentile(ms, 50):.2f}  p99 {percentile(ms, 99):.2f}  "
          f"max {max(ms) if ms else float('nan'):.2f}")
    print(f"slow connections opened {len(opened)}, closed by the server {len(closed_after)}; "
          f"closed after p50 {percentile(closed_after, 50):.2f} s, "
          f"max {max(closed_after) if closed_after else float('nan'):.2f} s")


async def idle(args):
    conns = []
    failed = 0
    for _ in range(args.idle):
        try:
            conns.append(await asyncio.wait_for(
                asyncio.open_connection("127.0.0.1", args.port), timeout=5))
        except (OSError, asyncio.TimeoutError):
            failed += 1
    print(f"idle connections opened {len(conns)}, failed {failed}")
    await asyncio.sleep(1)
    start = time.monotonic()
    try:
        reader, writer = await asyncio.wait_for(
            asyncio.open_connection("127.0.0.1", args.port), timeout=10)
        writer.write(REQUEST)
        status = await asyncio.wait_for(read_response(reader), timeout=10)
        print(f"new request: status {status} in {(time.monotonic() - start) * 1e3:.1f} ms")
    except (OSError, asyncio.TimeoutError, asyncio.IncompleteReadError) as e:
        print(f"new request failed after {time.monotonic() - start:.1f} s: {e!r}")
    for _, w in conns:
        w.close()


def main():
    p = argparse.ArgumentParser()
    p.add_argument("scenario", choices=["slowloris", "idle"])
    p.add_argument("--port", type=int, default=8080)
    p.add_argument("--slow", type=int, default=1000)
    p.add_argument("--interval", type=float, default=5.0)
    p.add_argument("--rate", type=float, default=1000.0)
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--connections", type=int, default=32)
    p.add_argument("--header-timeout", type=float, default=10.0)
    p.add_argument("--idle", type=int, default=5000)
    args = p.parse_args()
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    want = args.slow + args.idle + args.connections + 256
    if soft < want:
        resource.setrlimit(resource.RLIMIT_NOFILE, (min(want, hard), hard))
    asyncio.run(slowloris(args) if args.scenario == "slowloris" else idle(args))


if __name__ == "__main__":
    main()
