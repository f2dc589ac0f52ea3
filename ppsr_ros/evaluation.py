"""The simulated worlds' closed-loop evaluation (README: Planning and acting); belief points and the
planners are in :mod:`ppsr_ros.protocols`.

No rclpy. The closed loop runs N simulated episodes at once; the learned agents see only what the
robot sees (images or pressures, and their own actions); the oracle sees the true pose. An episode
ends when the goal is reached or after ``max_steps`` actions. Steps to goal count actions taken; a
failed episode counts ``max_steps`` (so means are lower bounds of the true means).
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ppsr_ros.learning import BeliefFilter, label_vectors
from ppsr_ros.planning import Policy, QCache, Visits
from ppsr_ros.states import StateTracker
from ppsr_ros.traces import Traces
from ppsr_ros.worlds import get_world
from sim_nodes.streams import counter_integers, stream_key

__all__ = ['EpisodeStats', 'evaluate_agent', 'make_env', 'optimal_row', 'reward_fn', 'run_agent', 'run_evaluation',
           'simulate_traces']

FloatArray = NDArray[np.float64]


def make_env(world: str, n: int, *, layout: str = 'paper', seed: int = 0, noise: float | None = None):  # noqa: ANN201
    """The vectorised environment of a world (sensor noise: the world's default when ``None``)."""
    return get_world(world).make_env(n, layout=layout, seed=seed, noise=noise)


def simulate_traces(world: str, n: int, length: int, *, layout: str = 'paper', seed: int = 0,
                    noise: float | None = None) -> Traces:
    """``n`` independent traces of ``length`` uniform random actions from uniform random starts (paper V-B),
    seen with sensor noise ``noise`` (the world's default when None)."""
    w = get_world(world)
    env = w.make_env(n, layout=layout, seed=seed, noise=noise)
    rng = np.random.default_rng(seed + 7)
    obs = [env.observe().reshape(n, -1) / w.obs_scale]
    states = [env.poses.copy()]
    collided = [env.collided.copy()]
    actions = rng.integers(0, w.n_actions, size=(n, length))
    for t in range(length):
        obs.append(env.step(actions[:, t]).reshape(n, -1) / w.obs_scale)
        states.append(env.poses.copy())
        collided.append(env.collided.copy())
    return Traces(actions, np.stack(obs, 1), np.stack(states, 1), np.stack(collided, 1), np.arange(n),
                  np.zeros(n, np.int64))


def reward_fn(world: str, layout: str = 'paper', scheme: str = 'paper'):  # noqa: ANN201
    """``f(observations, states, collided, raw=None) -> (rewards, goal)`` for a world's task (:mod:`ppsr_ros.worlds`).

    ``observations`` are scaled as the learner sees them; ``raw``, when given, is what the simulator
    returned (the room's uint8 images), which spares converting back.
    """
    return get_world(world).rewards(layout, scheme)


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
                   tracker: StateTracker | None = None, dims: Sequence[int] | None = None,
                   record_actions: bool = False, starts: FloatArray | None = None, noise: float | None = None,
                   timings: dict[str, float] | None = None, first_id: int = 0, cache: QCache | None = None
                   ) -> tuple[EpisodeStats, NDArray[np.int64] | None]:
    """Run one agent in the closed loop.

    Args:
        kind: ``'random'``, ``'oracle'`` (policy on true-pose label vectors) or ``'belief'`` (policy on
            the state ``tracker`` tracks, or the recursive belief of ``filt``; coordinates ``dims`` when given).
        record_actions: also return the ``(episodes, max_steps)`` actions taken (-1 after the end).
        starts: ``(episodes, state_dim)`` start states; random from ``seed`` when omitted.
        noise: the sensors' noise; the world's default when omitted.
        timings: when given, seconds spent per stage are added to it: ``state`` (the planner's state
            from what the tracker holds), ``decide`` (policy look-up), ``simulate`` (dynamics and
            sensing), ``reward`` and ``filter`` (the tracker's step).
        first_id: the id of the first episode: episode ``i``'s sensor noise and random actions are
            functions of the seed and its id alone (:mod:`sim_nodes.streams`), so a share of the starts
            run elsewhere with their ids (:func:`evaluate_sharded`) has the outcomes they have here.
        cache: the Q values of the states met before (:class:`ppsr_ros.planning.QCache`: the same values,
            fewer searches); a new one when omitted. Given, its ``hits`` count the look-ups it saved.

    The start poses come from ``seed`` alone, so every agent starts from the same poses. The goal is
    judged with the paper's reward function (the goal test is the same under every scheme).
    """
    w = get_world(world)
    env = w.make_env(episodes, layout=layout, seed=seed, noise=noise, first_id=first_id)
    if starts is not None:
        given = np.asarray(starts, dtype=np.float64).reshape(episodes, -1)
        env.reset(given.squeeze(-1) if w.state_dim == 1 else given)
    action_key = stream_key(seed, 12345)
    rewards = w.rewards(layout, 'paper')
    raw0 = env.observe()
    obs0 = raw0.reshape(episodes, -1) / w.obs_scale
    _, goal0 = rewards(obs0, env.poses, np.zeros(episodes, bool), raw=raw0)
    done = goal0.copy()
    steps = np.where(done, 0, max_steps).astype(np.int64)
    total = np.zeros(episodes)
    if tracker is None and filt is not None:
        tracker = StateTracker(filt, 'recursive', k=1)
    if tracker is not None:
        tracker.start(obs0)
    taken = np.full((episodes, max_steps), -1, np.int64) if record_actions else None
    cols = list(dims) if dims is not None else None
    visits = Visits() if policy is not None and policy.revisit != 'same' else None  # what each episode did where
    if cache is None and policy is not None:
        cache = QCache()  # the values of states met before (a sixth of a noise-free room's): the same values
    clock = _StageClock(timings)
    for t in range(max_steps):
        rows = np.flatnonzero(~done)  # finished episodes are no longer simulated, filtered or planned
        if len(rows) == 0:
            break
        clock.start()
        if kind == 'random':
            actions = counter_integers(action_key, env.ids[rows], np.full(len(rows), t), w.n_actions)
        elif kind == 'oracle':
            assert policy is not None
            actions, _ = policy.act(label_vectors(env.poses[rows], w.label_metric), seed=seed,
                                    episodes=env.ids[rows], step=t, visits=visits, cache=cache)
        else:
            assert policy is not None and tracker is not None
            x = tracker.states(rows)
            clock.lap('state')
            actions, _ = policy.act(x if cols is None else x[:, cols], seed=seed, episodes=env.ids[rows], step=t,
                                    visits=visits, cache=cache)
        if taken is not None:
            taken[rows, t] = actions
        clock.lap('decide')
        raw = env.step(actions, rows=rows)
        obs = raw.reshape(len(rows), -1) / w.obs_scale
        clock.lap('simulate')
        r, goal = rewards(obs, env.poses[rows], env.collided[rows], raw=raw)
        total[rows] += r
        steps[rows[goal]] = t + 1
        done[rows[goal]] = True
        if visits is not None:
            visits.forget(env.ids[rows[goal]])
        clock.lap('reward')
        if tracker is not None:
            tracker.step(actions, obs, rows)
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


