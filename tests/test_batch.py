"""Manifest runs on a Dask cluster (``--workers``, `run_manifest`): the same frames as in-process,
no row lost to a killed worker, resumed runs, and Ctrl-C."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import imageio_ffmpeg
import numpy as np
import pytest

from jaxtalk import render

pytest.importorskip("distributed")

SHORT = ["Bin blue at F two now.", "Lay green by D seven soon.", "Set white in U four please.", "Hi."]
#: About 13 s of speech: long enough to be caught in the middle of its render.
LONG = (
    "The quick brown fox jumps over the lazy dog while seven green birds sing softly in the old oak tree. "
    * 2
)


def write_manifest(path: Path, rows: list[dict]) -> Path:
    fields = sorted({f for row in rows for f in row})
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fields)
        writer.writeheader()
        writer.writerows(rows)
    return path


def frames_of(path: Path) -> np.ndarray:
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    w, h = meta["size"]
    return np.stack([np.frombuffer(f, np.uint8).reshape(h, w, 3) for f in reader])


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def six_rows(out: Path) -> list[dict]:
    rows = [{"text": t, "out": str(out / f"{k}.mp4")} for k, t in enumerate(SHORT)]
    rows.insert(2, {"audio": str(out / "missing.wav"), "alignment": str(out / "missing.align"),
                    "out": str(out / "bad.mp4")})  # fmt: skip
    rows.append({"text": "Place red with Z nine again.", "out": str(out / "linear.mp4"), "mode": "linear"})
    return rows


def run_cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "jaxtalk.render", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def test_a_local_cluster_renders_the_frames_of_the_in_process_path(tmp_path):
    # both from the command line: this test process runs JAX with float64 enabled, a render does not
    here, there = tmp_path / "here", tmp_path / "there"
    here.mkdir()
    there.mkdir()
    assert (
        run_cli("--manifest", str(write_manifest(tmp_path / "here.csv", six_rows(here))), "-q").returncode
        == 1
    )
    manifest = write_manifest(tmp_path / "jobs.csv", six_rows(there))
    proc = run_cli("--manifest", str(manifest), "--workers", "2")
    assert proc.returncode == 1, proc.stderr
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert errors == [f"error: {manifest}:4: {there / 'missing.wav'}: audio file not found"], proc.stderr
    assert "Traceback" not in proc.stderr
    assert "6 rows: 5 done, 1 failed, 0 skipped;" in proc.stderr
    assert proc.stdout.count(": wrote ") == 5
    for name in ["0.mp4", "1.mp4", "2.mp4", "3.mp4", "linear.mp4"]:
        ours, theirs = frames_of(here / name), frames_of(there / name)
        assert ours.shape == theirs.shape and ours.shape[0] > 5
        np.testing.assert_array_equal(ours, theirs, err_msg=name)
        assert (here / name).read_bytes() == (there / name).read_bytes()
    assert not (there / "bad.mp4").exists() and leftovers(there) == []


def kill_worker_of(client, key_part: str) -> int | None:
    """SIGKILL the worker (and its ffmpeg) that is rendering the row whose task key holds
    `key_part`; its pid, or None while no worker has that row."""
    import psutil

    for address, keys in client.processing().items():
        if any(key_part in str(k) for k in keys):
            pid = client.run(os.getpid, workers=[address]).get(address)
            worker = psutil.Process(pid)
            for process in [*worker.children(recursive=True), worker]:
                process.kill()
            return pid
    return None


def test_a_killed_worker_loses_no_row_and_a_row_that_kills_twice_fails(tmp_path):
    import psutil

    out = tmp_path / "out"
    out.mkdir()
    rows = [{"text": LONG, "out": str(out / "once.mp4")}, {"text": LONG, "out": str(out / "twice.mp4")}]
    rows += [{"text": t, "out": str(out / f"{k}.mp4")} for k, t in enumerate(SHORT[:2])]
    manifest = write_manifest(tmp_path / "jobs.csv", rows)
    want = {"once": 1, "twice": 2}
    line = {"once": 2, "twice": 3}
    client = render.start_cluster(2)
    try:
        result = {}
        run = threading.Thread(target=lambda: result.update(s=render.run_manifest(manifest, client=client)))
        run.start()
        killed: dict[str, list[int]] = {name: [] for name in want}
        seen: dict[str, set[str]] = {name: set() for name in want}
        # the most rows any one worker held at once before the first kill (a worker that dies takes
        # all it holds); after one, the scheduler renders a finished row again if its result died
        held = 0
        deadline = time.monotonic() + 240
        while run.is_alive() and time.monotonic() < deadline:
            if not any(killed.values()):
                held = max([held, *(len(keys) for keys in client.processing().values())])
            for name in want:
                if len(killed[name]) == want[name]:
                    continue
                temps = {p.name for p in out.glob(f".{name}.mp4.*")} - seen[name]
                # a new attempt at the row has begun writing its video; the first kill waits until
                # the scheduler has been seen holding rows, so that `held` is measured before it
                if temps and held:
                    pid = kill_worker_of(client, f"jobs.csv:{line[name]} ")
                    if pid is not None:
                        killed[name].append(pid)
                        seen[name] |= temps
            time.sleep(0.02)
        run.join(timeout=60)
        assert not run.is_alive()
        cached = client.run(cache_sizes)  # every worker that rendered loaded the head and compiled once
    finally:
        client.close()
        client.cluster.close()
    assert {name: len(pids) for name, pids in killed.items()} == want
    assert held == 1
    assert not any(psutil.pid_exists(pid) for pids in killed.values() for pid in pids)
    summary = result["s"]
    assert [r.status for r in summary.rows] == ["done", "failed", "done", "done"], summary.rows
    assert "died" in summary.rows[1].message and summary.rows[1].where == f"{manifest}:3"
    assert render.is_complete(out / "once.mp4") and not (out / "twice.mp4").exists()
    assert frames_of(out / "once.mp4").shape[0] == summary.rows[0].frames
    assert leftovers(out) == []
    assert set(cached.values()) <= {None, (1, 1)} and (1, 1) in cached.values(), cached


def cache_sizes() -> tuple[int, int] | None:
    """The heads and synthesisers a worker's process holds (`jaxtalk.render._cache`), or None if
    it rendered nothing."""
    from jaxtalk.render import _batch, _cache

    return None if _batch._renderer is None else (len(_cache._heads), len(_cache._synths))


def test_a_running_cluster_renders_the_rows(tmp_path):
    """``--scheduler``: a scheduler and a worker started with Dask's own command line."""
    scheduler_file = tmp_path / "scheduler.json"
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    started = [
        subprocess.Popen([*dask, "--scheduler-file", str(scheduler_file), "--port", "0", "--dashboard-address", ":0"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True),
        subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", "--scheduler-file", str(scheduler_file),
                          "--nthreads", "1", "--nworkers", "1"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True),
    ]  # fmt: skip
    try:
        import json

        deadline = time.monotonic() + 60
        while not scheduler_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(scheduler_file.read_text())["address"]
        rows = [{"text": t, "out": str(tmp_path / f"{k}.mp4")} for k, t in enumerate(SHORT[:2])]
        manifest = write_manifest(tmp_path / "jobs.csv", rows)
        proc = run_cli("--manifest", str(manifest), "--scheduler", address)
    finally:
        for p in started:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    assert proc.returncode == 0, proc.stderr
    assert "2 rows: 2 done, 0 failed, 0 skipped;" in proc.stdout
    assert render.is_complete(tmp_path / "0.mp4") and render.is_complete(tmp_path / "1.mp4")


