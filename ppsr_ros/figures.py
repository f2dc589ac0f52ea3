"""PNG figures of the evaluation (matplotlib, Agg backend; no display needed)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402

__all__ = ['bars']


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
