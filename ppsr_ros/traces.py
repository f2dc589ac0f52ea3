"""From a recorded bag to episodes and fixed-length traces (no rclpy).

Pairing (README: Bags): the simulator stamps the observation and the ground-truth label of a
step with the stamp of the action that caused it, and the label carries the episode and step. So
an episode is the run of labels ``(e, 0), (e, 1), ...``; each label pairs with the one observation
of the same stamp and, for step >= 1, with the one action of the same episode and step.

Traces (paper section V-A): an episode of T actions is cut into the overlapping windows of L
consecutive steps that fit in it (the suffix algorithm), each window keeping the observation before
its first action too: ``o_0, (a_1, o_1), ..., (a_L, o_L)``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ppsr_ros.bagio import BagInfo, bag_info, read_messages
from ppsr_ros.errors import BagError
from ppsr_ros.worlds import WORLDS, World, get_world

__all__ = ['Episode', 'LoadReport', 'Traces', 'find_topics', 'load_episodes', 'make_traces', 'subsample',
           'subsample_indices', 'world_of_bag']

ACTION_TYPE = 'ppsr_msgs/msg/Action'
BAG_STRIDE = 1_000_000_000  # episode ids of the i-th bag read together start at i * BAG_STRIDE
LABEL_TYPE = 'ppsr_msgs/msg/GroundTruth'


@dataclass
class Episode:
    """One episode: ``T`` actions, ``T + 1`` observations and labels (step 0 first)."""

    episode: int
    actions: NDArray[np.int64]           # (T,)
    observations: NDArray[np.float64]    # (T + 1, obs_dim), images as floats in [0, 1]
    states: NDArray[np.float64]          # (T + 1, state_dim)
    collided: NDArray[np.bool_]          # (T + 1,)
    stamps: NDArray[np.int64]            # (T + 1,) header stamps in ns


@dataclass
class Traces:
    """``N`` fixed-length traces of ``L`` steps."""

    actions: NDArray[np.int64]           # (N, L)
    observations: NDArray[np.float64]    # (N, L + 1, obs_dim)
    states: NDArray[np.float64]          # (N, L + 1, state_dim)
    collided: NDArray[np.bool_]          # (N, L + 1)
    episode: NDArray[np.int64]           # (N,) source episode
    start: NDArray[np.int64]             # (N,) step of o_0 within the episode

    def __len__(self) -> int:
        return int(self.actions.shape[0])


@dataclass
class LoadReport:
    """What was dropped while pairing, and why."""

    episodes: int = 0
    steps: int = 0
    problems: list[str] = field(default_factory=list)


def find_topics(topics: Sequence[str] | dict[str, object], world: str) -> tuple[str, str, str]:
    """The bag's (action, ground_truth, observation) topics for ``world``, in any namespace.

    ``topics``: names, or the bag's :class:`~ppsr_ros.bagio.TopicInfo` by name (then each topic's message
    type is checked too).

    Raises:
        BagError: listing the topics the bag has when one is missing or ambiguous, or has another type.
    """
    w = get_world(world)
    found = []
    for rel, msgtype in (('action', ACTION_TYPE), ('ground_truth', LABEL_TYPE), (w.obs_topic, w.obs_type)):
        hits = [t for t in topics if t == '/' + rel or t.endswith('/' + rel)]
        if len(hits) != 1:
            what = 'no' if not hits else 'several'
            raise BagError(f'{what} {rel!r} topic for the {world} world; the bag has: '
                           f'{", ".join(sorted(topics)) or "no topics"}')
        declared = getattr(topics[hits[0]], 'type', msgtype) if isinstance(topics, dict) else msgtype
        if declared != msgtype:
            raise BagError(f'{hits[0]} is of type {declared}; the {world} world needs {msgtype}')
        found.append(hits[0])
    prefixes = {t[: -len(rel)] for t, rel in zip(found, ("action", "ground_truth", w.obs_topic), strict=True)}
    if len(prefixes) != 1:
        raise BagError(f'the topics {found} are in different namespaces')
    return found[0], found[1], found[2]


def world_of_bag(info: BagInfo) -> str:
    """The world a bag was recorded in: its ``custom_data`` says, or else its observation topic.

    Raises:
        BagError: when neither names a known world.
    """
    recorded = info.custom.get('world')
    if recorded:
        if recorded not in WORLDS:
            raise BagError(f'{info.path}: recorded in world {recorded!r:.40}, which is not one of {sorted(WORLDS)}')
        return recorded
    for name, w in WORLDS.items():
        if w.obs_topic and any(t.endswith('/' + w.obs_topic) for t in info.topics):
            return name
    raise BagError(f'{info.path}: no observation topic of a known world; the bag has: '
                   f'{", ".join(sorted(info.topics)) or "no topics"}')


def _stamp(msg: object) -> int:
    st = msg.header.stamp  # type: ignore[attr-defined]
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def _checked(what: str, where: str, check, value):  # noqa: ANN001, ANN202
    try:
        return check(value)
    except ValueError as exc:
        raise BagError(f'{where}: {what}: {exc}') from exc


def load_episodes(paths: Sequence[str | os.PathLike[str]], world: str, *, min_steps: int = 1, bag_offset: int = 0,
                  allow_none: bool = False) -> tuple[list[Episode], LoadReport]:
    """Read the episodes of one or more bags of ``world``.

    Episodes with a gap (a missing step), a label without its observation or an action without its
    label are cut before the first bad step; shorter than ``min_steps`` actions, they are dropped.
    Each cut is described in the report. Episode ids are offset by ``BAG_STRIDE`` per bag (``bag_offset`` is
    the place of the first of ``paths`` among all the bags, for a bag read on its own).

    Raises:
        BagError: on an unreadable bag, the wrong world or missing topics, or duplicated labels.
    """
    if world not in WORLDS:
        raise BagError(f'unknown world {world!r}; expected one of {sorted(WORLDS)}')
    w: World = WORLDS[world]
    report = LoadReport()
    episodes: list[Episode] = []
    for bag_index, path in enumerate(paths):
        info = bag_info(path)
        recorded = _recorded_world(info)
        if recorded and recorded != world:
            raise BagError(f'{path}: a bag of the {recorded} world, not of the {world} world')
        action_t, gt_t, obs_t = find_topics(info.topics, world)
        labels: dict[tuple[int, int], tuple[int, NDArray[np.float64], bool]] = {}
        observations: dict[int, NDArray[np.float64]] = {}
        actions: dict[tuple[int, int], int] = {}
        for topic, _, _, msg in read_messages(path, [action_t, gt_t, obs_t]):
            if topic == gt_t:
                key = (int(msg.episode), int(msg.step))
                if key in labels:
                    raise BagError(f'{path}: label for episode {key[0]} step {key[1]} appears twice')
                where = f'{path}: {topic} episode {key[0]} step {key[1]}'
                labels[key] = (_stamp(msg), _checked('label', where, w.label, msg.state), bool(msg.collided))
            elif topic == obs_t:
                where = f'{path}: {topic} at stamp {_stamp(msg)}'
                observations[_stamp(msg)] = _checked('observation', where, w.observation, msg)
            else:
                if msg.index >= w.n_actions:
                    raise BagError(f'{path}: {topic} episode {msg.episode} step {msg.step}: action {msg.index}, '
                                   f'the {world} world has actions 0..{w.n_actions - 1}')
                actions[(int(msg.episode), int(msg.step))] = int(msg.index)
        by_episode: dict[int, list[int]] = {}
        for e, s in labels:
            by_episode.setdefault(e, []).append(s)
        for e in sorted(by_episode):
            steps = sorted(by_episode[e])
            good = 0
            problem = ''
            for expected, s in enumerate(steps):
                if s != expected:
                    problem = f'gap: step {expected} missing'
                    break
                stamp = labels[(e, s)][0]
                if stamp not in observations:
                    problem = f'step {s}: no observation with the label\'s stamp'
                    break
                if s > 0 and (e, s) not in actions:
                    problem = f'step {s}: no action'
                    break
                good = s + 1
            if problem:
                report.problems.append(f'{path}: episode {e}: {problem}; kept {max(good - 1, 0)} steps')
            if good - 1 < min_steps:
                continue
            keys = [(e, s) for s in range(good)]
            episodes.append(Episode(
                episode=e + (bag_offset + bag_index) * BAG_STRIDE,
                actions=np.array([actions[k] for k in keys[1:]], dtype=np.int64),
                observations=np.stack([observations[labels[k][0]] for k in keys]),
                states=np.stack([labels[k][1] for k in keys]),
                collided=np.array([labels[k][2] for k in keys]),
                stamps=np.array([labels[k][0] for k in keys], dtype=np.int64)))
            report.episodes += 1
            report.steps += good - 1
    if not episodes and not allow_none:  # allow_none: one bag of many, read on its own
        raise BagError(f'no usable episodes of at least {min_steps} steps in {", ".join(map(str, paths))}'
                       + (f' ({report.problems[0]})' if report.problems else ''))
    return episodes, report


def _recorded_world(info: BagInfo) -> str:
    """The bag's world (an unknown recorded one refused), or '' when it has no known observation topic."""
    if info.custom.get('world'):
        return world_of_bag(info)
    try:
        return world_of_bag(info)
    except BagError:
        return ''  # find_topics says what is missing


