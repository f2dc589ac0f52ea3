"""Planning protocols: how a model's belief points are made and its planner set up (no rclpy).

``paper``
    The paper's planner as specified (V-A): 5000 training traces filtered for 3 steps from the
    average initial state with the recursive filter (Eq. 15), the paper's rewards, k = 10, gamma = 0.95.
    The reproduction.
``best``
    This project's planner. Belief points from random walks that start uniformly over the world,
    their states tracked as at run time, about 10^5 transitions (``traces x steps``). The state kind
    (:data:`ppsr_ros.states.STATE_KINDS`), the reward scheme (:data:`ppsr_ros.worlds.REWARD_SCHEMES`),
    k and gamma are chosen on *selection* starts -- a start stream of its own (seed ``SELECT_SEED +
    seed``), never the starts an evaluation reports -- for each state kind, first its rewards at k = 4,
    gamma = 0.9 on a screening share of the points (the first ``screen`` of the walks), then k in
    {4, 10} x gamma in {0.9, 0.95} on all of them; the state kind whose grid did best; then the
    exploration probability in {0, 0.05, 0.1, 0.2} (a uniformly random allowed action instead of
    the greedy one, :mod:`ppsr_ros.planning`) crossed with the revisit rule (``same``, or ``next``: at a
    state the episode has been in, the best allowed action not yet taken there) and, for ``next``, its
    radius in {0, 0.05, 0.1, 0.2} (how near a visited state counts as this one, in the look-up's scaled
    units; 0: bit for bit); the first of equal figures, ``same``, is kept. ``state_search='screen'`` (the default until
    2026-12-20) chooses the state kind with its rewards on the screen and searches the winner's grid
    alone (about two thirds of the time), but at k = 4 the screen can prefer a state that loses once
    k grows (``results/evaluation/state_search/``).
    A grid whose best value is its last grows past it (k doubles up to 40, 1 - gamma halves while
    gamma stays <= 0.99, the exploration steps on by its last step up to 0.5, the radius doubles up to
    0.8) until the best is
    inside it or the cap is reached: a search that stops at its own edge has not found the best. A
    grid of one value is a fixed setting and never grows (the revisit rules never do). The oracle gets the same
    budget and the same selection (rewards on the screening share, then k and gamma, then exploration and the
    revisit rule) on the true pose.
    ``BestSettings.noise`` (``ppsr train --plan-noise``) simulates the walks and the selection episodes at
    a sensor noise other than the world's default: a plan for the camera the robot has (README, *Results*:
    a plan for the camera's noise). The oracle, which sees the true pose, is planned at the default.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ppsr_ros.evaluation import evaluate_agent, simulate_traces
from ppsr_ros.learning import BeliefFilter, label_vectors
from ppsr_ros.partitions import TraceSource, sample_traces
from ppsr_ros.planning import REVISITS, Policy, Transitions, check_radius, finite_nonnegative, value_iteration
from ppsr_ros.states import STATE_KINDS, StateTracker
from ppsr_ros.traces import Traces
from ppsr_ros.worlds import REWARD_SCHEMES, get_world

__all__ = ['PROTOCOLS', 'RECORD_BEFORE', 'SELECT_SEED', 'STATE_SEARCHES', 'BestSettings', 'belief_experience',
           'cached_oracle', 'check_noise', 'oracle_experience', 'oracle_settings', 'plan', 'plan_best', 'plan_oracle',
           'plan_paper', 'simulated_experience', 'tracked_experience']

PROTOCOLS = ('paper', 'best')
#: how ``best`` chooses the state kind: on the screen (k = 4), or after each state's k x gamma grid
STATE_SEARCHES = ('screen', 'each')
#: selection starts come from seed ``SELECT_SEED + seed``; the simulated belief points from ``POINTS_SEED + seed``
SELECT_SEED = 1000
POINTS_SEED = 500_000
Report = Callable[[str], None]
FloatArray = NDArray[np.float64]


# -- belief points -----------------------------------------------------------------------------------
def _rewards_along(traces: Traces, steps: int, rewards) -> tuple[FloatArray, NDArray[np.bool_]]:  # noqa: ANN001
    """Rewards and goal flags of steps ``1..steps`` of every trace, step after step (the order of the experience)."""
    out = [rewards(traces.observations[:, t], traces.states[:, t], traces.collided[:, t]) for t in range(1, steps + 1)]
    return np.concatenate([r for r, _ in out]), np.concatenate([g for _, g in out])


def _experience_from(states_fn, traces: Traces, steps: int, rewards) -> Transitions:  # noqa: ANN001
    steps = min(steps, traces.actions.shape[1])
    xs = [states_fn(None, 0)]
    for t in range(steps):
        xs.append(states_fn(xs[-1], t + 1))
    r, goal = _rewards_along(traces, steps, rewards)
    return Transitions(np.concatenate(xs[:-1]), traces.actions[:, :steps].T.reshape(-1).astype(np.int64), r,
                       np.concatenate(xs[1:]), goal)


def tracked_experience(tracker: StateTracker, traces: Traces, *, steps: int, rewards) -> Transitions:  # noqa: ANN001
    """Track each trace's state from its first observation for ``steps`` steps; every (x, a, r, x')."""

    def states(prev: FloatArray | None, t: int) -> FloatArray:
        if prev is None:
            tracker.start(traces.observations[:, 0])
        else:
            tracker.step(traces.actions[:, t - 1], traces.observations[:, t])
        return tracker.states()

    return _experience_from(states, traces, steps, rewards)


def belief_experience(filt: BeliefFilter, traces: Traces, *, steps: int, rewards) -> Transitions:  # noqa: ANN001
    """The paper's belief points: each trace filtered (Eq. 15) from the average initial state for ``steps`` steps."""
    return tracked_experience(StateTracker(filt, 'recursive', k=1), traces, steps=steps, rewards=rewards)


