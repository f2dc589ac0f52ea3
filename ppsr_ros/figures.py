"""PNG figures of the evaluation (matplotlib, Agg backend; no display needed)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ppsr_ros.worlds import get_world  # noqa: E402

__all__ = ['bars', 'belief_space', 'embedding']


def _save(fig: Any, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _colours(world: str, traces: Any, step: int) -> dict[str, Any]:
    """Scatter colours the world's record chooses (room: the image's mean colour; pen: the true angle)."""
    record = get_world(world)
    return record.colour(traces, step) if record.colour else {}


def bars(result: dict[str, Any], folder: Path) -> Path:
    """Fig. 5-style bars: mean steps to the goal per agent, success rate and ratio to the optimum annotated."""
    folder.mkdir(parents=True, exist_ok=True)
    agents = result['agents']
    colours = {'optimal': 'tab:purple', 'random': 'tab:blue', 'oracle': 'tab:gray', 'spectral': 'tab:orange',
               'ppsr': 'tab:green'}
    fig, ax = plt.subplots(figsize=(max(5, 0.9 * len(agents)), 4))
    xs = range(len(agents))
    ax.bar(xs, [a['mean_steps'] for a in agents], color=[colours.get(a['method'], 'k') for a in agents])
    for x, a in zip(xs, agents, strict=True):
        ratio = a.get('ratio_to_optimal')
        label = f'{a["success_rate"]:.0%}' + (f'\n{ratio:.2f}x' if ratio is not None else '')
        ax.text(x, a['mean_steps'], label, ha='center', va='bottom', fontsize=8)
    ax.set_ylim(0, 1.25 * max(a['mean_steps'] for a in agents))
    ax.set_xticks(list(xs), [a['name'] for a in agents], rotation=30, ha='right', fontsize=8)
    ax.set_ylabel(f'mean steps to goal (cap {result["max_steps"]})')
    ax.set_title(f'{result["world"]} ({result["layout"]}), {result["episodes"]} episodes; '
                 f'labels: success rate, x optimum', fontsize=9)
    fig.tight_layout()
    out = folder / f'steps_{result["world"]}_{result["layout"]}.png'
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def embedding(model: Any, traces: Any, path: Path, *, title: str = '') -> Path:
    """Fig. 2-style: the traces' history embeddings (coordinates 2 and 3, 2 and 4), coloured by the mean
    colour of the last history image (room) or by the pen angle (pen)."""
    from ppsr_ros.features import split_trace

    k = int(model.meta['k'])
    parts = split_trace(traces.actions, traces.observations, k)
    emb = model.features().histories(parts['hist_obs'], parts['hist_act']) @ model.arrays['history_embedding'].T
    kw = _colours(model.meta['world'], traces, k)
    pairs = [(1, 2), (1, 3)] if emb.shape[1] >= 4 else [(0, 1)]
    fig, axes = plt.subplots(1, len(pairs), figsize=(5 * len(pairs), 4.5), squeeze=False)
    for ax, (i, j) in zip(axes[0], pairs, strict=True):
        ax.scatter(emb[:, i], emb[:, j], s=4, **kw)
        ax.set_xlabel(f'dimension {i + 1}')
        ax.set_ylabel(f'dimension {j + 1}')
    fig.suptitle(f'{title or model.meta["method"]}: J E[phi_T | h] of {len(traces)} traces, coloured by the last image')
    return _save(fig, path)


def belief_space(model: Any, path: Path, *, layout: str = 'paper', seed: int = 0, n: int = 3000) -> Path:
    """Figs. 2-4 (room) or 6 (pen) in the belief space, from simulated episodes the model never saw.

    Left: belief points after 3 filtered steps, coloured by the mean colour of the last image (room)
    or by the true angle (pen), with one long tracked path (60 steps) from white to black on top.
    Right: the belief motion of one action (room: turn +15 deg in place; pen: push +5 deg), arrows
    from b to b' for a sample of points. Coordinates 2 and 3 (the first carries the normaliser).
    """
    from ppsr_ros.evaluation import simulate_traces

    world = model.meta['world']
    filt = model.make_filter()
    traces = simulate_traces(world, n, 4, layout=layout, seed=seed)
    b = np.tile(filt.initial, (n, 1))
    for t in range(3):
        b, _ = filt.update_batch(b, traces.actions[:, t], traces.observations[:, t + 1])
    record = get_world(world)
    action, motion = record.probe_action
    moved, _ = filt.update_batch(b, np.full(n, action), traces.observations[:, 4])
    long = simulate_traces(world, 1, 60, layout=layout, seed=seed + 1)
    path_b = filt.filter(long.actions[0], long.observations[0, 1:])
    kw = _colours(world, traces, 3)
    i, j = (1, 2) if b.shape[1] >= 3 else (0, b.shape[1] - 1)
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.8))
    ax.scatter(b[:, i], b[:, j], s=4, **kw)
    shades = np.linspace(0.95, 0.0, len(path_b))
    ax.plot(path_b[:, i], path_b[:, j], color='k', lw=0.6, alpha=0.6)
    ax.scatter(path_b[:, i], path_b[:, j], c=np.stack([shades] * 3, 1), s=14, edgecolors='k', linewidths=0.3)
    ax.set_title('belief points (colour: last image / angle) and a tracked path')
    pick = np.random.default_rng(seed).choice(n, size=min(300, n), replace=False)
    ax2.scatter(b[:, i], b[:, j], s=2, alpha=0.3, **kw)
    ax2.quiver(b[pick, i], b[pick, j], moved[pick, i] - b[pick, i], moved[pick, j] - b[pick, j],
               angles='xy', scale_units='xy', scale=1, width=0.002)
    ax2.set_title(f'motion of the belief under {motion or f"action {action}"}')
    for a in (ax, ax2):
        a.set_xlabel(f'dimension {i + 1}')
        a.set_ylabel(f'dimension {j + 1}')
    where = f'{world}, {layout}' if len(record.layouts) > 1 else world
    fig.suptitle(f'{model.meta["method"]} d={model.meta["dim"]} ({where})')
    return _save(fig, path)
