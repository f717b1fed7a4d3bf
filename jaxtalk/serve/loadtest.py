"""A load test of a running server: ``python -m jaxtalk.serve.load --url http://127.0.0.1:8000``.

`clients` concurrent clients send `requests` requests in all, each a sentence of 5–15 words drawn
from a fixed vocabulary (seeded), alternating ``/api/render`` and ``/api/stream``. A 429 is the
server's queue doing its job: the client waits for ``Retry-After`` and sends the request again,
and the 429 is counted apart. Anything else that is not a 200 with a whole video is a failure.

For every request it records the latency (request sent → last byte) and, for streams, the time to
the first frame (request sent → the first fragment carrying a video frame, `Fragments`), and
whether the stream kept up with real time: frame k arrived no later than the first frame's arrival
plus k / fps (+ one frame of slack), so a player that starts on the first frame never stalls.
The run stops by itself: after `requests` requests, or at `deadline` seconds, whichever is first.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import random
import sys
import time
from collections.abc import Iterator

from jaxtalk import _cli
from jaxtalk.serve._stream import Fragments

WORDS = tuple(
    "bob bought a big map of the old town for his trip please put the red box on table by window now we "
    "will meet at seven near blue house green field white moon they found five small fish in that quiet "
    "lake every morning she reads new books about far away places".split()
)


def sentence(rng: random.Random, low: int = 5, high: int = 15) -> str:
    """A sentence of `low` … `high` words of the vocabulary."""
    return " ".join(rng.choice(WORDS) for _ in range(rng.randint(low, high))).capitalize() + "."


@dataclasses.dataclass
class Result:
    """One request: its kind (``render`` or ``stream``), status, latency (s, to the last byte),
    time to the response headers (s) and to the first frame (s, streams), frames, bytes, the 429s
    it met first, whether a stream kept up and by how much it fell behind (s), and the error."""

    kind: str
    status: int
    latency: float
    first_frame: float | None = None
    frames: int = 0
    size: int = 0
    refused: int = 0
    headers: float | None = None
    kept_up: bool | None = None
    lateness: float | None = None
    error: str = ""


@dataclasses.dataclass
class Report:
    """The whole run: every result, its wall time, and whether the deadline cut it short."""

    results: list[Result]
    wall: float
    cut_short: bool = False

    @property
    def failures(self) -> list[Result]:
        return [r for r in self.results if r.status != 200 or r.error]

    @property
    def refused(self) -> int:
        return sum(r.refused for r in self.results)

    def percentile(self, values: list[float], q: float) -> float:
        values = sorted(values)
        if not values:
            return float("nan")
        return values[min(len(values) - 1, max(0, round(q / 100 * (len(values) - 1))))]

    def lines(self) -> list[str]:
        ok = [r for r in self.results if not r.error and r.status == 200]
        lat = [r.latency for r in ok]
        first = [r.first_frame for r in ok if r.first_frame is not None]
        streams = [r for r in ok if r.kind == "stream"]
        kept = sum(bool(r.kept_up) for r in streams)
        out = [
            f"{len(self.results)} requests in {self.wall:.1f} s ({len(self.results) / self.wall:.1f}/s): "
            f"{len(ok)} ok, {len(self.failures)} failed, {self.refused} refused with 429 and retried"
            + (" (cut short by the deadline)" if self.cut_short else ""),
            f"latency p50 {1e3 * self.percentile(lat, 50):.0f} ms, "
            f"p95 {1e3 * self.percentile(lat, 95):.0f} ms",
        ]
        if first:
            out.append(f"time to first frame p50 {1e3 * self.percentile(first, 50):.0f} ms, "
                       f"p95 {1e3 * self.percentile(first, 95):.0f} ms; {kept} of {len(streams)} streams "
                       f"kept up with 25 fps")  # fmt: skip
        for r in self.failures[:5]:
            out.append(f"failed: {r.kind} HTTP {r.status}: {r.error}")
        return out


async def fetch(client, url: str, kind: str, text: str, fps: float = 25.0, seed: int = 0,
                extra: dict | None = None) -> Result:  # fmt: skip
    """One request of `kind` ("render" or "stream") with `text` (and the fields of `extra`), through
    the httpx `client`; a 429 waits for Retry-After and tries again."""
    import httpx

    body = {"text": text, "seed": seed, **(extra or {})}
    refused = 0
    reconnected = False
    while True:
        start = time.perf_counter()
        received = False
        try:
            async with client.stream("POST", f"{url}/api/{kind}", json=body) as response:
                received = True
                headers = time.perf_counter() - start
                if response.status_code == 429:
                    refused += 1
                    await response.aread()
                    await asyncio.sleep(float(response.headers.get("retry-after", "1")))
                    continue
                if response.status_code != 200:
                    text_ = (await response.aread()).decode("utf-8", "replace")[:300]
                    return Result(kind, response.status_code, time.perf_counter() - start, refused=refused,
                                  error=text_)  # fmt: skip
                fragments = Fragments()
                first = None
                lateness = 0.0
                size = 0
                async for piece in response.aiter_bytes():
                    now = time.perf_counter()
                    size += len(piece)
                    if kind != "stream":
                        continue
                    before = fragments.frames
                    if fragments.feed(piece) and first is None:
                        first = now
                    if first is not None and fragments.frames > before:
                        due = first + before / fps  # the earliest of the frames that just came
                        lateness = max(lateness, now - due)
                latency = time.perf_counter() - start
        except (httpx.ReadError, httpx.RemoteProtocolError) as err:
            # a kept-alive connection the server had just closed: sent again once on a fresh one,
            # as browsers do when a reused connection fails before any byte of the response
            if reconnected or received:
                return Result(kind, 0, time.perf_counter() - start, refused=refused,
                              error=f"{type(err).__name__}: {err}")  # fmt: skip
            reconnected = True
            continue
        except Exception as err:  # the connection failed: a failure, said in one line
            return Result(
                kind, 0, time.perf_counter() - start, refused=refused, error=f"{type(err).__name__}: {err}"
            )
        result = Result(kind, 200, latency, size=size, refused=refused, headers=headers)
        if kind == "stream":
            result.frames = fragments.frames
            result.first_frame = None if first is None else first - start
            result.lateness = lateness
            result.kept_up = first is not None and lateness <= 1 / fps
            if not fragments.init or not fragments.frames:
                result.error = "the stream carried no init segment or no video frame"
        elif size < 1000:
            result.error = f"the mp4 is only {size} bytes"
        return result


async def run(url: str, *, clients: int = 20, requests: int = 200, deadline: float = 300.0, seed: int = 0,
              kinds: tuple[str, ...] = ("render", "stream"), fps: float = 25.0) -> Report:  # fmt: skip
    """Run the load test against the server at `url`; see the module's docstring."""
    import httpx

    rng = random.Random(seed)
    jobs = [(kinds[i % len(kinds)], sentence(rng), i) for i in range(requests)]
    queue: asyncio.Queue = asyncio.Queue()
    for job in jobs:
        queue.put_nowait(job)
    results: list[Result] = []
    limits = httpx.Limits(max_connections=clients, max_keepalive_connections=clients)
    timeout = httpx.Timeout(120.0, connect=10.0)
    start = time.perf_counter()

    async def client_loop(client) -> None:
        while not queue.empty():
            kind, text, i = queue.get_nowait()
            results.append(await fetch(client, url.rstrip("/"), kind, text, fps, i))

    async with httpx.AsyncClient(limits=limits, timeout=timeout) as client:
        tasks = [asyncio.create_task(client_loop(client)) for _ in range(clients)]
        done, pending = await asyncio.wait(tasks, timeout=deadline)
        for task in pending:
            task.cancel()
        await asyncio.gather(*pending, return_exceptions=True)
        for task in done:
            task.result()
    return Report(results, time.perf_counter() - start, cut_short=bool(pending))


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def started(args: list[str] = (), *, timeout: float = 180.0, log=None) -> Iterator[tuple[str, int]]:
    """Start ``python -m jaxtalk.serve`` with `args` on a free port of 127.0.0.1 in a process of its
    own; yield its URL and process id once ``/api/health`` answers, and stop it afterwards. Its
    output goes to `log` (a file; default discarded)."""
    import subprocess
    import urllib.request

    port = free_port()
    cmd = [sys.executable, "-m", "jaxtalk.serve", "--port", str(port), "--log-level", "warning", *args]
    proc = subprocess.Popen(
        cmd, stdout=log or subprocess.DEVNULL, stderr=subprocess.STDOUT if log else subprocess.DEVNULL
    )
    url = f"http://127.0.0.1:{port}"
    try:
        end = time.monotonic() + timeout
        while True:
            if proc.poll() is not None:
                raise RuntimeError(
                    f"the server stopped at start (exit status {proc.returncode}): {' '.join(cmd)}"
                )
            try:
                with urllib.request.urlopen(f"{url}/api/health", timeout=2) as r:
                    if r.status == 200:
                        break
            except OSError:
                pass
            if time.monotonic() > end:
                raise RuntimeError(f"the server did not answer within {timeout:g} s: {' '.join(cmd)}")
            time.sleep(0.2)
        yield url, proc.pid
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def main(argv: list[str] | None = None) -> int:
    p = _cli.Parser(prog="python -m jaxtalk.serve.load", description="a load test of a running server")
    p.add_argument(
        "--url", default="http://127.0.0.1:8000", help="the server (default http://127.0.0.1:8000)"
    )
    p.add_argument("--clients", type=int, default=20, help="concurrent clients (default 20)")
    p.add_argument("--requests", type=int, default=200, help="requests in all (default 200)")
    p.add_argument("--deadline", type=float, default=300.0, help="stop after this many seconds (default 300)")
    p.add_argument("--seed", type=int, default=0, help="seed of the sentences (default 0)")
    args = p.parse_args(argv)
    if args.clients < 1 or args.requests < 1 or args.deadline <= 0:
        p.error("--clients, --requests and --deadline must be positive")
    report = asyncio.run(run(args.url, clients=args.clients, requests=args.requests, deadline=args.deadline,
                             seed=args.seed))  # fmt: skip
    for line in report.lines():
        print(line)
    return 1 if report.failures or report.cut_short else 0


if __name__ == "__main__":
    sys.exit(main())