def oracle_experience(traces: Traces, *, steps: int, rewards, metric: str) -> Transitions:  # noqa: ANN001
    """The same experience with the true pose (as label vectors) in place of the belief."""
    return _experience_from(lambda prev, t: label_vectors(traces.states[:, t], metric), traces, steps, rewards)


def simulated_experience(tracker: StateTracker | None, world: str, *, layout: str, traces: int, steps: int,
                         seed: int, schemes: Sequence[str] = ('paper',), noise: float | None = None
                         ) -> dict[str, Transitions]:
    """Belief points where the agent will be: ``traces`` random walks of ``steps`` actions from starts
    uniform over the world (the room's recorded walks hug the walls), seen with sensor noise ``noise``
    (the world's default when None), their states tracked as at run time (``tracker``; the true pose
    as label vectors when None), with the rewards of each scheme."""
    w = get_world(world)
    sim = simulate_traces(world, traces, steps, layout=layout, seed=seed, noise=noise)
    first = w.rewards(layout, schemes[0])
    if tracker is None:
        base = oracle_experience(sim, steps=steps, rewards=first, metric=w.label_metric)
    else:
        base = tracked_experience(tracker, sim, steps=steps, rewards=first)
    out = {schemes[0]: base}
    for scheme in schemes[1:]:
        r, goal = _rewards_along(sim, steps, w.rewards(layout, scheme))
        out[scheme] = Transitions(base.states, base.actions, r, base.next_states, goal)
    return out


def plan(experience: Transitions, world: str, *, dims: Sequence[int] | None = None, **options: float) -> Policy:
    """Value iteration on the experience, optionally on a subset of its coordinates."""
    if dims is not None:
        d = list(dims)
        experience = Transitions(experience.states[:, d], experience.actions, experience.rewards,
                                 experience.next_states[:, d], experience.terminal)
    w = get_world(world)
    return value_iteration(experience, n_actions=w.n_actions, allowed=w.allowed, **options)  # type: ignore[arg-type]




