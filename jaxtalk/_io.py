"""File IO at the edge: atomic writes (temporary files in the same folder, renamed at the end:
an interrupted or failed command leaves no partial file and never destroys an existing one, and a
command's outputs appear all together or not at all), checked reads of ``.npz`` files, and a
video's frames read with ffmpeg (`read_frames`).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import warnings
from collections.abc import Iterator
from pathlib import Path

import numpy as np

# `read_frames` runs ffmpeg through imageio-ffmpeg, whose Popen has a preexec_fn, so CPython runs
# its fork hooks and JAX's hook warns that a fork may deadlock. A fork that execs at once (all that
# the subprocess module does) cannot: the warning is silenced for subprocess's spawns alone, so
# that the capture commands, which read their videos while JAX runs, print nothing of it.
# (`decode_frames` passes no preexec_fn, so its spawns never run the hooks.)
warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called", category=RuntimeWarning,
                        module="subprocess")  # fmt: skip


class Outputs:
    """The files and folders one command writes, written all or none.

    Each output is checked when it is added, so a command adds them all before any work: its folder
    must exist and be writable, a file must not be a folder, and without `overwrite` it must not
    exist (a folder may exist empty). `file` and `folder` return a temporary path beside the target
    (named ``.{name}.*``) to write to. Leaving the ``with`` block normally renames every one onto its
    target; an error or Ctrl-C removes them all, so a failed command leaves nothing behind and never
    destroys an existing output. `where` names each output in the errors (a flag, a field).
    """

    def __init__(self, *, overwrite: bool = False) -> None:
        self.overwrite = overwrite
        self._planned: list[tuple[Path, Path]] = []  # (target, temporary)

    def file(self, path: str | os.PathLike, where: str = "") -> Path:
        """A temporary file to write `path`'s content to (same suffix)."""
        target, folder = self._check(path, where, want_folder=False)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=target.suffix, dir=folder)
        os.close(fd)
        return self._plan(target, Path(tmp))

    def folder(self, path: str | os.PathLike, where: str = "", *, parents: bool = False) -> Path:
        """A temporary folder to fill with what `path` is to hold. With `parents`, `path`'s missing
        parent folders are made when the outputs are renamed into place (not before)."""
        target, folder = self._check(path, where, want_folder=True, parents=parents)
        return self._plan(target, Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=folder)))

    def _check(self, path, where: str, *, want_folder: bool, parents: bool = False) -> tuple[Path, Path]:
        target = Path(path)
        said = f"{where} {target}" if where else str(target)
        folder = target.parent if str(target.parent) else Path(".")
        while parents and not folder.exists() and folder != folder.parent:
            folder = folder.parent  # the temporary folder waits in the nearest one there is
        if not folder.is_dir():
            raise ValueError(f"{said}: the folder {folder} does not exist")
        if not os.access(folder, os.W_OK):
            raise ValueError(f"{said}: the folder {folder} is not writable")
        if any(target == t for t, _ in self._planned):
            raise ValueError(f"{said}: named twice as an output")
        if not want_folder and target.is_dir():
            raise ValueError(f"{said}: is a folder, not a file")
        if want_folder and target.exists() and not target.is_dir():
            raise ValueError(f"{said}: is a file, not a folder")
        if not self.overwrite:
            if want_folder and target.is_dir() and any(target.iterdir()):
                raise ValueError(f"{said}: exists and is not empty (use --force to overwrite)")
            if not want_folder and target.exists():
                raise ValueError(f"{said}: exists already (use --force to overwrite)")
        return target, folder

    def _plan(self, target: Path, tmp: Path) -> Path:
        self._planned.append((target, tmp))
        return tmp

    def __enter__(self) -> Outputs:
        return self

    def __exit__(self, kind, error, traceback) -> None:
        if kind is None:
            self.commit()
        else:
            self.discard()

    def commit(self) -> None:
        """Rename every temporary output onto its target (an existing one is replaced)."""
        umask = os.umask(0)
        os.umask(umask)
        try:
            for target, tmp in self._planned:
                # mkstemp's 0600 and mkdtemp's 0700 are for the temporary paths only
                os.chmod(tmp, (0o777 if tmp.is_dir() else 0o666) & ~umask)
                target.parent.mkdir(parents=True, exist_ok=True)
                if tmp.is_dir() and target.is_dir():
                    old = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
                    target.replace(old / target.name)
                    tmp.replace(target)
                    shutil.rmtree(old)
                else:
                    os.replace(tmp, target)
        finally:
            self.discard()

    def discard(self) -> None:
        """Remove every temporary output not yet renamed."""
        for _, tmp in self._planned:
            if tmp.is_dir():
                shutil.rmtree(tmp, ignore_errors=True)
            elif tmp.exists():
                tmp.unlink()
        self._planned.clear()


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, *, overwrite: bool = True) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success rename it onto `path`, else delete it
    (`Outputs` with one file)."""
    with Outputs(overwrite=overwrite) as out:
        yield out.file(path)


def read_text(path: str | os.PathLike, what: str, *, encoding: str = "utf-8") -> str:
    """The text of the user's file `path`; a `ValueError` names the file when it is missing
    (``{path}: {what} not found``), unreadable, or not UTF-8 (``utf-8-sig`` also drops a BOM)."""
    p = Path(path)
    try:
        return p.read_bytes().decode(encoding)
    except FileNotFoundError:
        raise ValueError(f"{p}: {what} not found") from None
    except UnicodeDecodeError as err:
        raise ValueError(f"{p}: not a text file in UTF-8 (byte {err.start})") from None
    except OSError as err:
        raise ValueError(f"{p}: cannot read it ({err.strerror})") from None


def write_png(path: str | os.PathLike, image, *, overwrite: bool = True) -> None:
    """Write a uint8 (H, W, 3) image as PNG, atomically; a ValueError names a bad output path."""
    import imageio.v3 as iio

    if not str(path).lower().endswith(".png"):
        raise ValueError(f"{path}: expected a .png file name")
    with atomic_path(path, overwrite=overwrite) as tmp:
        iio.imwrite(tmp, image, extension=".png")


def read_npz(
    path: str | os.PathLike, what: str, required: tuple[str, ...], *, numeric: tuple[str, ...] = ()
) -> dict:
    """The arrays of an ``.npz`` file as a dict, after checking that it holds `required`, and that
    the arrays named in `numeric` (where present) hold numbers.

    A `ValueError` names the file and says it is not a `what` (missing file, not a zip, a damaged
    array, missing keys, text where numbers belong).
    """
    import tokenize
    import zipfile
    import zlib

    import numpy as np

    if not os.path.exists(path):
        raise ValueError(f"{path}: no such {what}")
    if os.path.isfile(path) and not zipfile.is_zipfile(path):
        # numpy would guess a pickle and suggest allow_pickle=True, which is never the answer here
        raise ValueError(f"{path}: not a {what} (not an .npz file: no zip archive)")
    # what numpy and zipfile raise for a damaged archive or array header (numpy parses the header
    # with Python's own tokenizer, hence the syntax errors)
    damaged = (OSError, ValueError, EOFError, SyntaxError, tokenize.TokenError, zipfile.BadZipFile,
               zlib.error, UnicodeDecodeError, MemoryError, OverflowError, KeyError)  # fmt: skip
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except damaged as err:
        message = " ".join(str(err).split())
        raise ValueError(f"{path}: not a {what} (.npz): {type(err).__name__}: {message}") from None
    missing = [k for k in required if k not in arrays]
    if missing:
        raise ValueError(f"{path}: not a {what} (missing {', '.join(missing)})")
    for k in numeric:
        if k in arrays and arrays[k].dtype.kind not in "biuf":
            raise ValueError(f"{path}: not a {what} ({k} holds {arrays[k].dtype} values, not numbers)")
    return arrays


def plain_warnings() -> None:
    """Print warnings as one line, ``warning: message`` on stderr, as the command lines do (not
    Python's file, line number and source line)."""
    import sys
    import warnings

    def show(message, category, filename, lineno, file=None, line=None):
        print(f"warning: {message}", file=sys.stderr if file is None else file)

    warnings.showwarning = show


#: How far before a clip's first frame `read_frames` seeks the file; it decodes the rest.
SEEK_BEFORE = 2.0


def _seek(first: int, fps: float) -> tuple[list[str], list[str]]:
    """ffmpeg's input and output options that start a video at frame `first` (> 0): a tenth of a
    frame early, so that rounding cannot skip it (half a frame early would make ffmpeg's
    constant-rate output repeat it). ffmpeg seeks the file to `SEEK_BEFORE` earlier and decodes
    the rest: seeking the file right to the frame gives broken frames in MPEG program streams
    (GRID's .mpg: 8 frames of every 12)."""
    t = (first - 0.1) / fps
    before = max(0.0, t - SEEK_BEFORE)
    return (["-ss", f"{before:.6f}"] if before else []), ["-ss", f"{t - before:.6f}"]


def read_frames(path: Path, first: int = 0, count: int | None = None) -> tuple[list[np.ndarray], float]:
    """The frames of a video (and its frame rate): all of them, or `count` from frame `first` on
    (ffmpeg seeks there rather than decoding the frames before)."""
    import imageio.v2 as imageio

    try:
        reader = imageio.get_reader(str(path), "ffmpeg")
        fps = float(reader.get_meta_data().get("fps", 25.0))
        if first > 0:
            reader.close()
            seek_in, seek_out = _seek(first, fps)
            reader = imageio.get_reader(str(path), "ffmpeg", input_params=seek_in, output_params=seek_out)
        frames = []
        for f in reader:
            frames.append(np.asarray(f))
            if count is not None and len(frames) == count:
                break
        reader.close()
    except Exception as err:
        # imageio-ffmpeg appends ffmpeg's whole log; its first line says what is wrong
        first_line = str(err).strip().splitlines()[0] if str(err).strip() else ""
        raise ValueError(f"{path}: unreadable video ({type(err).__name__}: {first_line})") from None
    if not frames:
        raise ValueError(f"{path}: the video has no frames" + (f" from frame {first} on" if first else ""))
    return frames, fps


def decode_frames(path: Path, first: int, count: int, fps: float) -> np.ndarray:
    """(count or fewer, H, W, 3) uint8: the frames `read_frames(path, first, count)` gives, from
    one ffmpeg process of raw frames and no probing of the file beforehand (a third of the time
    for a short clip, which is mostly ffmpeg starting); `fps` is the video's frame rate."""
    import re
    import subprocess

    import imageio_ffmpeg

    seek_in, seek_out = _seek(first, fps) if first > 0 else ([], [])
    cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-nostdin", *seek_in, "-i", str(path),
           "-pix_fmt", "rgb24", "-vcodec", "rawvideo", "-f", "image2pipe", *seek_out,
           "-frames:v", str(int(count)), "-"]  # fmt: skip
    try:
        done = subprocess.run(cmd, capture_output=True, timeout=600)
    except (OSError, subprocess.TimeoutExpired) as err:
        raise ValueError(f"{path}: unreadable video ({type(err).__name__}: {err})") from None
    log = done.stderr.decode("utf-8", "replace")
    # the size of the raw frames, from the output stream's line of ffmpeg's log
    size = re.search(r"Output #0.*?Stream #\S+.*?Video: rawvideo.*?(\d{2,5})x(\d{2,5})", log, re.S)
    if done.returncode != 0 or size is None:
        lines = [ln for ln in log.strip().splitlines() if ln.strip()]
        raise ValueError(f"{path}: unreadable video (ffmpeg: {lines[-1] if lines else done.returncode})")
    w, h = int(size.group(1)), int(size.group(2))
    frames = np.frombuffer(done.stdout, np.uint8)
    if frames.size == 0 or frames.size % (h * w * 3):
        raise ValueError(f"{path}: the video has no frames" + (f" from frame {first} on" if first else ""))
    return frames.reshape(-1, h, w, 3)
