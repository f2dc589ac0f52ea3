"""PNG figures of the evaluation (matplotlib, Agg backend; no display needed)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ['bars', 'embedding']


def bars(result: dict[str, Any], folder: Path) -> Path:
    """Fig. 5-style bars: mean steps to the goal per agent, success rate annotated."""
    folder.mkdir(parents=True, exist_ok=True)
    agents = result['agents']
    colours = {'random': 'tab:blue', 'oracle': 'tab:gray', 'spectral': 'tab:orange', 'ppsr': 'tab:green'}
    fig, ax = plt.subplots(figsize=(max(5, 0.9 * len(agents)), 4))
    xs = range(len(agents))
    ax.bar(xs, [a['mean_steps'] for a in agents], color=[colours.get(a['method'], 'k') for a in agents])
    for x, a in zip(xs, agents, strict=True):
        ax.text(x, a['mean_steps'], f'{a["success_rate"]:.0%}', ha='center', va='bottom', fontsize=8)
    ax.set_xticks(list(xs), [a['name'] for a in agents], rotation=30, ha='right', fontsize=8)
    ax.set_ylabel(f'mean steps to goal (cap {result["max_steps"]})')
    ax.set_title(f'{result["world"]} ({result["layout"]}), {result["episodes"]} episodes; labels: success rate')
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
    if model.meta['world'] == 'room':
        colour = np.clip(traces.observations[:, k].reshape(len(traces), -1, 3).mean(1), 0, 1)
        kw: dict[str, Any] = {'c': colour}
    else:
        kw = {'c': np.rad2deg(traces.states[:, k, 0]), 'cmap': 'viridis'}
    pairs = [(1, 2), (1, 3)] if emb.shape[1] >= 4 else [(0, 1)]
    fig, axes = plt.subplots(1, len(pairs), figsize=(5 * len(pairs), 4.5), squeeze=False)
    for ax, (i, j) in zip(axes[0], pairs, strict=True):
        ax.scatter(emb[:, i], emb[:, j], s=4, **kw)
        ax.set_xlabel(f'dimension {i + 1}')
        ax.set_ylabel(f'dimension {j + 1}')
    fig.suptitle(f'{title or model.meta["method"]}: J E[phi_T | h] of {len(traces)} traces, coloured by the last image')
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