@dataclass
class BestSettings:
    """The budget and the selection of the ``best`` protocol."""

    traces: int = 60_000
    steps: int = 5
    select_episodes: int = 500
    screen: float = 0.2
    state_search: str = 'each'  # 'each': the state chosen after each state's k x gamma grid; 'screen': on the screen
    max_steps: int | None = None  # the selection episodes' step cap; None: the world's (room 100, pen 30)
    states: tuple[str, ...] = STATE_KINDS
    rewards: tuple[str, ...] = REWARD_SCHEMES
    neighbours: tuple[int, ...] = (4, 10)
    gammas: tuple[float, ...] = (0.9, 0.95)
    explores: tuple[float, ...] = (0.0, 0.05, 0.1, 0.2)
    revisits: tuple[str, ...] = REVISITS  # chosen with explore: at a revisited state, as anywhere or the next action
    #: with ``next``: how near (in the look-up's scaled units) a visited state counts as this one; 0 = bit for bit
    revisit_radii: tuple[float, ...] = (0.0, 0.05, 0.1, 0.2)
    grow: bool = True  # a grid (two values or more) whose best is its last grows past it, up to the caps below
    max_neighbours: int = 40
    max_gamma: float = 0.99
    max_explore: float = 0.5
    max_revisit_radius: float = 0.8
    #: the sensor noise the plan is made for: of its walks (the belief points) and its selection episodes;
    #: None: the world's default (the room's 0, the pen's 0.02), as ``ppsr evaluate`` runs by default
    noise: float | None = None

    def grown(self, axis: str, values: Sequence[float]) -> float | None:
        """The value after ``values`` on ``axis`` (``neighbours``, ``gamma``, ``explore`` or ``revisit_radius``),
        or None at the cap."""
        last = values[-1]
        if axis == 'neighbours':
            nxt: float = int(last) * 2
            return nxt if nxt <= self.max_neighbours else None
        if axis == 'gamma':
            nxt = round(1.0 - (1.0 - last) / 2.0, 10)
            return nxt if nxt <= self.max_gamma + 1e-12 else None
        if axis == 'explore':
            nxt = round(last + (last - values[-2]), 10)
            return nxt if nxt <= self.max_explore + 1e-12 else None
        if axis == 'revisit_radius':
            nxt = round(last * 2.0, 10)
            return nxt if 0.0 < nxt <= self.max_revisit_radius + 1e-12 else None
        raise ValueError(f'no grid {axis!r}')

    def record(self) -> dict[str, Any]:
        """The selection's settings as JSON (kept in a planned model's record; :meth:`from_record` reads it)."""
        return {'neighbours': list(self.neighbours), 'gammas': list(self.gammas), 'explores': list(self.explores),
                'grow': self.grow, 'max_neighbours': self.max_neighbours, 'max_gamma': self.max_gamma,
                'max_explore': self.max_explore, 'state_search': self.state_search, 'revisits': list(self.revisits),
                'revisit_radii': list(self.revisit_radii), 'max_revisit_radius': self.max_revisit_radius,
                'noise': self.noise, 'rewards': list(self.rewards)}

    @classmethod
    def from_record(cls, policy: Mapping[str, Any], selection: Mapping[str, Any] | None = None) -> BestSettings:
        """The settings a ``best`` policy was selected with, read from its record (a model's ``meta['policy']``;
        a cell keeps its ``selection`` apart): the budget, the selection starts and screen, the grids with their
        growth and caps. A setting the record predates is what ran before it existed (:data:`RECORD_BEFORE`); one
        it never holds (the state kinds, the selection's step cap), or a record without a selection, the default's.

        Raises:
            ValueError: naming the first setting that is not one (a record from elsewhere is input).
        """
        sel = policy.get('selection', {}) if selection is None else selection
        if not isinstance(sel, Mapping) or not isinstance(sel.get('settings', {}), Mapping):
            raise ValueError('its selection record is not a JSON object of settings')
        got = {**RECORD_BEFORE, **sel.get('settings', {})}

        def each(name: str, check: Callable[[str, object], Any]) -> tuple[Any, ...]:
            values = got.get(name, getattr(cls, name))
            if not isinstance(values, list | tuple) or not values:
                raise ValueError(f'selection {name} {values!r:.40}: not a non-empty list')
            return tuple(check(name, v) for v in values)

        def count(name: str, v: object) -> int:
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f'selection {name} {v!r:.40}: not a whole number >= 1')
            return v

        def share(name: str, v: object, low: float = 0.0, high: float = 1.0) -> float:
            if isinstance(v, bool) or not isinstance(v, int | float) or not low <= v <= high:
                raise ValueError(f'selection {name} {v!r:.40}: not a number in [{low:g}, {high:g}]')
            return float(v)

        def gamma(name: str, v: object) -> float:
            if share(name, v) in (0.0, 1.0):
                raise ValueError(f'selection {name} {v!r}: not a discount in (0, 1)')
            return float(v)  # type: ignore[arg-type]

        def one_of(options: Sequence[str]) -> Callable[[str, object], str]:
            def check(name: str, v: object) -> str:
                if v not in options:
                    raise ValueError(f'selection {name} {v!r:.40}: expected one of {", ".join(options)}')
                return str(v)
            return check

        def radius(name: str, v: object) -> float:
            try:  # a string is not a number here (finite_nonnegative would read it)
                return finite_nonnegative(v if isinstance(v, int | float) else None, 'revisit radius')
            except ValueError:
                raise ValueError(f'selection {name} {v!r:.40}: not a finite number >= 0') from None

        if not isinstance(got.get('grow', True), bool):
            raise ValueError(f'selection grow {got["grow"]!r:.40}: not true or false')
        screen = share('screen', sel.get('screen', cls.screen))
        if screen == 0.0:
            raise ValueError('selection screen 0: not a share in (0, 1]')
        cfg = cls(traces=count('plan_traces', policy.get('plan_traces')),
                  steps=count('plan_steps', policy.get('plan_steps')),
                  select_episodes=count('episodes', sel.get('episodes', cls.select_episodes)), screen=screen,
                  state_search=one_of(STATE_SEARCHES)('state_search', got['state_search']),
                  rewards=each('rewards', one_of(REWARD_SCHEMES)), neighbours=each('neighbours', count),
                  gammas=each('gammas', gamma), explores=each('explores', share),
                  revisits=each('revisits', one_of(REVISITS)), revisit_radii=each('revisit_radii', radius),
                  grow=got.get('grow', True),
                  max_neighbours=count('max_neighbours', got.get('max_neighbours', cls.max_neighbours)),
                  max_gamma=gamma('max_gamma', got.get('max_gamma', cls.max_gamma)),
                  max_explore=share('max_explore', got.get('max_explore', cls.max_explore)),
                  max_revisit_radius=radius('max_revisit_radius', got['max_revisit_radius']))
        try:
            return replace(cfg, noise=check_noise(got['noise']))
        except ValueError as exc:
            raise ValueError(f'selection {exc}') from None


