"""Training data as a source of statistics: in memory, or in partitions (one bag each) on workers.

No rclpy, no Dask: a :class:`BagPartitions` source takes a *runner*, anything with
``map(fn, *iterables) -> list`` (:class:`SerialRunner` here; :class:`ppsr_ros.cluster.DaskRunner` on a
Dask cluster). The estimators (:mod:`ppsr_ros.learning`) only ask a source for:

* ``check(k, n_actions)``: whether the traces can be learned from (``ValueError`` when not);
* ``row_keys(k, n_actions, history_actions)``: one key per trace and kind (``test``, ``hist``,
  ``obs``), equal exactly when the inputs are, so the same distinct rows become centres;
* ``rows(k, wanted)``: the rows of given global trace indices (centres, the median samples, the
  priors' training tests), in the order asked;
* ``reduce(fn, k, args, ...)``: the sum over all traces of ``fn(parts_of_a_batch, *args)``, a dict of
  arrays (the sufficient statistics ``P_TH``, ``P_HH``, ``P_H`` and the operators' sums);
* ``sample(n, seed)``: ``n`` whole traces (the paper protocol's belief points).

So a model trained from partitions is the model trained in memory on the same traces, up to the
order in which the statistics are added (relative differences of about 1e-15 on the sums). What
crosses the network: each partition's path and trace indices to the workers; back to the driver,
16-byte digests of each trace's three keys, the rows asked for (a few thousand) and the sums (the
largest is ``P_HH``, ``n_basis^2`` floats, 32 MB at the paper's 2000 basis functions). A worker
holds one partition at a time; the driver holds the digests and the statistics, never a bag.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
import uuid
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from ppsr_ros.errors import BagError
from ppsr_ros.features import split_trace
from ppsr_ros.traces import BAG_STRIDE, Episode, LoadReport, Traces, load_episodes, make_traces, subsample_indices
from ppsr_ros.worlds import get_world

__all__ = ['BagPartitions', 'Partition', 'Runner', 'SerialRunner', 'TraceSource', 'TracesSource', 'drop_cache',
           'load_partition', 'sample_traces']

Report = Callable[[str, float], None]
Stat = Callable[..., dict[str, NDArray]]
TRACE_FIELDS = ('actions', 'observations', 'states', 'collided', 'episode', 'start')


class Runner(Protocol):
    """Runs ``fn`` on each item of the iterables (like the builtin ``map``) and returns the results in order."""

    def map(self, fn: Callable[..., Any], *iterables: Iterable[Any]) -> list[Any]: ...

    def iterate(self, fn: Callable[..., Any], *iterables: Iterable[Any]) -> Iterator[Any]:
        """As :meth:`map`, but each result in order as soon as it and those before it are done (then let go)."""

    def everywhere(self, fn: Callable[..., Any], *args: Any) -> None:
        """Run ``fn(*args)`` once on every machine that runs tasks (and here)."""


class SerialRunner:
    """The partitions one after another in this process (what the tests compare a cluster with)."""

    def map(self, fn: Callable[..., Any], *iterables: Iterable[Any]) -> list[Any]:
        return list(map(fn, *iterables))

    def iterate(self, fn: Callable[..., Any], *iterables: Iterable[Any]) -> Iterator[Any]:
        return map(fn, *iterables)

    def everywhere(self, fn: Callable[..., Any], *args: Any) -> None:
        fn(*args)


class TraceSource(Protocol):
    """What :meth:`ppsr_ros.learning.SpectralPSR.fit_source` learns from (see the module docstring)."""

    n_traces: int
    length: int
    state_dim: int

    def check(self, k: int, n_actions: int) -> None: ...
    def row_keys(self, k: int, n_actions: int, history_actions: bool) -> dict[str, NDArray]: ...
    def rows(self, k: int, wanted: dict[str, tuple[str, NDArray[np.intp]]]) -> dict[str, NDArray]: ...
    def reduce(self, fn: Stat, k: int, args: tuple[Any, ...], batch_size: int, stage: str,
               report: Report) -> dict[str, NDArray]: ...
    def sample(self, n: int, seed: int) -> Traces: ...


# -- the parts of traces, and sums over them ---------------------------------------------------------
def trace_parts(traces: Traces, k: int) -> dict[str, NDArray]:
    """:func:`ppsr_ros.features.split_trace` of the traces, plus ``label``: the state at the test's start."""
    parts = split_trace(traces.actions, traces.observations, k)
    parts['label'] = traces.states[:, k]
    return parts