def test_a_resumed_run_skips_finished_rows_and_redoes_a_truncated_file(tmp_path):
    rows = [{"text": t, "out": str(tmp_path / f"{k}.mp4")} for k, t in enumerate(SHORT[:3])]
    rows.append({"text": "Again.", "out": str(tmp_path / "1.mp4")})
    manifest = write_manifest(tmp_path / "jobs.csv", rows)
    first = render.run_manifest(manifest)
    assert [r.status for r in first.rows] == ["done", "done", "done", "failed"]
    assert first.rows[3].message == f"{tmp_path / '1.mp4'}: {manifest}:3 writes it too"
    whole = (tmp_path / "0.mp4").read_bytes()
    stamp = (tmp_path / "2.mp4").stat().st_mtime_ns
    (tmp_path / "0.mp4").write_bytes(whole[: len(whole) // 2])
    assert not render.is_complete(tmp_path / "0.mp4") and render.is_complete(tmp_path / "2.mp4")

    again = render.run_manifest(manifest)
    assert [r.status for r in again.rows] == ["done", "skipped", "skipped", "failed"]
    assert (tmp_path / "0.mp4").read_bytes() == whole
    assert (tmp_path / "2.mp4").stat().st_mtime_ns == stamp
    assert again.frames == first.rows[0].frames
    assert "3 skipped" not in again.line() and "4 rows: 1 done, 1 failed, 2 skipped;" in again.line()

    forced = render.run_manifest(manifest, {"force": True})
    assert [r.status for r in forced.rows] == ["done", "done", "done", "failed"]


def test_ctrl_c_stops_the_cluster_and_leaves_no_partial_file(tmp_path):
    import psutil

    out = tmp_path / "out"
    out.mkdir()
    manifest = write_manifest(
        tmp_path / "jobs.csv", [{"text": LONG, "out": str(out / f"{k}.mp4")} for k in range(4)]
    )
    cmd = [sys.executable, "-m", "jaxtalk.render", "--manifest", str(manifest), "--workers", "2"]
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    try:
        deadline = time.monotonic() + 180
        while not list(out.glob(".*")) and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.02)
        assert list(out.glob(".*")), "no row began"
        family = [proc.pid] + [p.pid for p in psutil.Process(proc.pid).children(recursive=True)]
        os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does: the whole process group
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr, stderr
    assert "4 rows: 0 done, 0 failed, 0 skipped, 4 cancelled;" in stderr
    assert os.listdir(out) == []
    time.sleep(0.5)
    assert not [pid for pid in family if psutil.pid_exists(pid) and psutil.Process(pid).status() != "zombie"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--workers", "0"], "--workers: expected a positive number of processes, got '0'"),
        (["--workers", "2", "--text", "hi", "-o", "x.mp4"], "--workers and --scheduler run a --manifest"),
        (["--manifest", "jobs.csv", "--workers", "2", "--scheduler", "tcp://h:8786"], "not both"),
    ],
)
def test_cluster_options_are_checked(capsys, args, message):
    with pytest.raises(SystemExit) as exit:
        render.main(args)
    assert exit.value.code == 2 and message in capsys.readouterr().err
