"""Manifest runs: every row of a manifest rendered in this process (the default), on a local Dask
cluster (``--workers N``) or on an existing one (``--scheduler ADDRESS``).

The client reads and checks the rows, skips those whose outputs are complete already, sends the
rest out (no more at once than the cluster has threads) and reports each one as done, failed or
skipped. A worker keeps one `Renderer` for its process (heads, parameter files and compiled
programs cached, keyed by head, size and setting) and writes every output atomically where its
row says, so a cluster needs a filesystem shared with the client.

A worker that dies (killed, out of memory) takes its row with it, and only its row: the row is
given to another worker once, and reported as failed if that worker dies too. On the local
cluster the client retries the row itself (its scheduler's ``allowed-failures`` is 0), since a
scheduler would hand the row at once to a worker that is busy with another, where one more death
would count against both; an existing scheduler keeps its own setting and retries. Ctrl-C
cancels the rows that are left, stops a local cluster and removes the temporary files of
unfinished rows.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from jaxtalk import _cli
from jaxtalk.render._jobs import Renderer, check_job, read_manifest
from jaxtalk.render._settings import Job
from jaxtalk.render._video import is_complete

#: The fields of a job that name files: made absolute on the client, so that a worker started in
#: another folder (or on another machine with the same filesystem) finds them.
PATH_FIELDS = ("head", "audio", "alignment", "params", "out", "timeline", "wav")


@dataclasses.dataclass(frozen=True)
class Row:
    """What became of one row: ``status`` is ``"done"``, ``"failed"`` or ``"skipped"``; ``message``
    is the summary line of a done row, the one-line error of a failed one, or why it was skipped;
    ``seconds`` is the time its render took where it ran."""

    where: str
    status: str
    message: str
    frames: int = 0
    seconds: float = 0.0

    def line(self) -> str:
        prefix = "error: " if self.status == "failed" else ""
        return f"{prefix}{self.where}: {self.message}"


@dataclasses.dataclass(frozen=True)
class Summary:
    """A manifest run: the rows that ended (in manifest order), the manifest's number of rows, the
    wall time (seconds, including starting a local cluster) and whether Ctrl-C stopped it."""

    rows: tuple[Row, ...]
    total: int
    wall: float
    interrupted: bool = False

    def count(self, status: str) -> int:
        return sum(r.status == status for r in self.rows)

    @property
    def frames(self) -> int:
        return sum(r.frames for r in self.rows)

    def line(self) -> str:
        rate = self.frames / self.wall if self.wall > 0 else 0.0
        cancelled = f", {self.total - len(self.rows)} cancelled" if self.interrupted else ""
        return (f"{self.total} rows: {self.count('done')} done, {self.count('failed')} failed, "
                f"{self.count('skipped')} skipped{cancelled}; {self.frames} frames in {self.wall:.1f} s, "
                f"{rate:.1f} frames/s")  # fmt: skip


def start_cluster(workers: int):
    """A `distributed.Client` of a new local cluster of `workers` processes, one thread each (a
    render already uses every core XLA is given), without a dashboard, whose scheduler gives up on
    a row at its worker's first death (the client then retries it once)."""
    dask, distributed = _dask("--workers")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"--workers: expected a positive number of processes, got {workers!r}")
    import logging

    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):  # `_on_cluster` retries
        cluster = distributed.LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
            silence_logs=logging.CRITICAL, preload=[__name__],
        )  # fmt: skip
    return distributed.Client(cluster)