def make_traces(episodes: Sequence[Episode], length: int, *, stride: int = 1) -> Traces:
    """Cut episodes into overlapping windows of ``length`` steps (suffix algorithm).

    Raises:
        ValueError: when no episode is long enough.
    """
    if length < 1 or stride < 1:
        raise ValueError(f'length and stride must be >= 1, got {length}, {stride}')
    parts: dict[str, list[NDArray]] = {k: [] for k in ('a', 'o', 's', 'c', 'e', 't')}
    for ep in episodes:
        T = len(ep.actions)
        starts = np.arange(0, T - length + 1, stride)
        if starts.size == 0:
            continue
        idx = starts[:, None] + np.arange(length + 1)[None, :]
        parts['a'].append(ep.actions[idx[:, :-1]])
        parts['o'].append(ep.observations[idx])
        parts['s'].append(ep.states[idx])
        parts['c'].append(ep.collided[idx])
        parts['e'].append(np.full(starts.size, ep.episode, dtype=np.int64))
        parts['t'].append(starts.astype(np.int64))
    if not parts['a']:
        raise ValueError(f'no episode has {length} steps')
    return Traces(*(np.concatenate(parts[k]) for k in ('a', 'o', 's', 'c', 'e', 't')))


def subsample_indices(total: int, n: int, seed: int) -> NDArray[np.intp] | None:
    """Which ``n`` of ``total`` traces :func:`subsample` keeps, in order (None: all of them)."""
    if not n or n >= total:
        return None
    return np.sort(np.random.default_rng(seed).choice(total, size=n, replace=False))


def subsample(traces: Traces, n: int, seed: int) -> Traces:
    """At most ``n`` of the traces, chosen by ``seed`` and kept in order (all when ``n`` is 0 or larger)."""
    idx = subsample_indices(len(traces), n, seed)
    if idx is None:
        return traces
    return Traces(*(getattr(traces, f)[idx] for f in ('actions', 'observations', 'states', 'collided', 'episode',
                                                      'start')))
