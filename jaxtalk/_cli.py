"""What every command line shares: usage errors in one line, and Ctrl-C that is never lost."""

from __future__ import annotations

import argparse
import contextlib
import signal
import threading
from collections.abc import Iterator
from typing import NoReturn


class Parser(argparse.ArgumentParser):
    """An `argparse.ArgumentParser` whose usage errors are one line on stderr, naming the flag and
    what was expected, with a pointer to ``--help`` (not argparse's usage block), and exit code 2.
    Its subcommands' parsers are of the same class."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"error: {one_line(message)} (see {self.prog} --help)\n")


def one_line(message: str) -> str:
    """`message` with its line breaks and runs of spaces as single spaces."""
    return " ".join(str(message).split())


_interrupted = threading.Event()


@contextlib.contextmanager
def interruptible() -> Iterator[None]:
    """Ctrl-C recorded, and acted on where the work checks for it (`check_interrupted`: after the
    speech, after the plan, at every frame, before the outputs are renamed into place).

    Python's own handler raises `KeyboardInterrupt` wherever the main thread happens to be, and
    one raised inside a garbage-collector callback (JAX registers one) is printed as "Exception
    ignored" and dropped: the render went on, or the process later killed itself with SIGINT
    instead of exiting with its status 130. Raised at a check, it is always caught."""
    _interrupted.clear()
    previous = signal.signal(signal.SIGINT, lambda signum, frame: _interrupted.set())
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        _interrupted.clear()


def check_interrupted() -> None:
    """A `KeyboardInterrupt` if Ctrl-C came under `interruptible`."""
    if _interrupted.is_set():
        raise KeyboardInterrupt