def _slice(parts: dict[str, NDArray], sl: slice | NDArray[np.intp]) -> dict[str, NDArray]:
    return {name: v[sl] for name, v in parts.items()}


def _add(total: dict[str, NDArray] | None, more: dict[str, NDArray]) -> dict[str, NDArray]:
    if total is None:
        return {name: np.array(v, copy=True) for name, v in more.items()}
    for name, v in more.items():
        total[name] += v
    return total


def batched_sum(fn: Stat, parts: dict[str, NDArray], args: tuple[Any, ...], batch_size: int,
                report: Report | None = None) -> dict[str, NDArray] | None:
    """``fn`` over consecutive batches of ``parts``, added in order (None when there are no rows)."""
    n = len(parts['mid_act'])
    total = None
    starts = range(0, n, batch_size)
    for b, i in enumerate(starts):
        total = _add(total, fn(_slice(parts, slice(i, min(i + batch_size, n))), *args))
        if report is not None:
            report((b + 1) / len(starts))
    return total


def _check_traces(traces: Traces, k: int, n_actions: int) -> None:
    if traces.actions.shape[1] < 2 * k + 1:
        raise ValueError(f'traces have {traces.actions.shape[1]} steps; k = {k} needs {2 * k + 1}')
    if traces.actions.min() < 0 or traces.actions.max() >= n_actions:
        raise ValueError(f'action indices outside 0..{n_actions - 1}')
    if not np.isfinite(traces.observations).all():
        raise ValueError('observations are not finite')


# -- in memory ------------------------------------------------------------------------------------------
class TracesSource:
    """Traces held in this process (what ``fit(traces)`` learns from)."""

    def __init__(self, traces: Traces) -> None:
        self.traces = traces
        self.n_traces = len(traces)
        self.length = int(traces.actions.shape[1])
        self.state_dim = int(traces.states.shape[-1])
        self._parts: tuple[int, dict[str, NDArray]] | None = None

    def parts(self, k: int) -> dict[str, NDArray]:
        if self._parts is None or self._parts[0] != k:
            self._parts = (k, trace_parts(self.traces, k))
        return self._parts[1]

    def check(self, k: int, n_actions: int) -> None:
        _check_traces(self.traces, k, n_actions)

    def row_keys(self, k: int, n_actions: int, history_actions: bool) -> dict[str, NDArray]:
        from ppsr_ros.features import row_keys

        return row_keys(self.parts(k), n_actions, history_actions)

    def rows(self, k: int, wanted: dict[str, tuple[str, NDArray[np.intp]]]) -> dict[str, NDArray]:
        parts = self.parts(k)
        return {name: parts[part][idx] for name, (part, idx) in wanted.items()}

    def reduce(self, fn: Stat, k: int, args: tuple[Any, ...], batch_size: int, stage: str,
               report: Report) -> dict[str, NDArray]:
        # the traces of each bag (their episode ids say which) are summed first, then the bags in order:
        # the order in which BagPartitions adds them, so that a model from partitions is this one
        parts = self.parts(k)
        bag = self.traces.episode // BAG_STRIDE
        edges = np.flatnonzero(np.diff(bag)) + 1
        groups = np.split(np.arange(len(bag)), edges)
        total = None
        for g, rows in enumerate(groups):
            part = _slice(parts, slice(int(rows[0]), int(rows[-1]) + 1))
            total = _add(total, batched_sum(fn, part, args, batch_size,
                                            lambda f, g=g: report(stage, (g + f) / len(groups))))
        assert total is not None  # check() refused empty traces
        return total

    def sample(self, n: int, seed: int) -> Traces:
        idx = subsample_indices(self.n_traces, n, seed)
        return self.traces if idx is None else _take(self.traces, idx)


def sample_traces(data: Traces | TraceSource, n: int, seed: int) -> Traces:
    """``n`` whole traces of ``data``, chosen as :func:`ppsr_ros.traces.subsample` chooses them."""
    return data.sample(n, seed) if not isinstance(data, Traces) else TracesSource(data).sample(n, seed)


def _take(traces: Traces, idx: NDArray[np.intp]) -> Traces:
    return Traces(*(getattr(traces, f)[idx] for f in TRACE_FIELDS))