def dask_setup(worker) -> None:
    """Run by each local worker as it starts (Dask's preload hook): Ctrl-C in the terminal reaches
    the workers too, but stopping them is the client's job (it cancels the rows and closes the
    cluster), so a worker ignores it rather than printing its own traceback."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def connect(address: str):
    """A `distributed.Client` of the running scheduler at `address`; a `ValueError` says why not."""
    _, distributed = _dask("--scheduler")
    try:
        return distributed.Client(address, timeout="20s")
    except (OSError, TimeoutError, ValueError) as err:
        raise ValueError(f"--scheduler {address}: cannot connect ({err})") from None


def _dask(flag: str):
    try:
        import dask
        import distributed
    except ImportError:
        raise ValueError(f"{flag} needs Dask: pip install 'jaxtalk[dask]'") from None
    return dask, distributed


def run_manifest(manifest: str | Path, settings: dict | None = None, *, workers: int | None = None,
                 scheduler: str | None = None, client=None, quiet: bool = True,
                 ) -> Summary:  # fmt: skip
    """Render every row of `manifest` (see `read_manifest`), its empty fields taken from `settings`.

    By default in this process; with `workers`, on a new local Dask cluster of that many processes
    (closed at the end); with `scheduler`, on the cluster at that address; with `client`, on that
    `distributed.Client`'s cluster. Rows whose outputs are complete already (`is_complete`) are
    skipped unless the row or `settings` says ``force``; an incomplete output is rendered again.
    Unless `quiet`, each row's line is printed as it ends (with a progress bar over the rows on a
    terminal). A `ValueError` is raised for an unreadable manifest or a cluster that cannot start.
    """
    started = time.perf_counter()
    where_base = str(manifest)
    results: dict[int, Row] = {}
    pending: list[tuple[int, Job]] = []
    claimed: dict[Path, str] = {}
    for k, row in enumerate(read_manifest(manifest)):
        where = f"{where_base}:{row.pop('_row')}"
        given = {f: v for f, v in row.items() if v not in (None, "")}
        try:
            job = check_job({**(settings or {}), **given}, check_outputs=False)
            if client is not None or workers is not None or scheduler is not None:
                job = _absolute(job)
            for path in job.outputs.values():
                target = Path(path)
                if target in claimed:
                    raise ValueError(f"{target}: {claimed[target]} writes it too")
                claimed[target] = where
        except ValueError as err:
            results[k] = Row(where, "failed", str(err))
            continue
        if not job.force:
            if _complete(job):
                why = f"skipped: {job.out} is complete (--force renders it again)"
                results[k] = Row(where, "skipped", why)
                continue
            # an incomplete output is rendered again, over what is there
            job = dataclasses.replace(job, force=any(Path(p).exists() for p in job.outputs.values()))
        pending.append((k, dataclasses.replace(job, where=where)))
    total = len(results) + len(pending)
    own_client = client is None and (workers is not None or scheduler is not None)
    if own_client and pending:  # first, so that a cluster that cannot start is the one error said
        client = start_cluster(workers) if scheduler is None else connect(scheduler)
    bar = _bar(total, quiet)
    interrupted = False
    try:
        for k in sorted(results):
            _report(results[k], bar, quiet)
        run = _on_cluster(client, pending) if client is not None else _here(pending)
        for k, result in run:
            results[k] = result
            _report(result, bar, quiet)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if own_client and client is not None:
            _close(client, stop_now=interrupted and scheduler is None)
        for _, job in pending:
            _sweep(job)
        if bar is not None:
            bar.close()
    rows = tuple(results[k] for k in sorted(results))
    return Summary(rows, total, time.perf_counter() - started, interrupted)


def _absolute(job: Job) -> Job:
    """`job` with every path it names made absolute (`PATH_FIELDS`)."""

    def absolute(obj):
        paths = {}
        for field in PATH_FIELDS:
            value = getattr(obj, field, None)
            if value and not (field == "params" and value == "uniform"):
                paths[field] = os.path.abspath(value)
        return dataclasses.replace(obj, **paths)

    return dataclasses.replace(absolute(job), source=absolute(job.source), settings=absolute(job.settings))


def _complete(job: Job) -> bool:
    if not is_complete(job.out):
        return False
    extras = [Path(p) for f, p in job.outputs.items() if f != "out"]
    return all(p.is_file() and p.stat().st_size > 0 for p in extras)


def _sweep(job: dict) -> None:
    """Remove what an unfinished render of `job` left beside its outputs: the temporary files (and
    PNG-frame folders) that `atomic_path` and `write_video` name ``.{name}.*``."""
    import shutil

    for path in job.outputs.values():
        target = Path(path)
        for leftover in target.parent.glob(f".{target.name}.*"):
            if leftover.is_dir():
                shutil.rmtree(leftover, ignore_errors=True)
            else:
                leftover.unlink(missing_ok=True)


_renderer: Renderer | None = None
_lock = threading.Lock()


def render_row(job: Job) -> Row:
    """Render one checked job in this process with its `Renderer` (made on the first call); a
    failure is returned as a failed `Row` with its one-line error, not raised. The function a
    worker runs."""
    import warnings

    from jaxtalk import _io
    from jaxtalk.render import enable_compilation_cache

    global _renderer
    where = job.where
    if not job.force and _complete(job):
        # The client skipped the rows that were complete when the run began, so only this run can
        # have finished this one since: Dask runs a finished row again when the worker holding its
        # result dies before the result is gathered.
        return Row(where, "done", f"{job.out}: complete already (an earlier attempt in this run)")
    with _lock:  # one render at a time in a process: TTS engines are not reentrant, and XLA is busy
        if _renderer is None:
            # imageio-ffmpeg starts ffmpeg with subprocess (fork + exec at once): JAX's warning does not apply
            warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)
            _io.plain_warnings()
            enable_compilation_cache()
            _renderer = Renderer()
        start = time.perf_counter()
        try:
            line, frames = _renderer.render_counted(job, quiet=True)
        except (ValueError, RuntimeError, OSError) as err:
            return Row(where, "failed", str(err), seconds=time.perf_counter() - start)
    return Row(where, "done", line, frames, time.perf_counter() - start)


def _here(pending: list[tuple[int, Job]]) -> Iterator[tuple[int, Row]]:
    for k, job in pending:
        yield k, render_row(job)


#: A row's error where its worker died, and the worker it was given to next died too.
DIED = "the worker rendering it died, and so did the one it was retried on"


def _on_cluster(client, pending: list[tuple[int, Job]]) -> Iterator[tuple[int, Row]]:
    """Each row as a task of its own, and no more of them out at once than the cluster has threads:
    the scheduler sends every task it has to some worker at once (a few rows are too few for its
    queueing), so a worker would hold rows it has not begun, and a worker that dies counts against
    every row it holds. A row whose worker died is sent again once, here, where the scheduler does
    not retry (``allowed-failures`` 0)."""
    import collections
    import uuid

    import distributed

    _check_workers(client)
    retries = 1 if client.run_on_scheduler(_allowed_failures) == 0 else 0
    token = uuid.uuid4().hex[:8]
    waiting = collections.deque((k, job, 0) for k, job in pending)
    futures: dict = {}
    done = distributed.as_completed()

    def send() -> None:
        # the threads are counted each time: a cluster's workers come, go and restart
        while waiting and done.count() < max(1, sum(client.nthreads().values())):
            k, job, tries = waiting.popleft()
            key = f"jaxtalk-row {job.where} {token}" + (f" retry {tries}" if tries else "")
            future = client.submit(render_row, job, key=key, pure=False)
            futures[future] = (k, job, tries)
            done.add(future)

    try:
        send()
        while waiting or not done.is_empty():
            _cli.check_interrupted()  # a Ctrl-C under `_cli.interruptible` ends the wait
            if not done.has_ready():
                time.sleep(0.05)
                send()
                continue
            future = next(done)
            k, job, tries = futures[future]
            # gathered first: a finished row's result lives on its worker, and if that worker has
            # died since, the scheduler renders the row again (its output is complete: at once)
            try:
                row = future.result()
            except distributed.KilledWorker:
                row = None
            except Exception as err:  # a row's failure is its own: reported, the others go on
                row = Row(job.where, "failed", f"{type(err).__name__}: {err}")
            if row is None and tries < retries:
                waiting.appendleft((k, job, tries + 1))
            elif row is None:
                row = Row(job.where, "failed", DIED)
            send()
            if row is not None:
                yield k, row
    finally:
        client.cancel(list(futures), force=True)


def _allowed_failures(dask_scheduler) -> int:
    """The scheduler's ``allowed-failures``: how many deaths of a row's workers it lets pass."""
    return int(dask_scheduler.allowed_failures)


def _check_workers(client) -> None:
    def version() -> str:
        from jaxtalk._version import __version__

        return __version__

    from jaxtalk._version import __version__

    try:
        versions = client.run(version)
    except ImportError as err:
        raise ValueError(f"a worker of the cluster cannot import jaxtalk ({err})") from None
    for address, theirs in versions.items():
        if theirs != __version__:
            raise ValueError(f"worker {address} has jaxtalk {theirs}, this process {__version__}")


def _close(client, *, stop_now: bool = False) -> None:
    """Close `client` and its local cluster; with `stop_now` (Ctrl-C), kill the workers first, so
    that a long row does not run on to its end (what it left is swept away by the caller)."""
    import logging

    # The scheduler logs each connection that a killed worker drops, traceback included, at INFO,
    # and the handler levels that `silence_logs` lowered are put back as the cluster closes: the
    # logger itself stays quiet until the cluster is closed.
    logger = logging.getLogger("distributed")
    level = logger.level
    logger.setLevel(logging.CRITICAL)
    try:
        _stop(client, stop_now)
    finally:
        logger.setLevel(level)


def _stop(client, stop_now: bool) -> None:
    cluster = client.cluster
    if stop_now:
        import signal

        try:
            pids = client.run(os.getpid, on_error="return")
        except (OSError, TimeoutError):
            pids = {}
        import psutil  # a requirement of distributed

        for pid in pids.values():
            if not isinstance(pid, int):
                continue
            try:
                worker = psutil.Process(pid)
                for process in [*worker.children(recursive=True), worker]:  # its ffmpeg too
                    process.send_signal(signal.SIGKILL)
            except psutil.Error:
                pass
    client.close()
    if cluster is not None:
        cluster.close()


def _bar(total: int, quiet: bool):
    if quiet or not sys.stderr.isatty():
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # no progress bar without tqdm; the run itself is unaffected
        return None
    return tqdm(total=total, unit="row", leave=False)


def _report(row: Row, bar, quiet: bool) -> None:
    if bar is not None:
        bar.update(1)
    if quiet:
        return
    stream = sys.stderr if row.status == "failed" else sys.stdout
    write: Callable = bar.write if bar is not None else print
    write(row.line(), file=stream)
