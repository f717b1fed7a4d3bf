"""One cache per process of what a render loads and compiles: heads, parameter files and
synthesisers.

A `Synthesiser`'s programs are jitted for its head, mode, kernel and grid, and compiling them takes
seconds where a warm render takes a tenth of one. Every way in (`jaxtalk.say`,
`render_utterance`, the command line and manifests, Dask workers, the server) asks this module,
so a process compiles each combination once: a second `say` costs what a reused synthesiser
costs.

- A head folder is loaded once per size; the key carries the times its files were written, so a
  head rebuilt in place is loaded again.
- A synthesiser is keyed by its head object (the cache holds the head, so the key stays its own),
  mode, kernel and grid. The least recently used beyond `MAX_SYNTHESISERS` are dropped, with the
  device memory of their images.
- A parameter file is read once (with its write time in the key), and resolved for a head
  (`Coarticulation.resolve`) once.

The functions are safe to call from several threads: each entry is made once, under a lock.
"""

from __future__ import annotations

import collections
import os
import threading
from pathlib import Path

from jaxtalk.coarticulation import FittedParams
from jaxtalk.head import Head, default_head_path, load_default
from jaxtalk.plan import Coarticulation
from jaxtalk.render._synth import Synthesiser, resolve_mode

#: The synthesisers kept at most (each holds its head's images on the device).
MAX_SYNTHESISERS = 8
#: The head files whose write times tell a rebuilt head from the one cached.
_HEAD_FILES = ("head.toml", "points.json", "samples.json", "coarticulation.npz", "idle.npz")

_lock = threading.RLock()
_heads: dict[tuple, Head] = {}
_params: dict[tuple, FittedParams] = {}
_synths: collections.OrderedDict[tuple, Synthesiser] = collections.OrderedDict()
_coarticulations: dict[tuple, tuple] = {}


def _stamp(folder: Path) -> tuple:
    stamps = []
    for name in _HEAD_FILES:
        try:
            stamps.append(os.stat(folder / name).st_mtime_ns)
        except OSError:
            stamps.append(None)
    return tuple(stamps)


def head(folder: str | os.PathLike | Head | None = None, size: int | None = None) -> Head:
    """The head of `folder` (None or "" for the shipped one; a `Head` is taken as it is), scaled to
    `size` pixels high where given (`Head.resized`), loaded once per process."""
    if isinstance(folder, Head):
        return folder.resized(size) if size else folder
    path = Path(folder).resolve() if folder else None
    key = (str(path) if path else None, size or 0, _stamp(path or default_head_path()))
    with _lock:
        if key not in _heads:
            loaded = Head.load(path) if path else load_default()
            _heads[key] = loaded.resized(size) if size else loaded
        return _heads[key]


def params(path: str | os.PathLike) -> FittedParams:
    """The coarticulation parameter file `path` (`FittedParams.load`), read once per process."""
    p = Path(path).resolve()
    try:
        written = os.stat(p).st_mtime_ns
    except OSError:
        return FittedParams.load(path)  # its own error names the file
    key = (str(p), written)
    with _lock:
        if key not in _params:
            _params[key] = FittedParams.load(path)
        return _params[key]


def coarticulation(head: Head, file: str | os.PathLike | None = None) -> Coarticulation:
    """`Coarticulation.resolve` of `head` with the parameter file `file` (None: the head's own;
    "uniform": the uniform defaults), resolved once per head and file."""
    given = file if file is None or str(file) == "uniform" else params(file)
    key = (id(head), given if given is None or isinstance(given, str) else id(given))
    with _lock:
        entry = _coarticulations.get(key)
        if entry is None or entry[0] is not head or entry[1] is not given:
            entry = (head, given, Coarticulation.resolve(head, given))
            _coarticulations[key] = entry
            while len(_coarticulations) > 4 * MAX_SYNTHESISERS:
                _coarticulations.pop(next(iter(_coarticulations)))
        return entry[2]


def synthesiser(head: Head, mode: str, kernel: str = "imq", grid: int | str = "auto") -> Synthesiser:
    """The `Synthesiser` of `head`, `mode`, `kernel` and `grid`, made (and so compiled) once."""
    mode = resolve_mode(head, mode)  # "auto" and the mode it stands for share one synthesiser
    key = (id(head), mode, kernel, grid)
    with _lock:
        synth = _synths.get(key)
        if synth is None or synth.head is not head:
            synth = Synthesiser(head, mode=mode, kernel=kernel, grid=grid)
            _synths[key] = synth
            while len(_synths) > MAX_SYNTHESISERS:
                _synths.popitem(last=False)
        _synths.move_to_end(key)
        return synth


def clear() -> None:
    """Forget every cached head, parameter file and synthesiser."""
    with _lock:
        _heads.clear()
        _params.clear()
        _synths.clear()
        _coarticulations.clear()
