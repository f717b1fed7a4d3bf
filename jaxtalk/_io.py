"""File IO at the edge: atomic writes (a temporary file in the same folder, renamed at the end:
an interrupted or failed write leaves no partial file and never destroys an existing one) and
checked reads of ``.npz`` files.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, *, overwrite: bool = True) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success rename it onto `path`, else delete it."""
    target = Path(path)
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        raise ValueError(f"{target}: the folder {folder} does not exist")
    if target.is_dir():
        raise ValueError(f"{target}: is a folder, not a file")
    if target.exists() and not overwrite:
        raise ValueError(f"{target}: exists already (use --force to overwrite)")
    if not os.access(folder, os.W_OK):
        raise ValueError(f"{target}: the folder {folder} is not writable")
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=target.suffix, dir=folder)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp_path, 0o666 & ~umask)  # mkstemp's 0600 is for the temporary file only
        os.replace(tmp_path, target)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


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
