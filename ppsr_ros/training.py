"""One training pipeline: traces in, a model with its policy out (no rclpy).

``ppsr train``, ``scripts/reproduce_paper.py`` and the benchmarks call :func:`train_model`; bags are
turned into traces by :func:`ppsr_ros.traces.load_episodes` and :func:`ppsr_ros.traces.make_traces`
first.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

from ppsr_ros.learning import PriorPSR, SpectralPSR
from ppsr_ros.model import PsrModel
from ppsr_ros.partitions import TraceSource, sample_traces
from ppsr_ros.pose import DECODER_TRACES, decoder_pairs
from ppsr_ros.protocols import BestSettings, plan_best, plan_paper
from ppsr_ros.traces import Traces, subsample
from ppsr_ros.worlds import get_world

__all__ = ['history_components_for', 'plan_model', 'subsample', 'train_model']


def history_components_for(world: str, requested: int | None = None) -> int:
    """The history projection a model of ``world`` is learned with: ``requested``, or the world's default when None
    (room 56, pen 0: none; :mod:`ppsr_ros.worlds`)."""
    return int(get_world(world).defaults.get('history_components', 0) if requested is None else requested)


def train_model(traces: Traces | TraceSource, *, world: str, method: str, dim: int, seed: int = 0,
                layout: str | None = None, k: int = 3, n_basis: int | None = None,
                n_obs_centres: int | None = None, history_components: int | None = None, m: int = 20,
                iters: int = 300, weights: Sequence[float] = (1.0, 1.0, 1.0), protocol: str | None = 'best',
                plan_traces: int | None = None, plan_steps: int | None = None,
                best: BestSettings | None = None, neighbours: int = 10, gamma: float = 0.95,
                sources: list[dict[str, Any]] | None = None, training: dict[str, Any] | None = None,
                progress: Callable[[str, float], None] | None = None,
                report: Callable[[str], None] | None = None) -> PsrModel:
    """Learn a spectral TPSR (``method='spectral'``) or a P-PSR (``'ppsr'``) and plan its policy.

    ``traces``: in memory, or a source of them (:class:`ppsr_ros.partitions.BagPartitions`: bags on workers).
    ``protocol``: ``'paper'`` or ``'best'`` (:mod:`ppsr_ros.protocols`), or None for no policy.
    ``plan_traces``/``plan_steps`` default to the protocol's (5000 x 3 paper; 60000 x 5 best);
    ``neighbours``/``gamma`` are the paper protocol's; ``best`` sets the best protocol's search.
    ``history_components``: project the history observations first (:class:`ppsr_ros.features.KernelFeatures`);
    None: the world's default (room 56, pen 0: none), 0: no projection.

    Raises:
        ValueError: on traces the estimator cannot learn from, or bad settings.
    """
    started = time.monotonic()
    w = get_world(world)
    sizes = {'n_basis': n_basis or w.defaults['n_basis'], 'n_obs_centres': n_obs_centres or w.defaults['n_obs_centres']}
    common = dict(dim=dim, k=k, random_state=seed, n_actions=w.n_actions,
                  history_components=history_components_for(world, history_components), **sizes)
    if method == 'spectral':
        est: SpectralPSR = SpectralPSR(**common)
    elif method == 'ppsr':
        est = PriorPSR(**common, m=m, max_iter=iters, label_metric=w.label_metric, weights=tuple(weights))
    else:
        raise ValueError(f"unknown method {method!r}; expected 'spectral' or 'ppsr'")
    if isinstance(traces, Traces):
        est.fit(traces, progress=progress)
    else:
        est.fit_source(traces, progress=progress)
    record = {'traces': est.n_traces_, **(training or {}), 'timings_s': est.timings_}
    if isinstance(est, PriorPSR):
        record.update(losses_before=est.losses_before_, losses_after=est.losses_after_, optimizer=est.optimizer_)
    model = PsrModel.from_estimator(est, world=world, sources=sources or [], training=record, layout=layout)
    if protocol is not None:
        plan_model(model, traces, protocol=protocol, seed=seed, plan_traces=plan_traces, plan_steps=plan_steps,
                   best=best, neighbours=neighbours, gamma=gamma, report=report)
    model.meta['training']['seconds'] = time.monotonic() - started
    return model


def plan_model(model: PsrModel, traces: Traces | TraceSource, *, protocol: str, seed: int = 0,
               plan_traces: int | None = None, plan_steps: int | None = None, best: BestSettings | None = None,
               neighbours: int = 10,
               gamma: float = 0.95, report: Callable[[str], None] | None = None) -> PsrModel:
    """Plan a learned model's policy under a protocol and attach it (the model is changed and returned)."""
    if protocol == 'paper':
        experience, policy, info = plan_paper(model, traces, seed=seed, plan_traces=plan_traces or 5000,
                                              plan_steps=plan_steps or 3, neighbours=neighbours, gamma=gamma)
    elif protocol == 'best':
        cfg = best or BestSettings()
        if plan_traces:
            cfg.traces = plan_traces
        if plan_steps:
            cfg.steps = plan_steps
        experience, policy, info = plan_best(model, seed=seed, settings=cfg, report=report)
    else:
        raise ValueError(f"unknown protocol {protocol!r}; expected 'paper' or 'best'")
    model.attach_policy(experience, policy, **info)
    # the pose decoder (what the state says about the pose, for looking at): training traces tracked with the
    # policy's state kind; seed + 2 keeps its draw apart from the paper protocol's points (seed + 1)
    model.attach_pose_decoder(*decoder_pairs(model.make_tracker(), sample_traces(traces, DECODER_TRACES, seed + 2)))
    return model
