"""A load test on loopback (`jaxtalk.serve.load`): 20 clients against the test server (2 workers,
2 waiting), mixing whole renders and streams of 5–15 words. Bounded in count and time; every
request must end in a whole video, the server's 429s being retried, and the server's memory must
be flat across the run. CI runs 60 requests; ``python -m jaxtalk.serve.load --requests 200`` runs
the full one against any server."""

import asyncio
import os

import pytest

pytest.importorskip("httpx")
psutil = pytest.importorskip("psutil")

from jaxtalk.serve import loadtest as load  # noqa: E402

REQUESTS = int(os.environ.get("JAXTALK_LOAD_REQUESTS", "60"))


@pytest.mark.slow
def test_twenty_clients_mixing_renders_and_streams(server):
    url, pid = server
    process = psutil.Process(pid)
    warm = asyncio.run(load.run(url, clients=20, requests=20, deadline=120, seed=1))
    assert not warm.failures, warm.lines()
    before = process.memory_info().rss
    report = asyncio.run(load.run(url, clients=20, requests=REQUESTS, deadline=240, seed=2))
    after = process.memory_info().rss
    print("\n".join(report.lines()))
    print(f"server RSS {before / 2**20:.0f} MB before, {after / 2**20:.0f} MB after")
    assert not report.cut_short and len(report.results) == REQUESTS
    assert not report.failures, report.lines()
    assert report.refused > 0  # 20 clients on 4 places: the queue refused some, deliberately
    kinds = {r.kind for r in report.results}
    assert kinds == {"render", "stream"}
    streams = [r for r in report.results if r.kind == "stream"]
    assert all(r.frames > 0 and r.first_frame is not None and r.first_frame < r.latency for r in streams)
    assert after - before < 64 * 2**20, (before, after)  # flat: no per-request growth