# -- in partitions ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Partition:
    """One bag of a fleet, as a worker reads it: the windows of ``length`` steps of its episodes.

    ``run``: names this run's cache of decoded episodes in the temporary folder of the machine that
    reads the bag (``''``: none), so that the passes after the first read a bag's episodes from an
    ``.npz`` written by the first (the bag itself is decoded once per machine, not once per pass).
    """

    path: str
    index: int      # its place among the bags (episode ids are offset by it, as when read together)
    world: str
    length: int
    run: str = ''


def _cache_dir(run: str) -> Path:
    return Path(tempfile.gettempdir()) / f'ppsr-partitions-{run}'


def drop_cache(run: str) -> None:
    """Remove this machine's cache of the run ``run`` (what :meth:`BagPartitions.close` runs everywhere)."""
    shutil.rmtree(_cache_dir(run), ignore_errors=True)


def _read_episodes(p: Partition) -> tuple[list[Episode], LoadReport]:
    if not p.run:
        return load_episodes([p.path], p.world, min_steps=p.length, bag_offset=p.index, allow_none=True)
    cache = _cache_dir(p.run) / f'{p.index}.npz'
    if cache.exists():
        with np.load(cache, allow_pickle=False) as z:
            cut = np.cumsum(z['lengths'])[:-1]
            episodes = [Episode(int(e), a, o, s, c, t) for e, a, o, s, c, t in zip(
                z['ids'], np.split(z['actions'], np.cumsum(z['lengths'] - 1)[:-1]), np.split(z['observations'], cut),
                np.split(z['states'], cut), np.split(z['collided'], cut), np.split(z['stamps'], cut), strict=True)]
        return episodes, LoadReport()
    episodes, report = load_episodes([p.path], p.world, min_steps=p.length, bag_offset=p.index, allow_none=True)
    if not episodes:  # nothing to cache: a bag with no episode long enough adds no traces
        return episodes, report
    cache.parent.mkdir(parents=True, exist_ok=True)
    part = cache.with_suffix(f'.{os.getpid()}.tmp.npz')
    np.savez(part, ids=np.array([e.episode for e in episodes], np.int64),
             lengths=np.array([len(e.states) for e in episodes], np.int64),
             **{f: np.concatenate([getattr(e, f) for e in episodes])
                for f in ('actions', 'observations', 'states', 'collided', 'stamps')})
    os.replace(part, cache)  # whole or not at all: a worker killed while writing leaves no half file
    return episodes, report


def load_partition(p: Partition, chosen: NDArray[np.intp] | None = None) -> tuple[Traces, LoadReport]:
    """The partition's traces (only those at ``chosen``, when given) and what loading dropped."""
    episodes, report = _read_episodes(p)
    if not any(len(e.actions) >= p.length for e in episodes):
        w = get_world(p.world)  # no traces in this bag: an empty share (the others may have some)
        traces = Traces(np.zeros((0, p.length), np.int64), np.zeros((0, p.length + 1, w.obs_dim)),
                        np.zeros((0, p.length + 1, w.state_dim)), np.zeros((0, p.length + 1), bool),
                        np.zeros(0, np.int64), np.zeros(0, np.int64))
    else:
        traces = make_traces(episodes, p.length)
    return (traces if chosen is None else _take(traces, chosen)), report


def _digests(rows: Sequence[NDArray]) -> NDArray[np.uint8]:
    """One 16-byte BLAKE2b digest per row of the arrays ``rows`` taken together (``-0.0`` is ``0.0``)."""
    n = len(rows[0])
    flat = [np.ascontiguousarray(np.asarray(r, dtype=np.float64).reshape(n, -1) + 0.0) for r in rows]
    out = np.empty((n, 16), np.uint8)
    for i in range(n):
        h = hashlib.blake2b(digest_size=16)
        for r in flat:
            h.update(r[i].tobytes())
        out[i] = np.frombuffer(h.digest(), np.uint8)
    return out