#: what a ``best`` selection record made before a setting was recorded ran with: no ``state_search``, on the
#: screen; no ``revisits``, without memory; no radii, the exact rule alone; no noise, the world's default; no
#: ``rewards``, every scheme (:meth:`BestSettings.from_record`, ``scripts/reproduce_paper.py``'s kept cells)
RECORD_BEFORE: dict[str, Any] = {'state_search': 'screen', 'revisits': ['same'], 'revisit_radii': [0.0],
                                 'max_revisit_radius': BestSettings.max_revisit_radius, 'noise': None,
                                 'rewards': list(REWARD_SCHEMES)}


def oracle_settings(policy: Mapping[str, Any], selection: Mapping[str, Any] | None = None) -> BestSettings:
    """The settings the ``best`` oracle beside a ``best`` policy is planned with: the policy's own
    (:meth:`BestSettings.from_record`) as far as the oracle's plan reads them -- not the state kinds, their search or
    the sensor noise, which the true pose has no use for (so policies that differ only there share one oracle).

    Raises:
        ValueError: for a record that is not one.
    """
    return replace(BestSettings.from_record(policy, selection), states=STATE_KINDS,
                   state_search=BestSettings.state_search, noise=None)


def plan_paper(model: Any, traces: Traces | TraceSource, *, seed: int, plan_traces: int = 5000, plan_steps: int = 3,
               neighbours: int = 10, gamma: float = 0.95) -> tuple[Transitions, Policy, dict[str, Any]]:
    """The paper's planner on ``plan_traces`` of the training traces (see the module docstring)."""
    world = model.meta['world']
    layout = model.meta.get('layout') or 'paper'
    sample = sample_traces(traces, plan_traces, seed + 1)
    n_plan = len(sample)
    filt = model.make_filter()
    experience = belief_experience(filt, sample, steps=plan_steps, rewards=get_world(world).rewards(layout, 'paper'))
    policy = plan(experience, world, neighbours=neighbours, gamma=gamma)
    info = {'protocol': 'paper', 'state': 'recursive', 'rewards': 'paper', 'points': 'training traces',
            'plan_traces': n_plan, 'plan_steps': plan_steps, 'filter_resets': filt.resets}
    return experience, policy, info


