"""Command-line checks shared by ``python -m master``, ``python -m slave`` and the relay.

Every flag is checked by argparse itself, before the program opens a socket or starts a
process: the ``type=`` of each flag is one of the checkers below, and a bad value ends
the run with one line on stderr that names the flag, and exit status 2::

    master: argument --duration: must be > 0 s, got -5 (python -m master --help)

The config file and ``--set`` values are checked by :mod:`common.config` in the same
one-line form (``config key vehicle.mass_kg must be > 0, got -1 (configs/default.toml)``).

Usage::

    ap = OneLineParser(prog="python -m slave", name="slave")
    ap.add_argument("--duration", type=number(gt=0, unit="s"))
    ap.add_argument("--summary", type=writable_file)
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

__all__ = ["SCHED_FIFO_PRIORITIES", "OneLineParser", "existing_file", "integer", "number",
           "port", "writable_file"]

#: The SCHED_FIFO priorities Linux accepts (``sched_get_priority_min/max``).
SCHED_FIFO_PRIORITIES = (1, 99)


class OneLineParser(argparse.ArgumentParser):
    """An :class:`argparse.ArgumentParser` whose errors are one line, ``NAME: message``,
    with exit status 2 (argparse prints the whole usage block instead)."""

    def __init__(self, *args: Any, name: str, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.name = name

    def error(self, message: str) -> NoReturn:
        self.fail(f"{message} ({self.prog} --help)")

    def fail(self, message: str) -> NoReturn:
        """One line on stderr, exit 2: for checks argparse cannot make alone (two flags
        that exclude each other, a flag that needs another)."""
        sys.stderr.write(f"{self.name}: {message}\n")
        sys.stderr.flush()
        raise SystemExit(2)


def _parse_number(text: str, convert: Callable[[str], float], what: str) -> float:
    try:
        return convert(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None


def _bounds(value: float, text: str, gt: float | None, ge: float | None, le: float | None,
            unit: str) -> None:
    u = f" {unit}" if unit else ""
    for ok, rule in ((gt is None or value > gt, f"> {gt:g}{u}" if gt is not None else ""),
                     (ge is None or value >= ge, f">= {ge:g}{u}" if ge is not None else ""),
                     (le is None or value <= le, f"<= {le:g}{u}" if le is not None else "")):
        if not ok:
            raise argparse.ArgumentTypeError(f"must be {rule}, got {text}")


def number(*, gt: float | None = None, ge: float | None = None, le: float | None = None,
           unit: str = "") -> Callable[[str], float]:
    """A finite float within the bounds, e.g. ``number(gt=0, unit="s")`` for a duration."""

    def check(text: str) -> float:
        value = _parse_number(text, float, "a number" + (f" of {unit}" if unit else ""))
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be a finite number, got {text}")
        _bounds(value, text, gt, ge, le, unit)
        return value

    check.__name__ = "number"
    return check


def integer(*, ge: int | None = None, le: int | None = None) -> Callable[[str], int]:
    """An integer within ``[ge, le]``, e.g. ``integer(ge=0)`` for a seed."""

    def check(text: str) -> int:
        value = int(_parse_number(text, int, "an integer"))
        _bounds(value, text, None, ge, le, "")
        return value

    check.__name__ = "integer"
    return check


def port(*, allow_zero: bool = False) -> Callable[[str], int]:
    """A UDP port, 1–65535 (``allow_zero``: 0 = any free port)."""
    lo = 0 if allow_zero else 1
    what = "a port, 0 (any free) or 1-65535" if allow_zero else "a port, 1-65535"

    def check(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = -1
        if not lo <= value <= 65535:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text}")
        return value

    check.__name__ = "port"
    return check


def parsed_by(parse: Callable[[str], object],
              error: type[ValueError] = ValueError) -> Callable[[str], str]:
    """The string itself, once ``parse`` took it; the ``error`` ``parse`` raises for bad
    text becomes the flag's one-line message (an address, an impairment string)."""
    def check(text: str) -> str:
        try:
            parse(text)
        except error as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
        return text

    check.__name__ = getattr(parse, "__name__", "value")
    return check


def existing_file(text: str) -> str:
    """A file that exists and can be read (a config file, a key file)."""
    p = Path(text)
    if not p.is_file():
        raise argparse.ArgumentTypeError(
            f"{text}: {'is a directory' if p.is_dir() else 'file not found'}")
    if not os.access(p, os.R_OK):
        raise argparse.ArgumentTypeError(f"{text}: cannot be read (permissions)")
    return text


def writable_file(text: str) -> str:
    """A file the run may write at its end (summary, flight record, logs): not a
    directory, and its folder exists and is writable, or can be created where the nearest
    existing folder is writable. Nothing is created here."""
    if not text:
        raise argparse.ArgumentTypeError("expected a file name, got ''")
    p = Path(text).expanduser()
    if p.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a directory; give a file name")
    if p.exists():
        if not os.access(p, os.W_OK):
            raise argparse.ArgumentTypeError(f"{text} cannot be written (permissions)")
        return text
    folder = p.absolute().parent
    while not folder.exists():
        folder = folder.parent
    if not folder.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: {folder} is not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(
            f"{text} cannot be written: {folder} is not writable")
    return text