def optimal_row(world: str, *, layout: str, episodes: int, seed: int, max_steps: int,
                count: int | None = None) -> tuple[dict[str, Any], NDArray[np.int64]]:
    """The exact-optimum row on the first ``count`` of the evaluation's starts (all when None), and its steps.

    A start the search cannot solve within ``max_steps`` counts ``max_steps`` and fails, like an agent.
    Solved start sets are cached (:func:`ppsr_ros.optimal.cached_optimum`). ``lower_bound_mean_steps``
    is the mean of what the search proved; ``exact_share`` the share of starts where that is the optimum.
    """
    from ppsr_ros.optimal import cached_optimum

    w = get_world(world)
    n = episodes if count is None else min(count, episodes)
    starts = w.make_env(episodes, layout=layout, seed=seed).poses[:n]
    best, proven = cached_optimum(world, starts, layout=layout, max_steps=max_steps)
    ok = best >= 0
    steps = np.where(ok, best, max_steps)
    lower = np.minimum(np.where(ok, proven, max_steps), steps)
    row = {'name': 'optimal (exact fewest steps)', 'method': 'optimal', 'dims': [],
           'mean_steps': float(steps.mean()), 'median_steps': float(np.median(steps)),
           'success_rate': float(ok.mean()), 'mean_reward': float('nan'), 'starts': n, 'ratio_to_optimal': 1.0,
           'lower_bound_mean_steps': float(lower.mean()),
           # exact: the optimum proven, or proven to need more than max_steps
           'exact_share': float(((ok & (proven == best)) | (~ok & (proven > max_steps))).mean())}
    return row, steps


def _agent_share(kind: str, model: Any, policy: Policy | None, common: dict[str, Any], first_id: int,
                 starts: FloatArray) -> EpisodeStats:
    """One share of an agent's starts (a task of :func:`run_evaluation` on a runner)."""
    if model is not None:
        policy = model.policy()
    stats, _ = evaluate_agent(kind, policy=policy, tracker=model.make_tracker() if model is not None else None,
                              starts=starts, first_id=first_id, **dict(common, episodes=len(starts)))
    return stats


