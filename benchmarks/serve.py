"""The server live: ``python benchmarks/serve.py [--repeats 20] [--streams 1,2,4,6,8,10,12,16]``.

Starts ``python -m jaxtalk.serve`` on loopback (warmed, as a user's server is after its start) and
measures, with the load test's client (`jaxtalk.serve.load`):

1. **Time to first frame**, warm: one 10-word sentence at a time, `--repeats` times, from the
   request sent to the first fragment carrying a video frame, TTS, coarticulation, unit selection,
   synthesis and encoding included. Also the time to the response headers (the timeline).
2. **Simultaneous streams**: N clients each ask for a 10-word stream at the same moment, on a
   server with N render workers. A stream keeps 25 fps when its first frame arrives within
   `--start` seconds (default 1) and no later frame arrives after a player that started on the
   first frame would have shown it (one frame of slack). The figure is the largest N at which
   every stream of three rounds does. Measured for the living head (the default) and for a still
   one without blinks (``motion: still, blinks: off``), whose frames skip the whole-frame resampling
   of the head's motion.

Prints figures; asserts nothing. The peers' figures for context are in docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import statistics
import sys
import time

from jaxtalk.serve import loadtest as load

SENTENCE = "Please put the red box on the table by the window now."  # ten words


def _client_results(url: str, texts: list[str], extra: dict | None = None) -> list[load.Result]:
    import httpx

    async def go():
        limits = httpx.Limits(max_connections=len(texts), max_keepalive_connections=len(texts))
        async with httpx.AsyncClient(limits=limits, timeout=httpx.Timeout(120.0)) as client:
            return await asyncio.gather(
                *(load.fetch(client, url, "stream", t, 25.0, i, extra) for i, t in enumerate(texts))
            )

    return asyncio.run(go())


def first_frame(repeats: int) -> None:
    with load.started(["--workers", "2"]) as (url, _):
        for _ in range(3):  # the client's own first connection and imports
            _client_results(url, [SENTENCE])
        firsts, totals, heads = [], [], []
        for _ in range(repeats):
            (r,) = _client_results(url, [SENTENCE])
            if r.error or r.first_frame is None:
                print(f"  failed: {r.error}")
                continue
            firsts.append(r.first_frame)
            totals.append(r.latency)
            heads.append(r.headers)
        q = statistics.quantiles(firsts, n=20) if len(firsts) > 1 else firsts * 19
        print(f"time to first frame, 10 words ({r.frames} frames), warm, {len(firsts)} requests:")
        print(f"  first frame   median {1e3 * statistics.median(firsts):6.0f} ms, p95 {1e3 * q[18]:6.0f} ms, "
              f"best {1e3 * min(firsts):.0f} ms  (target ≤ 250 ms)")  # fmt: skip
        print(f"  headers       median {1e3 * statistics.median(heads):6.0f} ms  (TTS, plan: the timeline)")
        whole = 1e3 * statistics.median(totals)
        print(f"  whole stream  median {whole:6.0f} ms  ({r.frames / 25:.2f} s of video)")


def simultaneous(counts: list[int], start_limit: float, extra: dict, rounds: int = 3) -> None:
    what = ", ".join(f"{k} {v}" for k, v in extra.items()) or "the head's own blinks and motion"
    print(f"simultaneous 10-word streams, {what} (N workers; kept 25 fps: first frame ≤ {start_limit:g} s "
          "and never behind a player started on it):")  # fmt: skip
    best = 0
    for n in counts:
        with load.started(["--workers", str(n), "--queue", "0"]) as (url, _):
            _client_results(url, [SENTENCE] * min(n, 2))  # connections and the client's imports
            results: list[load.Result] = []
            for _ in range(rounds):
                results += _client_results(url, [SENTENCE] * n, extra)
                time.sleep(0.5)
        ok = [r for r in results if not r.error and r.first_frame is not None]
        kept = [r for r in ok if r.kept_up and r.first_frame <= start_limit]
        firsts = sorted(r.first_frame for r in ok)
        late = max((r.lateness for r in ok), default=float("nan"))
        p95 = firsts[min(len(firsts) - 1, round(0.95 * (len(firsts) - 1)))] if firsts else float("nan")
        median = statistics.median(firsts) if firsts else float("nan")
        print(f"  N = {n:2d}: {len(kept):3d} of {len(results):3d} kept 25 fps; first frame median "
              f"{1e3 * median:5.0f} ms, p95 {1e3 * p95:5.0f} ms; "
              f"worst lateness {1e3 * late:6.0f} ms; {len(results) - len(ok)} failed")  # fmt: skip
        if len(kept) == len(results):
            best = n
    print(f"  → {best} simultaneous streams at 25 fps on {os.cpu_count()} cores (target ≥ 8)")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--streams", default="1,2,4,6,8,10,12,16")
    p.add_argument("--start", type=float, default=1.0, help="the longest wait for a stream's first frame (s)")
    args = p.parse_args()
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} cores")
    first_frame(args.repeats)
    counts = [int(x) for x in args.streams.split(",")]
    simultaneous(counts, args.start, {})
    simultaneous(counts, args.start, {"motion": "still", "blinks": "off"})
    return 0


if __name__ == "__main__":
    sys.exit(main())
