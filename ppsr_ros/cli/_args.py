"""The CLI's argument types (every value range-checked: a bad one is a one-line usage error) and its progress bar."""

from __future__ import annotations

import argparse
import math
import re
import sys
import time
from pathlib import Path

from ppsr_ros.errors import UsageError


def _integer(low: int, high: int | None = None) -> argparse._TypeFunc:  # type: ignore[name-defined]
    """An argparse type: an integer in ``[low, high]``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'{text!r} is not an integer') from None
        if value < low or (high is not None and value > high):
            raise argparse.ArgumentTypeError(
                f'must be {">= " + str(low) if high is None else f"in {low}..{high}"}, got {value}')
        return value
    return parse


def _number(low: float = -math.inf, high: float = math.inf, *, open_low: bool = False,
            open_high: bool = False) -> argparse._TypeFunc:  # type: ignore[name-defined]
    """An argparse type: a finite float in the interval (ends open or closed)."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'{text!r} is not a number') from None
        inside = (value > low if open_low else value >= low) and (value < high if open_high else value <= high)
        if not math.isfinite(value) or not inside:
            interval = f'{"(" if open_low else "["}{low:g}, {high:g}{")" if open_high else "]"}'
            raise argparse.ArgumentTypeError(f'must be a finite number in {interval}, got {text}')
        return value
    return parse


_NAMESPACE = re.compile(r'(/[A-Za-z_][A-Za-z0-9_]*)+')


def _namespace(text: str) -> str:
    if text and not _NAMESPACE.fullmatch(text):
        raise argparse.ArgumentTypeError(f'{text!r} is not a ROS namespace (e.g. /room or /robot_1/room)')
    return text


def _scheduler(text: str) -> str:
    from ppsr_ros.cluster import parse_scheduler  # no Dask import: only the check of the value

    try:
        return parse_scheduler(text)
    except UsageError as exc:
        raise argparse.ArgumentTypeError(str(exc).split(': ', 1)[-1]) from exc


def _check_output(path: Path, what: str) -> None:
    """Refuse an output path that cannot be created: a parent that is a regular file."""
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise UsageError(f'{what} {path}: {parent} is a file, not a folder')
            return


SEED = _integer(0, 2**32 - 1)
COUNT = _integer(1)   # a size or count that must be positive
COUNT0 = _integer(0)  # one where 0 means 'the default' or 'none'


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (raised, printed by :func:`main`)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(f'{self.prog}: {message}')


def _progress(done: int, total: int, started: float, label: str) -> None:
    width = 30
    filled = int(width * done / max(total, 1))
    rate = done / max(time.monotonic() - started, 1e-9)
    sys.stderr.write(f'\r{label} [{"#" * filled}{"." * (width - filled)}] {done}/{total} '
                     f'({rate:.1f}/s)')
    sys.stderr.flush()