def run_agent(kind: str, *, common: dict[str, Any], starts: FloatArray, model: Any = None,
              policy: Policy | None = None, runner: Any = None, shares: int = 1) -> EpisodeStats:
    """An agent on ``starts`` (``model``'s policy and state, or ``policy`` on the true pose, or random),
    here or in ``shares`` shares of the starts on ``runner`` (:mod:`ppsr_ros.partitions`); the outcome
    of each start is the same either way (its noise and random actions are functions of its index)."""
    n = len(starts)
    if runner is None or shares <= 1 or n < 2:
        return _agent_share(kind, model, policy, common, 0, starts)
    if policy is not None:
        policy = dataclasses.replace(policy, _cache={})  # what is sent: the arrays, not a built look-up
    edges = np.linspace(0, n, min(shares, n) + 1).astype(int)
    parts = runner.map(_agent_share, [kind] * (len(edges) - 1), [model] * (len(edges) - 1),
                       [policy] * (len(edges) - 1), [common] * (len(edges) - 1), edges[:-1].tolist(),
                       [starts[lo:hi] for lo, hi in zip(edges[:-1], edges[1:], strict=True)])
    return EpisodeStats(np.concatenate([p.steps for p in parts]), np.concatenate([p.success for p in parts]),
                        np.concatenate([p.reward for p in parts]))


def _oracles(models: Sequence[tuple[str, Any]]) -> list[tuple[str, int, int, Any, list[str]]]:
    """The oracles an evaluation of ``models`` plans, by protocol (``best`` before ``paper``), each as
    ``(protocol, traces, steps, settings, model names)``: one per budget and (``best``) per selection
    (:func:`ppsr_ros.protocols.oracle_settings`), so that each oracle is planned as its models were.

    Raises:
        PpsrError: naming a model whose budget is not its policy's own points, or a ``best`` model whose selection
            record is not one.
    """
    from ppsr_ros.errors import PpsrError
    from ppsr_ros.protocols import oracle_settings

    out: list[tuple[str, int, int, Any, list[str]]] = []
    for name, m in models:
        p = m.meta['policy']
        proto = p.get('protocol', 'paper')
        traces, steps, points = p.get('plan_traces'), p.get('plan_steps'), len(m.arrays['policy_backed_up'])
        if not all(isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in (traces, steps)) \
                or traces * steps != points:  # the oracle's budget is the policy's: the record must say it
            raise PpsrError(f'{name}: its policy record says {traces!r:.20} walks x {steps!r:.20} steps, not its '
                            f'{points} belief points')
        try:
            settings = oracle_settings(p) if proto == 'best' else None
        except ValueError as exc:
            raise PpsrError(f'{name}: {exc}') from None
        key = (proto, traces, steps, settings)
        same = [o for o in out if o[:4] == key]
        if same:
            same[0][4].append(name)
        else:
            out.append((*key, [name]))
    return sorted(out, key=lambda o: o[0])


