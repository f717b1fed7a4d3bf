"""What every command line shares: usage errors in one line."""

from __future__ import annotations

import argparse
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
