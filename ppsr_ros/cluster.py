"""Dask distributed as the runner of :mod:`ppsr_ros.partitions` (``--scheduler``; no rclpy).

Imported only when a command is given ``--scheduler``: without it nothing here runs and Dask need
not be installed. ``--scheduler ADDRESS`` connects to a running scheduler (``dask scheduler`` and
``dask worker ADDRESS`` on each machine); ``--scheduler local:N`` starts a
``distributed.LocalCluster`` of N worker processes of one thread each, on loopback only.

Tasks are pure functions of a partition (a bag path) and of what the driver sends, so a task lost
with its worker is run again by Dask on another worker and gives the same result; a task that fails
(a bag a worker cannot read) fails the command with the worker's message.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from ppsr_ros.errors import PpsrError, UsageError

__all__ = ['DaskRunner', 'parse_scheduler']

_LOCAL = re.compile(r'local:(\d+)')


def parse_scheduler(value: str) -> str:
    """Check a ``--scheduler`` value: ``local:N`` (1 <= N <= 256) or a scheduler address."""
    m = _LOCAL.fullmatch(value)
    if m:
        if not 1 <= int(m.group(1)) <= 256:
            raise UsageError(f'--scheduler {value}: the number of local workers must be 1..256')
        return value
    if value.startswith('local'):
        raise UsageError(f"--scheduler {value!r}: expected local:N (N workers on this machine) or an address")
    if not value or any(c.isspace() for c in value):
        raise UsageError(f'--scheduler {value!r}: not a scheduler address (e.g. tcp://10.0.0.5:8786)')
    return value


class DaskRunner:
    """``map`` on a Dask cluster; a context manager that closes what it started.

    Args:
        scheduler: ``local:N`` or a scheduler address (see :func:`parse_scheduler`).
        dashboard: serve the dashboard (needs bokeh; off by default on a local cluster).
    """

    def __init__(self, scheduler: str, *, dashboard: bool = False) -> None:
        try:
            from distributed import Client, LocalCluster
        except ImportError as exc:
            raise PpsrError("--scheduler needs Dask: pip install 'dask[distributed]' "
                            f'(see requirements.txt) ({exc})') from exc
        scheduler = parse_scheduler(scheduler)
        self._cluster = None
        m = _LOCAL.fullmatch(scheduler)
        try:
            if m:
                # processes, one thread each: the numpy work holds the GIL for long stretches; loopback only
                self._cluster = LocalCluster(n_workers=int(m.group(1)), threads_per_worker=1, processes=True,
                                             host='127.0.0.1', dashboard_address='127.0.0.1:0' if dashboard else None)
                self.client = Client(self._cluster)
            else:
                self.client = Client(scheduler, timeout='30s')
        except OSError as exc:
            self.close()
            raise PpsrError(f'--scheduler {scheduler}: cannot reach the scheduler ({exc})') from exc

    @property
    def dashboard(self) -> str | None:
        """The dashboard's address, when one is served."""
        try:
            return self.client.dashboard_link if self.client.scheduler_info().get('services', {}).get('dashboard') \
                else None
        except Exception:  # noqa: BLE001 -- an address is a courtesy
            return None

    @property
    def workers(self) -> int:
        return len(self.client.scheduler_info().get('workers', {}))

    def map(self, fn: Callable[..., Any], *iterables: Iterable[Any]) -> list[Any]:
        """``fn`` on each item, as Dask tasks; results in order (a failed task re-raises its error here)."""
        return list(self.iterate(fn, *iterables))

    def iterate(self, fn: Callable[..., Any], *iterables: Iterable[Any]) -> Iterator[Any]:
        """As :meth:`map`, yielding each result in order once it is done; a result is let go once yielded."""
        columns = [list(it) for it in iterables]
        if not columns or not columns[0]:
            return
        # arguments shared by every task (features, projections) are sent to the workers once
        shared = [self.client.scatter([col[0]], broadcast=True, hash=False)[0]  # in a list: one object, not each item
                  if len(col) > 1 and all(c is col[0] for c in col) and _large(col[0]) else None for col in columns]
        args = [[shared[j]] * len(col) if shared[j] is not None else col for j, col in enumerate(columns)]
        futures = self.client.map(fn, *args, pure=False)
        for i in range(len(futures)):
            result = futures[i].result()
            futures[i] = None  # the cluster may forget it
            yield result

    def everywhere(self, fn: Callable[..., Any], *args: Any) -> None:
        """``fn(*args)`` on every worker and here (e.g. removing what the workers cached)."""
        self.client.run(fn, *args)
        fn(*args)

    def close(self) -> None:
        client = getattr(self, 'client', None)
        if client is not None:
            client.close()
        if self._cluster is not None:
            self._cluster.close()

    def __enter__(self) -> DaskRunner:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _large(value: Any) -> bool:
    """Whether an argument shared by every task is worth sending once (anything but a small value)."""
    import numpy as np

    if isinstance(value, (int, float, str, bool, bytes, type(None))):
        return False
    if isinstance(value, np.ndarray):
        return value.nbytes > 1 << 16
    return True