def _scan(p: Partition, k: int, history_actions: bool) -> dict[str, Any]:
    """Worker: count the partition's traces, check them, and digest their keys."""
    traces, report = load_partition(p)
    if not len(traces):
        empty = np.zeros((0, 16), np.uint8)
        return {'n': 0, 'state_dim': int(traces.states.shape[-1]), 'actions': (0, 0), 'finite': True,
                'episodes': report.episodes, 'steps': report.steps, 'problems': report.problems,
                'keys': {'test': empty, 'hist': empty, 'obs': empty}}
    parts = split_trace(traces.actions, traces.observations, k)
    return {'n': len(traces), 'state_dim': int(traces.states.shape[-1]),
            'actions': (int(traces.actions.min()), int(traces.actions.max())),
            'finite': bool(np.isfinite(traces.observations).all()),
            'episodes': report.episodes, 'steps': report.steps, 'problems': report.problems,
            'keys': {'test': _digests([parts['test_obs'], parts['test_act']]),
                     'hist': _digests([parts['hist_obs']] + ([parts['hist_act']] if history_actions else [])),
                     'obs': _digests([parts['mid_obs']])}}


def _rows(p: Partition, chosen: NDArray[np.intp], k: int, wanted: dict[str, tuple[str, NDArray[np.intp]]]
          ) -> dict[str, NDArray]:
    """Worker: the rows at partition-local positions (of the chosen traces)."""
    parts = trace_parts(load_partition(p, chosen)[0], k)
    return {name: parts[part][idx] for name, (part, idx) in wanted.items()}


def _partition_sum(p: Partition, chosen: NDArray[np.intp], k: int, fn: Stat, args: tuple[Any, ...],
                   batch_size: int) -> dict[str, NDArray] | None:
    """Worker: ``fn`` summed over the partition's chosen traces, in batches."""
    return batched_sum(fn, trace_parts(load_partition(p, chosen)[0], k), args, batch_size)


def _traces_at(p: Partition, chosen: NDArray[np.intp], idx: NDArray[np.intp]) -> Traces:
    """Worker: whole traces at partition-local positions (of the chosen traces)."""
    return _take(load_partition(p, chosen)[0], idx)


