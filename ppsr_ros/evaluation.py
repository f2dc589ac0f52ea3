"""Belief points, planning for a model, and the closed-loop evaluation (DESIGN sections 7 and 9).

No rclpy. The closed loop runs N simulated episodes at once; the learned agents see only what the
robot sees (images or pressures, and their own actions); the oracle sees the true pose. An episode
ends when the goal is reached or after ``max_steps`` actions. Steps to goal count actions taken; a
failed episode counts ``max_steps`` (so means are lower bounds of the true means).
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ppsr_ros.learning import BeliefFilter, label_vectors
from ppsr_ros.planning import Policy, Transitions, value_iteration
from ppsr_ros.traces import Traces
from sim_nodes import pen as pen_world
from sim_nodes import room as room_world

__all__ = ['EpisodeStats', 'belief_experience', 'evaluate_agent', 'make_env', 'oracle_experience', 'plan',
           'reward_fn', 'run_evaluation', 'simulate_traces', 'NOOP']

FloatArray = NDArray[np.float64]
#: the room's no-op (no translation, no turn), excluded from greedy policies (FINDINGS item 4)
NOOP = 1


def make_env(world: str, n: int, *, layout: str = 'paper', seed: int = 0, noise: float | None = None
             ) -> room_world.RoomEnv | pen_world.PenEnv:
    """The vectorised environment of a world (sensor noise: the world's default when ``None``)."""
    extra = {} if noise is None else {'noise': noise}
    if world == 'room':
        return room_world.RoomEnv(n, layout=layout, seed=seed, **extra)
    return pen_world.PenEnv(n, seed=seed, **extra)


def simulate_traces(world: str, n: int, length: int, *, layout: str = 'paper', seed: int = 0) -> Traces:
    """``n`` independent traces of ``length`` uniform random actions from random starts (paper V-B)."""
    env = make_env(world, n, layout=layout, seed=seed)
    rng = np.random.default_rng(seed + 7)
    scale = 255.0 if world == 'room' else 1.0
    obs = [env.observe().reshape(n, -1) / scale]
    states = [env.poses.copy()]
    collided = [env.collided.copy()]
    actions = rng.integers(0, 6, size=(n, length))
    for t in range(length):
        obs.append(env.step(actions[:, t]).reshape(n, -1) / scale)
        states.append(env.poses.copy())
        collided.append(env.collided.copy())
    return Traces(actions, np.stack(obs, 1), np.stack(states, 1), np.stack(collided, 1), np.arange(n),
                  np.zeros(n, np.int64))


def reward_fn(world: str, layout: str = 'paper'):  # noqa: ANN201
    """``f(observations, states, collided, raw=None) -> (rewards, goal)`` for a world's task.

    ``observations`` are scaled as the learner sees them; ``raw``, when given, is what the simulator
    returned (the room's uint8 images), which spares converting back.
    """
    if world == 'room':
        w = room_world.RoomWorld(layout)

        def room(obs: FloatArray, states: FloatArray, collided: NDArray[np.bool_],  # noqa: ANN202
                 raw: NDArray[np.uint8] | None = None):
            images = raw if raw is not None else np.rint(np.asarray(obs).reshape(-1, 10, 10, 3) * 255.0)
            return room_world.rewards(w, np.asarray(images, np.uint8).reshape(-1, 10, 10, 3), collided)

        return room

    def pen(obs: FloatArray, states: FloatArray, collided: NDArray[np.bool_],  # noqa: ANN202
            raw: FloatArray | None = None):
        return pen_world.rewards(np.asarray(states)[:, 0], collided)

    return pen


def allowed_actions(world: str) -> list[int]:
    """What a greedy policy may choose: every action but the room's no-op."""
    return [a for a in range(6) if not (world == 'room' and a == NOOP)]


def _experience_from(states_fn, traces: Traces, steps: int, rewards) -> Transitions:  # noqa: ANN001
    steps = min(steps, traces.actions.shape[1])
    xs, acts, rs, nxt, term = [], [], [], [], []
    x = states_fn(None, 0)
    for t in range(steps):
        a = traces.actions[:, t]
        x_next = states_fn(x, t + 1)
        r, goal = rewards(traces.observations[:, t + 1], traces.states[:, t + 1], traces.collided[:, t + 1])
        xs.append(x)
        acts.append(a)
        rs.append(r)
        nxt.append(x_next)
        term.append(goal)
        x = x_next
    return Transitions(np.concatenate(xs), np.concatenate(acts).astype(np.int64), np.concatenate(rs),
                       np.concatenate(nxt), np.concatenate(term))


def belief_experience(filt: BeliefFilter, traces: Traces, *, steps: int, rewards) -> Transitions:  # noqa: ANN001
    """Filter each trace from the average initial state for ``steps`` steps; every (b, a, r, b')."""
    n = len(traces)

    def beliefs(prev: FloatArray | None, t: int) -> FloatArray:
        if prev is None:
            return np.tile(filt.initial, (n, 1))
        out, _ = filt.update_batch(prev, traces.actions[:, t - 1], traces.observations[:, t])
        return out

    return _experience_from(beliefs, traces, steps, rewards)


def oracle_experience(traces: Traces, *, steps: int, rewards, metric: str) -> Transitions:  # noqa: ANN001
    """The same experience with the true pose (as label vectors) in place of the belief."""
    return _experience_from(lambda prev, t: label_vectors(traces.states[:, t], metric), traces, steps, rewards)


def plan(experience: Transitions, world: str, *, dims: Sequence[int] | None = None, **options: float) -> Policy:
    """Value iteration on the experience, optionally on a subset of its coordinates."""
    if dims is not None:
        d = list(dims)
        experience = Transitions(experience.states[:, d], experience.actions, experience.rewards,
                                 experience.next_states[:, d], experience.terminal)
    return value_iteration(experience, n_actions=6, allowed=allowed_actions(world), **options)  # type: ignore[arg-type]


@dataclass
class EpisodeStats:
    """Per-episode outcomes of one agent."""

    steps: NDArray[np.int64]     # actions until the goal (max_steps when not reached)
    success: NDArray[np.bool_]
    reward: FloatArray           # undiscounted sum

    def summary(self) -> dict[str, float]:
        return {'mean_steps': float(self.steps.mean()), 'median_steps': float(np.median(self.steps)),
                'success_rate': float(self.success.mean()), 'mean_reward': float(self.reward.mean())}


def evaluate_agent(kind: str, *, world: str, layout: str, episodes: int, seed: int, max_steps: int,
                   policy: Policy | None = None, filt: BeliefFilter | None = None,
                   dims: Sequence[int] | None = None, record_actions: bool = False,
                   starts: FloatArray | None = None, noise: float | None = None,
                   timings: dict[str, float] | None = None) -> tuple[EpisodeStats, NDArray[np.int64] | None]:
    """Run one agent in the closed loop.

    Args:
        kind: ``'random'``, ``'oracle'`` (policy on true-pose label vectors) or ``'belief'`` (policy on
            the filtered belief, coordinates ``dims`` when given).
        record_actions: also return the ``(episodes, max_steps)`` actions taken (-1 after the end).
        starts: ``(episodes, state_dim)`` start states; random from ``seed`` when omitted.
        noise: the sensors' noise; the world's default when omitted.
        timings: when given, seconds spent per stage are added to it: ``decide`` (policy look-up),
            ``simulate`` (dynamics and sensing), ``reward`` and ``filter``.

    The start poses come from ``seed`` alone, so every agent starts from the same poses.
    """
    env = make_env(world, episodes, layout=layout, seed=seed, noise=noise)
    if starts is not None:
        env.reset(np.asarray(starts, dtype=np.float64).reshape(episodes, -1).squeeze(-1) if world == 'pen'
                  else np.asarray(starts, dtype=np.float64).reshape(episodes, -1))
    rng = np.random.default_rng(seed + 12345)
    rewards = reward_fn(world, layout)
    obs = env.observe()
    states = env.poses
    _, goal0 = rewards(obs.reshape(episodes, -1) / (255.0 if world == 'room' else 1.0), states,
                       np.zeros(episodes, bool))
    done = goal0.copy()
    steps = np.where(done, 0, max_steps).astype(np.int64)
    total = np.zeros(episodes)
    beliefs = np.tile(filt.initial, (episodes, 1)) if filt is not None else None
    taken = np.full((episodes, max_steps), -1, np.int64) if record_actions else None
    metric = 'room' if world == 'room' else 'pen'
    cols = list(dims) if dims is not None else None
    scale = 255.0 if world == 'room' else 1.0
    clock = _StageClock(timings)
    for t in range(max_steps):
        rows = np.flatnonzero(~done)  # finished episodes are no longer simulated, filtered or planned
        if len(rows) == 0:
            break
        clock.start()
        if kind == 'random':
            actions = rng.integers(0, 6, size=episodes)[rows]  # the same stream whatever has finished
        elif kind == 'oracle':
            assert policy is not None
            actions, _ = policy.act(label_vectors(env.poses[rows], metric))
        else:
            assert policy is not None and beliefs is not None
            actions, _ = policy.act(beliefs[rows] if cols is None else beliefs[np.ix_(rows, cols)])
        if taken is not None:
            taken[rows, t] = actions
        clock.lap('decide')
        raw = env.step(actions, rows=rows)
        obs = raw.reshape(len(rows), -1) / scale
        clock.lap('simulate')
        r, goal = rewards(obs, env.poses[rows], env.collided[rows], raw=raw)
        total[rows] += r
        steps[rows[goal]] = t + 1
        done[rows[goal]] = True
        clock.lap('reward')
        if filt is not None and beliefs is not None:
            beliefs[rows], _ = filt.update_batch(beliefs[rows], actions, obs)
        clock.lap('filter')
    return EpisodeStats(steps, done, total), taken


class _StageClock:
    """Adds the seconds between laps to ``into[stage]``; does nothing without ``into``."""

    def __init__(self, into: dict[str, float] | None) -> None:
        self.into = into
        self.t = 0.0

    def start(self) -> None:
        if self.into is not None:
            self.t = time.perf_counter()

    def lap(self, stage: str) -> None:
        if self.into is not None:
            now = time.perf_counter()
            self.into[stage] = self.into.get(stage, 0.0) + now - self.t
            self.t = now


def run_evaluation(models: Sequence[tuple[str, Any]], *, episodes: int, seed: int, max_steps: int,
                   layout: str | None = None, subsets: bool | Collection[str] = False,
                   report: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """The evaluation of DESIGN section 9 for some models (``(name, PsrModel)`` pairs).

    Rows: the random agent; the oracle (the same planner on the true pose, with as many belief points
    as the largest model: the planner's ceiling); each model. With ``subsets``: every coordinate
    subset of each model is re-planned and run on selection episodes (seed + 1000, a tenth as many;
    all of them, first-k ones included, are in ``subset_selection``), and the best one is reported on
    these episodes as another row. ``subsets`` may name the models to do this for (default: all or none).

    Raises:
        PpsrError: for models of different worlds, without a policy, or with an unconverged one.
    """
    from ppsr_ros.errors import PpsrError

    show = report or (lambda row: None)
    worlds = {(m.meta['world'], m.meta.get('layout') or 'paper') for _, m in models}
    if len(worlds) != 1:
        raise PpsrError(f'the models are of different worlds/layouts: {sorted(worlds)}')
    world, model_layout = worlds.pop()
    layout = layout or model_layout
    for name, m in models:
        if not m.has_policy:
            raise PpsrError(f'{name}: has no policy (trained with --no-plan)')
        m.policy().require_converged()
    common = dict(world=world, layout=layout, episodes=episodes, seed=seed, max_steps=max_steps)
    rows: list[dict[str, Any]] = []
    selections: dict[str, Any] = {}
    started = time.monotonic()

    def add(name: str, method: str, dims: list[int], stats: EpisodeStats, **extra: Any) -> None:
        row = {'name': name, 'method': method, 'dims': dims, **stats.summary(), **extra}
        rows.append(row)
        show(row)

    add('random', 'random', [], evaluate_agent('random', **common)[0])
    n_plan = max(int(m.meta['policy']['plan_traces']) for _, m in models)
    steps = max(int(m.meta['policy']['plan_steps']) for _, m in models)
    sim = simulate_traces(world, n_plan, steps, layout=layout, seed=seed + 1)
    oracle = plan(oracle_experience(sim, steps=steps, rewards=reward_fn(world, layout),
                                    metric='room' if world == 'room' else 'pen'), world)
    oracle.require_converged()
    add('oracle (true pose)', 'oracle', [], evaluate_agent('oracle', policy=oracle, **common)[0],
        belief_points=len(oracle.actions))
    with_subsets = {n for n, _ in models} if subsets is True else set() if subsets is False else set(subsets)
    for name, m in models:
        method, d = m.meta['method'], int(m.meta['dim'])
        stats, _ = evaluate_agent('belief', policy=m.policy(), filt=m.make_filter(), **common)
        add(f'{method} d={d} ({name})', method, list(range(d)), stats, model=name)
        if name not in with_subsets:
            continue
        select = dict(common, seed=seed + 1000, episodes=max(episodes // 10, 200))
        best: tuple[float, list[int]] | None = None
        tried = []
        for r in range(1, d + 1):
            for combo in itertools.combinations(range(d), r):
                pol = plan(m.experience(), world, dims=combo)
                s, _ = evaluate_agent('belief', policy=pol, filt=m.make_filter(), dims=combo, **select)
                tried.append({'dims': list(combo), **s.summary()})
                if best is None or tried[-1]['mean_steps'] < best[0]:
                    best = (tried[-1]['mean_steps'], list(combo))
        selections[name] = {'seed': seed + 1000, 'episodes': select['episodes'], 'subsets': tried}
        assert best is not None
        pol = plan(m.experience(), world, dims=best[1])
        s, _ = evaluate_agent('belief', policy=pol, filt=m.make_filter(), dims=best[1], **common)
        add(f'{method} best subset {[i + 1 for i in best[1]]} ({name})', method, best[1], s, model=name,
            selected_on={'seed': seed + 1000, 'episodes': select['episodes'], 'mean_steps': best[0]})
    return {'world': world, 'layout': layout, 'episodes': episodes, 'max_steps': max_steps, 'seed': seed,
            'agents': rows, 'subset_selection': selections, 'seconds': time.monotonic() - started}