def _first_walks(experience: Transitions, walks: int, keep: int) -> Transitions:
    """The transitions of the first ``keep`` of ``walks`` walks (the experience is step after step)."""
    rows = np.flatnonzero(np.arange(len(experience)) % walks < keep)
    return Transitions(experience.states[rows], experience.actions[rows], experience.rewards[rows],
                       experience.next_states[rows], experience.terminal[rows])


def _screen(points: dict[str, Transitions], walks: int, share: float) -> dict[str, Transitions]:
    keep = max(1, int(round(share * walks)))
    return {name: _first_walks(exp, walks, keep) for name, exp in points.items()}


def _staged(points: Callable[[dict[str, Any], bool], Transitions], groups: list[list[dict[str, Any]]],
            cfg: BestSettings, run: Callable[[Transitions, dict[str, Any]], float], report: Report
            ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """For each group of candidates: screen them on the screening share, then k x gamma around the group's
    winner on all the points; the group whose k x gamma best has the fewest steps wins (the first of
    equals); then the winner's exploration probability crossed with the revisit rules and, for ``next``,
    the revisit radii (no new plan: they change only how the policy acts). The first two stages act with
    the first of ``cfg.explores``, ``cfg.revisits`` and ``cfg.revisit_radii``; a candidate met twice is run once."""
    memo: dict[tuple[bool, tuple[tuple[str, Any], ...]], float] = {}

    def measured(c: dict[str, Any], screen: bool) -> float:
        c = dict(c, explore=c.get('explore', cfg.explores[0]), revisit=c.get('revisit', cfg.revisits[0]),
                 revisit_radius=c.get('revisit_radius', cfg.revisit_radii[0]))
        key = (screen, tuple(sorted(c.items())))
        if key not in memo:
            memo[key] = run(points(c, screen), c)
        return memo[key]

    tried: list[dict[str, Any]] = []
    chosen: dict[str, Any] | None = None
    value = np.inf
    for group in groups:
        screened, tried1 = _select(group, lambda c: measured(c, True), report)
        for t in tried1:
            t['points'] = 'screen'
        gridded, tried2 = _grid(screened, {'neighbours': cfg.neighbours, 'gamma': cfg.gammas},
                                lambda c: measured(c, False), cfg, report)
        tried += tried1 + tried2
        best = min(t['mean_steps'] for t in tried2)
        if chosen is None or best < value:
            chosen, value = gridded, best
    assert chosen is not None, 'no candidates'
    chosen, tried3 = last_stage(chosen, lambda c: measured(c, False), cfg, report)
    return chosen, tried + tried3


def last_stage(base: dict[str, Any], run: Callable[[dict[str, Any]], float], cfg: BestSettings, report: Report
               ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The protocol's last stage on top of ``base`` (a plan's settings): the revisit rules x their radii x the
    exploration probabilities (:func:`_grid`, growing as it grows). No new plan: they change only how the
    policy acts. A radius matters only to the memory: ``same`` is measured at the first radius alone."""
    return _grid(base, {'revisit': cfg.revisits, 'revisit_radius': cfg.revisit_radii, 'explore': cfg.explores}, run,
                 cfg, report, skip=lambda c: c['revisit'] == 'same' and c['revisit_radius'] != cfg.revisit_radii[0])


def _select(candidates: list[dict[str, Any]], run: Callable[[dict[str, Any]], float], report: Report
            ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    tried = []
    for c in candidates:
        mean = run(c)
        tried.append({**c, 'mean_steps': mean})
        report(f'select {c}: {mean:.1f} steps')
    return _best(tried), tried


def _best(tried: list[dict[str, Any]]) -> dict[str, Any]:
    """The candidate of fewest mean steps (the first of equals), without its figure."""
    best = min(tried, key=lambda r: r['mean_steps'])
    return {k: v for k, v in best.items() if k != 'mean_steps'}


#: the axes of a grid that grow past their last value (:meth:`BestSettings.grown`); the others are fixed choices
_GROWING = ('neighbours', 'gamma', 'explore', 'revisit_radius')


def _grid(base: dict[str, Any], axes: dict[str, Sequence[Any]], run: Callable[[dict[str, Any]], float],
          cfg: BestSettings, report: Report, skip: Callable[[dict[str, Any]], bool] = lambda c: False
          ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Every combination of the axes' values on top of ``base`` (in grid order) but those ``skip`` names
    (the same as another); then, while the best sits on the last value of an axis of two values or more
    and ``cfg`` lets that axis grow, the combinations of the grown grid not yet measured
    (:meth:`BestSettings.grown`)."""
    grids = {name: list(values) for name, values in axes.items()}
    tried: list[dict[str, Any]] = []
    seen: set[tuple[float, ...]] = set()
    while True:
        for combo in itertools.product(*grids.values()):
            if combo not in seen:
                seen.add(combo)
                c = dict(base, **dict(zip(grids, combo, strict=True)))
                if skip(c):
                    continue
                tried.append({**c, 'mean_steps': run(c)})
                report(f'select {c}: {tried[-1]["mean_steps"]:.1f} steps')
        best = _best(tried)
        grew = False
        for name, values in grids.items():
            grows = name in _GROWING and cfg.grow and len(values) > 1 and best[name] == values[-1]
            nxt = cfg.grown(name, values) if grows else None
            if nxt is not None:
                values.append(nxt)
                grew = True
        if not grew:
            return best, tried


def _planned(planned: dict[tuple[int, int, float], Policy], experience: Transitions, world: str,
             c: dict[str, Any]) -> Policy:
    """The policy of candidate ``c`` (planned once per experience, k and gamma), acting with its ``explore``
    (a copy: the plan kept in ``planned`` is never changed)."""
    key = (id(experience), c['neighbours'], c['gamma'])
    if key not in planned:
        planned[key] = plan(experience, world, neighbours=c['neighbours'], gamma=c['gamma'])
    return planned[key].with_explore(c.get('explore', 0.0), c.get('revisit', 'same'), c.get('revisit_radius', 0.0))


def _check_revisits(cfg: BestSettings) -> None:
    """Refuse unknown revisit rules and bad radii before any point is made (the last stage would meet them
    minutes later)."""
    unknown = [r for r in cfg.revisits if r not in REVISITS]
    if unknown or not cfg.revisits:
        raise ValueError(f'revisits {list(cfg.revisits)!r}: expected some of {", ".join(REVISITS)}')
    if not cfg.revisit_radii:
        raise ValueError('revisit_radii is empty: give at least one radius (0: the exact rule)')
    for r in cfg.revisit_radii:
        check_radius(r)


def check_noise(noise: object) -> float | None:
    """A plan's sensor noise: None (the world's default), or a finite number >= 0.

    Raises:
        ValueError: saying what it was.
    """
    return None if noise is None else finite_nonnegative(noise, 'sensor noise')


def plan_best(model: Any, *, seed: int, settings: BestSettings | None = None, report: Report | None = None
              ) -> tuple[Transitions, Policy, dict[str, Any]]:
    """This project's planner for a model (module docstring); returns the experience, the policy, the record."""
    cfg = settings or BestSettings()
    if cfg.state_search not in STATE_SEARCHES:
        raise ValueError(f'state_search {cfg.state_search!r}: expected one of {", ".join(STATE_SEARCHES)}')
    _check_revisits(cfg)
    check_noise(cfg.noise)
    show = report or (lambda line: None)
    world = model.meta['world']
    layout = model.meta.get('layout') or 'paper'
    points: dict[str, dict[str, Transitions]] = {}
    for kind in cfg.states:
        try:
            tracker = StateTracker.from_model(model, kind)
        except ValueError as exc:
            show(f'state {kind} skipped: {exc}')
            continue
        points[kind] = simulated_experience(tracker, world, layout=layout, traces=cfg.traces, steps=cfg.steps,
                                            seed=POINTS_SEED + seed, schemes=cfg.rewards, noise=cfg.noise)
    screened = {kind: _screen(p, cfg.traces, cfg.screen) for kind, p in points.items()}
    select = dict(world=world, layout=layout, episodes=cfg.select_episodes, seed=SELECT_SEED + seed,
                  max_steps=cfg.max_steps or get_world(world).max_steps, noise=cfg.noise)

    planned: dict[tuple[int, int, float], Policy] = {}

    def run(experience: Transitions, c: dict[str, Any]) -> float:
        policy = _planned(planned, experience, world, c)
        if not policy.converged:
            return float('inf')
        stats, _ = evaluate_agent('belief', policy=policy, tracker=StateTracker.from_model(model, c['state']), **select)
        return float(stats.steps.mean())

    first = [{'state': s, 'rewards': r, 'neighbours': cfg.neighbours[0], 'gamma': cfg.gammas[0]}
             for s, r in itertools.product(points, cfg.rewards)]
    groups = [first] if cfg.state_search == 'screen' else [[c for c in first if c['state'] == s] for s in points]
    chosen, tried = _staged(lambda c, screen: (screened if screen else points)[c['state']][c['rewards']],
                            groups, cfg, run, show)
    experience = points[chosen['state']][chosen['rewards']]
    policy = _planned(planned, experience, world, chosen)
    info = {'protocol': 'best', 'state': chosen['state'], 'rewards': chosen['rewards'],
            'points': 'simulated walks from uniform starts', 'plan_traces': cfg.traces, 'plan_steps': cfg.steps,
            'selection': {'seed': SELECT_SEED + seed, 'episodes': cfg.select_episodes, 'screen': cfg.screen,
                          'settings': cfg.record(), 'tried': tried}}
    return experience, policy, info


def plan_oracle(world: str, *, layout: str, protocol: str, seed: int, traces: int, steps: int,
                settings: BestSettings | None = None, report: Report | None = None) -> tuple[Policy, dict[str, Any]]:
    """The planner on the true pose with the same budget: the paper's settings, or k and gamma chosen
    on selection starts (``best``)."""
    if protocol == 'paper':
        experience = simulated_experience(None, world, layout=layout, traces=traces, steps=steps,
                                          seed=seed + 1)['paper']
        return plan(experience, world), {'neighbours': 10, 'gamma': 0.95, 'rewards': 'paper'}
    cfg = settings or BestSettings()
    _check_revisits(cfg)
    points = simulated_experience(None, world, layout=layout, traces=traces, steps=steps, seed=POINTS_SEED + seed + 1,
                                  schemes=cfg.rewards)
    screened = _screen(points, traces, cfg.screen)
    select = dict(world=world, layout=layout, episodes=cfg.select_episodes, seed=SELECT_SEED + seed,
                  max_steps=cfg.max_steps or get_world(world).max_steps)

    planned: dict[tuple[int, int, float], Policy] = {}

    def run(experience: Transitions, c: dict[str, Any]) -> float:
        policy = _planned(planned, experience, world, c)
        return float(evaluate_agent('oracle', policy=policy, **select)[0].steps.mean()) if policy.converged else np.inf

    first = [{'rewards': r, 'neighbours': cfg.neighbours[0], 'gamma': cfg.gammas[0]} for r in cfg.rewards]
    chosen, tried = _staged(lambda c, screen: (screened if screen else points)[c['rewards']], [first], cfg, run,
                            report or (lambda line: None))
    policy = _planned(planned, points[chosen['rewards']], world, chosen)
    return policy, {**chosen, 'selection': tried}


#: the code an oracle's plan depends on: a change to any of these files makes every cached oracle stale
_ORACLE_CODE = ('ppsr_ros/protocols.py', 'ppsr_ros/planning.py', 'ppsr_ros/evaluation.py', 'ppsr_ros/worlds.py',
                'ppsr_ros/learning.py', 'ppsr_ros/_kernels.py', 'ppsr_ros/states.py', 'sim_nodes/room.py',
                'sim_nodes/pen.py', 'sim_nodes/streams.py')
_POLICY_ARRAYS = ('points', 'actions', 'backed_up', 'scale', 'allowed')
_POLICY_SCALARS = ('n_actions', 'neighbours', 'gamma', 'tolerance', 'iterations', 'converged', 'residual', 'explore',
                   'revisit', 'revisit_radius')


def cached_oracle(world: str, *, layout: str, protocol: str, seed: int, traces: int, steps: int,
                  settings: BestSettings | None = None, cache: bool = True) -> tuple[Policy, dict[str, Any]]:
    """:func:`plan_oracle`, kept per setting in ``cache_dir('oracle')`` (the ``best`` oracle's selection takes minutes).

    The file is named by a digest of the arguments, the settings and the source of every module the plan
    depends on (:data:`_ORACLE_CODE`), so any change of code or setting plans again. It holds plain arrays
    and JSON (``allow_pickle=False``); a file that cannot be read, or holds the wrong arrays, is planned
    again and rewritten. A cache that cannot be written only costs time.
    """
    import hashlib
    import json
    import os
    from pathlib import Path

    from ppsr_ros.errors import DAMAGED_NPZ
    from ppsr_ros.optimal import cache_dir

    cfg = settings or BestSettings()
    root = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256(repr((world, layout, protocol, seed, traces, steps, cfg if protocol == 'best' else None)
                                 ).encode())
    try:
        for name in _ORACLE_CODE:
            digest.update((root / name).read_bytes())
    except OSError:  # an install without the sources side by side: no cache rather than a stale one
        cache = False
    path = cache_dir('oracle') / f'{world}-{layout}-{protocol}-{digest.hexdigest()[:24]}.npz'
    if cache:
        try:
            with np.load(path, allow_pickle=False) as held:
                meta = json.loads(str(held['meta']))
                policy = _kept_policy({k: held[k] for k in _POLICY_ARRAYS}, meta['policy'])
                return policy, dict(meta['chosen'])
        except (*DAMAGED_NPZ, TypeError):  # a damaged cache: planned again
            pass
    policy, chosen = plan_oracle(world, layout=layout, protocol=protocol, seed=seed, traces=traces, steps=steps,
                                 settings=settings)
    if cache:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            meta = {'policy': {k: getattr(policy, k) for k in _POLICY_SCALARS}, 'chosen': chosen}  # cast on load
            tmp = path.with_suffix(f'.{os.getpid()}.tmp.npz')
            np.savez(tmp, meta=np.array(json.dumps(meta, default=float)),
                     **{k: getattr(policy, k) for k in _POLICY_ARRAYS})
            tmp.replace(path)
        except (OSError, TypeError, ValueError):
            pass
    return policy, chosen


def _kept_policy(arrays: dict[str, NDArray], scalars: dict[str, Any]) -> Policy:
    """A cached oracle's policy, its arrays checked against each other (ValueError when they do not fit)."""
    points, actions, backed_up, scale, allowed = (arrays[k] for k in _POLICY_ARRAYS)
    n_actions = int(scalars['n_actions'])
    if not (points.ndim == 2 and points.dtype == np.float64 and actions.shape == backed_up.shape == (len(points),)
            and scale.shape == (points.shape[1],) and allowed.ndim == 1 and actions.dtype.kind == 'i'
            and allowed.dtype.kind == 'i' and len(allowed) and allowed.min() >= 0 and allowed.max() < n_actions
            and (len(actions) == 0 or (actions.min() >= 0 and actions.max() < n_actions))
            and np.isfinite(points).all() and np.isfinite(backed_up).all() and np.isfinite(scale).all()):
        raise ValueError('a cached oracle whose arrays do not fit together')
    return Policy(points=points, actions=actions, backed_up=backed_up, scale=scale, allowed=allowed,
                  n_actions=n_actions, neighbours=int(scalars['neighbours']), gamma=float(scalars['gamma']),
                  tolerance=float(scalars['tolerance']), iterations=int(scalars['iterations']),
                  converged=bool(scalars['converged']), residual=float(scalars['residual']),
                  explore=float(scalars['explore']), revisit=REVISITS[REVISITS.index(scalars.get('revisit', 'same'))],
                  revisit_radius=check_radius(scalars.get('revisit_radius', 0.0)))