def run_evaluation(models: Sequence[tuple[str, Any]], *, episodes: int, seed: int, max_steps: int,
                   layout: str | None = None, subsets: bool | Collection[str] = False,
                   optimum_starts: int | None = 500, keep_steps: bool = False,
                   report: Callable[[dict[str, Any]], None] | None = None, runner: Any = None,
                   shares: int = 1, noise: float | None = None) -> dict[str, Any]:
    """The closed-loop evaluation of some models (``(name, PsrModel)`` pairs) on the same starts.

    Rows: the exact optimum (on the first ``optimum_starts`` starts; every row's ``ratio_to_optimal`` is its mean
    steps on those starts over the optimum's); the random agent; the oracle -- the same planner on the true pose,
    with as many belief points as the models, one per planning protocol among the models (``paper``: the paper's
    settings; ``best``: its settings chosen on as many selection starts, over the same grids, as the models' own
    record says they were), one per budget and selection where the models of a protocol differ (then named ``oracle
    (true pose, best, as <models>)``); each model on the state its policy was planned on. ``keep_steps``: each row
    also holds its per-episode ``steps`` (for paired comparisons). ``runner``/``shares``: each agent's starts are
    split into ``shares`` tasks on a runner (a Dask cluster: ``ppsr evaluate --scheduler``), with the same per-start
    outcomes as in one process. With ``subsets``: every coordinate subset of each model is re-planned and run on
    selection episodes (seed + 1000, a tenth as many), and the best one is reported on these episodes as another
    row. ``subsets`` may name the models to do this for (default: all or none). ``noise``: the sensors' noise of
    every episode (the world's default when None). The goal is judged on the image as the robot sees it, so at a
    noise a start at the goal's edge can end a step sooner or later for any agent; the optimum is the noiseless one.

    Raises:
        PpsrError: for models of different worlds, without a policy, with an unconverged one, or with a ``best``
            selection record that is not one.
    """
    from ppsr_ros.errors import PpsrError
    from ppsr_ros.protocols import SELECT_SEED, cached_oracle, plan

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
    oracles = _oracles(models)  # a selection record that is not one is refused before any start is run
    common = dict(world=world, layout=layout, episodes=episodes, seed=seed, max_steps=max_steps, noise=noise)
    rows: list[dict[str, Any]] = []
    selections: dict[str, Any] = {}
    started = time.monotonic()
    opt_row, opt_steps = optimal_row(world, layout=layout, episodes=episodes, seed=seed, max_steps=max_steps,
                                     count=optimum_starts)
    if keep_steps:
        opt_row['steps'] = opt_steps.tolist()
    rows.append(opt_row)
    show(opt_row)
    n_opt = len(opt_steps)
    floor = max(float(opt_steps.mean()), 1e-9)

    def add(name: str, method: str, dims: list[int], stats: EpisodeStats, **extra: Any) -> None:
        row = {'name': name, 'method': method, 'dims': dims, **stats.summary(),
               'ratio_to_optimal': float(stats.steps[:n_opt].mean()) / floor, **extra}
        if keep_steps:
            row['steps'] = stats.steps.tolist()
        rows.append(row)
        show(row)

    starts = get_world(world).make_env(episodes, layout=layout, seed=seed).poses.copy()
    spread = dict(common=common, starts=starts, runner=runner, shares=shares)
    add('random', 'random', [], run_agent('random', **spread))
    for proto, n_plan, steps, settings, names in oracles:
        oracle, chosen = cached_oracle(world, layout=layout, protocol=proto, seed=seed, traces=n_plan, steps=steps,
                                       settings=settings)
        oracle.require_converged()
        alike = sum(o[0] == proto for o in oracles) > 1  # oracles of one protocol: named by their models
        label = f'oracle (true pose, {proto}' + (f', as {", ".join(names)})' if alike else ')')
        add(label, 'oracle', [], run_agent('oracle', policy=oracle, **spread),
            protocol=proto, belief_points=len(oracle.actions), neighbours=oracle.neighbours, gamma=oracle.gamma,
            explore=oracle.explore, revisit=oracle.revisit, revisit_radius=oracle.revisit_radius,
            rewards=chosen['rewards'], **({'select_episodes': settings.select_episodes} if settings else {}))
    with_subsets = {n for n, _ in models} if subsets is True else set() if subsets is False else set(subsets)
    for name, m in models:
        method, d = m.meta['method'], int(m.meta['dim'])
        p = m.meta['policy']
        proto, state = p.get('protocol', 'paper'), m.state_kind
        stats = run_agent('belief', model=m, **spread)
        add(f'{method} d={d} {proto} ({name})', method, list(range(d)), stats, model=name, protocol=proto, state=state,
            rewards=p.get('rewards', 'paper'), neighbours=p['neighbours'], gamma=p['gamma'],
            explore=p.get('explore', 0.0), revisit=p.get('revisit', 'same'),
            revisit_radius=p.get('revisit_radius', 0.0))
        if name not in with_subsets:
            continue
        select = dict(common, seed=seed + SELECT_SEED, episodes=max(episodes // 10, 200))
        best: tuple[float, list[int]] | None = None
        tried = []
        opts = {'neighbours': p['neighbours'], 'gamma': p['gamma']}
        for r in range(1, d + 1):
            for combo in itertools.combinations(range(d), r):
                pol = _acting_as(plan(m.experience(), world, dims=combo, **opts), p)
                s, _ = evaluate_agent('belief', policy=pol, tracker=m.make_tracker(), dims=combo, **select)
                tried.append({'dims': list(combo), **s.summary()})
                if best is None or tried[-1]['mean_steps'] < best[0]:
                    best = (tried[-1]['mean_steps'], list(combo))
        selections[name] = {'seed': seed + SELECT_SEED, 'episodes': select['episodes'], 'subsets': tried}
        assert best is not None
        pol = _acting_as(plan(m.experience(), world, dims=best[1], **opts), p)
        s, _ = evaluate_agent('belief', policy=pol, tracker=m.make_tracker(), dims=best[1], starts=starts,
                              **common)
        add(f'{method} best subset {[i + 1 for i in best[1]]} {proto} ({name})', method, best[1], s, model=name,
            protocol=proto, state=state,
            selected_on={'seed': seed + SELECT_SEED, 'episodes': select['episodes'], 'mean_steps': best[0]})
    return {'world': world, 'layout': layout, 'episodes': episodes, 'max_steps': max_steps, 'seed': seed,
            'noise': noise, 'optimum_starts': n_opt, 'agents': rows, 'subset_selection': selections,
            'seconds': time.monotonic() - started}


def _acting_as(policy: Policy, meta: dict[str, Any]) -> Policy:
    """``policy`` acting as the stored policy ``meta`` acts: its exploration and revisit rule."""
    return policy.with_explore(meta.get('explore', 0.0), meta.get('revisit', 'same'), meta.get('revisit_radius', 0.0))