class BagPartitions:
    """Traces from bags, one partition per bag, computed on by ``runner`` (see the module docstring).

    The traces are the windows of ``2k + 1`` steps; ``traces`` and ``seed`` subsample like
    :func:`ppsr_ros.traces.subsample` on all of the bags' windows read together, so the model equals
    the one trained in memory on ``subsample(make_traces(load_episodes(paths), 2k + 1), traces, seed)``.
    The first pass over the bags (counts, checks, digests) runs when the source is made.

    Each machine caches the bags' decoded episodes in its temporary folder until :meth:`close` (it is
    a context manager).

    Raises:
        BagError: from the workers, when a bag cannot be read (which bag, and why).
    """

    def __init__(self, paths: Sequence[str | os.PathLike[str]], *, world: str, k: int, runner: Runner,
                 traces: int = 0, seed: int = 0, history_actions: bool = False) -> None:
        self.k = k
        self.length = 2 * k + 1
        self.run = uuid.uuid4().hex[:12]
        self.partitions = [Partition(str(path), i, world, self.length, self.run) for i, path in enumerate(paths)]
        self.runner = runner
        self.history_actions = history_actions
        n = len(self.partitions)
        found = runner.map(_scan, self.partitions, [k] * n, [history_actions] * n)
        total = sum(s['n'] for s in found)
        idx = subsample_indices(total, traces, seed)
        chosen = np.arange(total) if idx is None else idx
        bounds = np.cumsum([0] + [s['n'] for s in found])
        for s, lo, hi in zip(found, bounds[:-1], bounds[1:], strict=True):
            s['chosen'] = (chosen[(chosen >= lo) & (chosen < hi)] - lo).astype(np.intp)
            s['keys'] = {kind: v[s['chosen']] for kind, v in s['keys'].items()}
        self._scanned = found
        self._offsets = np.cumsum([0] + [len(s['chosen']) for s in found])
        self.n_traces = int(self._offsets[-1])
        if not self.n_traces:
            raise BagError(f'no usable episodes of at least {self.length} steps in {", ".join(map(str, paths))}'
                           + (f' ({found[0]["problems"][0]})' if found and found[0]['problems'] else ''))
        self.state_dim = int(found[0]['state_dim']) if found else 0
        self.load_report = LoadReport(sum(s['episodes'] for s in found), sum(s['steps'] for s in found),
                                      [line for s in found for line in s['problems']])

    def close(self) -> None:
        """Remove the decoded episodes each machine cached for this run."""
        self.runner.everywhere(drop_cache, self.run)

    def __enter__(self) -> BagPartitions:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _own_k(self, k: int) -> None:
        if k != self.k:
            raise ValueError(f'these partitions hold traces for k = {self.k}, not {k}')

    # -- the source protocol -----------------------------------------------------------------------------
    def check(self, k: int, n_actions: int) -> None:
        self._own_k(k)
        scanned = [s for s in self._scanned if len(s['chosen'])]
        if not scanned:
            raise ValueError(f'no traces of {self.length} steps in the bags')
        if min(s['actions'][0] for s in scanned) < 0 or max(s['actions'][1] for s in scanned) >= n_actions:
            raise ValueError(f'action indices outside 0..{n_actions - 1}')
        if not all(s['finite'] for s in scanned):
            raise ValueError('observations are not finite')

    def row_keys(self, k: int, n_actions: int, history_actions: bool) -> dict[str, NDArray]:
        self._own_k(k)
        if history_actions != self.history_actions:
            raise ValueError(f'these partitions were digested with history_actions = {self.history_actions}')
        return {kind: np.concatenate([s['keys'][kind] for s in self._scanned]) for kind in ('test', 'hist', 'obs')}

    def _split(self, idx: NDArray[np.intp]) -> list[tuple[int, NDArray[np.intp], NDArray[np.intp]]]:
        """``(partition, local positions, places in idx)`` for each partition that holds some of ``idx``."""
        owner = np.searchsorted(self._offsets, idx, side='right') - 1
        return [(int(i), (idx[owner == i] - self._offsets[i]).astype(np.intp), np.flatnonzero(owner == i))
                for i in np.unique(owner)]

    def _map(self, fn: Callable[..., Any], at: list[int], *per_job: list[Any]) -> list[Any]:
        return self.runner.map(fn, [self.partitions[i] for i in at], [self._scanned[i]['chosen'] for i in at],
                               *per_job)

    def rows(self, k: int, wanted: dict[str, tuple[str, NDArray[np.intp]]]) -> dict[str, NDArray]:
        self._own_k(k)
        jobs: dict[int, dict[str, tuple[str, NDArray[np.intp]]]] = {}
        places: dict[tuple[int, str], NDArray[np.intp]] = {}
        for name, (part, idx) in wanted.items():
            for i, local, where in self._split(np.asarray(idx, dtype=np.intp)):
                jobs.setdefault(i, {})[name] = (part, local)
                places[(i, name)] = where
        order = sorted(jobs)
        got = self._map(_rows, order, [k] * len(order), [jobs[i] for i in order])
        out: dict[str, NDArray] = {}
        for i, rows in zip(order, got, strict=True):
            for name, values in rows.items():
                if name not in out:
                    out[name] = np.empty((len(wanted[name][1]), *values.shape[1:]), values.dtype)
                out[name][places[(i, name)]] = values
        missing = set(wanted) - set(out)
        if missing:
            raise ValueError(f'no rows asked for {sorted(missing)}')
        return out

    def reduce(self, fn: Stat, k: int, args: tuple[Any, ...], batch_size: int, stage: str,
               report: Report) -> dict[str, NDArray]:
        self._own_k(k)
        live = [i for i, s in enumerate(self._scanned) if len(s['chosen'])]
        n = len(live)
        # one bag's sums at a time, in the order of the bags whatever order the workers finish in: the
        # driver holds the total and one share (each is n_basis^2 floats and more), never all of them
        sums = self.runner.iterate(_partition_sum, [self.partitions[i] for i in live],
                                   [self._scanned[i]['chosen'] for i in live], [k] * n, [fn] * n, [args] * n,
                                   [batch_size] * n)
        total = None
        for part in sums:
            if part is not None:
                total = _add(total, part)
        report(stage, 1.0)
        assert total is not None  # check() refused empty partitions
        return total

    def sample(self, n: int, seed: int) -> Traces:
        idx = subsample_indices(self.n_traces, n, seed)
        jobs = self._split(np.arange(self.n_traces) if idx is None else idx)
        got = self._map(_traces_at, [i for i, _, _ in jobs], [local for _, local, _ in jobs])
        return Traces(*(np.concatenate([getattr(t, f) for t in got]) for f in TRACE_FIELDS))
