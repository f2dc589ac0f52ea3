"""What exploration changes: a planned model greedy (ε = 0) against its own ε, on the same starts (no rclpy).

    python scripts/exploration_effect.py MODEL [MODEL ...] [--episodes 2000] [--seed S] [--out FILE.json]

For each room model whose policy explores: mean steps and success of the greedy agent and of the
exploring one on the same starts (by default the first ``--episodes`` of the evaluation's start set
of ``scripts/reproduce_paper.py``: seed 100 + the model's training seed), their paired difference with
a 95 % bootstrap interval over the starts, and why the greedy agent fails. The room is deterministic
(no pixel noise by default) and the ``window`` state is a function of the last ``k`` images alone: once
an episode is back at a pose it has been at, with the same last ``k`` images, the greedy agent takes
the same actions again and repeats the cycle until the step cap. The script counts those *loops*
among the greedy agent's failures (poses compared to 1e-9: a turn and its reverse need not return
the same bits), and also the episodes whose window of images alone repeats (the state repeats, but the
pose may differ: the 10x10 image does not fix it, so such an episode can still arrive). Prints one
JSON line per model; ``--out`` also writes them.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from ppsr_ros.evaluation import evaluate_agent  # noqa: E402
from ppsr_ros.model import load_model  # noqa: E402
from ppsr_ros.worlds import get_world  # noqa: E402


def loops(world: str, layout: str, seed: int, taken: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Per episode: whether the window of its last ``k`` images ever repeats an earlier one, and whether
    that happens at a pose it has been at (to 1e-9) with the same window, i.e. a cycle of the greedy agent.

    Replays the recorded actions (``-1`` after the end) from the same starts; the window is padded
    with the first image early on, as the ``window`` state is.
    """
    n, cap = taken.shape
    env = get_world(world).make_env(n, layout=layout, seed=seed)

    def pose(r: int) -> bytes:
        return np.round(env.poses[r], 9).tobytes()

    frames = [[bytes(img)] * k for img in env.observe()]
    windows: list[set[tuple[bytes, ...]]] = [{tuple(f)} for f in frames]
    states: list[set[tuple[bytes, ...]]] = [{(*f, pose(r))} for r, f in enumerate(frames)]
    window_repeats, cycles = np.zeros(n, bool), np.zeros(n, bool)
    for t in range(cap):
        rows = np.flatnonzero(taken[:, t] >= 0)
        if len(rows) == 0:
            break
        images = env.step(taken[rows, t], rows=rows)
        for r, img in zip(rows, images, strict=True):
            frames[r] = frames[r][1:] + [bytes(img)]
            window, state = tuple(frames[r]), (*frames[r], pose(r))
            window_repeats[r] |= window in windows[r]
            cycles[r] |= state in states[r]
            windows[r].add(window)
            states[r].add(state)
    return window_repeats, cycles


def paired(a: np.ndarray, b: np.ndarray, n_boot: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """Mean of ``b - a`` and its 95 % bootstrap interval over the starts."""
    diff = (b - a).astype(float)
    idx = np.random.default_rng(seed).integers(0, len(diff), size=(n_boot, len(diff)))
    boot = diff[idx].mean(axis=1)
    return float(diff.mean()), float(np.percentile(boot, 2.5)), float(np.percentile(boot, 97.5))


def effect(path: str, episodes: int, seed: int | None) -> dict:
    model = load_model(path)
    world, layout = model.meta['world'], model.meta.get('layout') or 'paper'
    if world != 'room':
        raise SystemExit(f'exploration_effect: {path}: a {world} model; the loop count is for the room')
    policy = model.policy()
    if policy.explore == 0.0:
        raise SystemExit(f'exploration_effect: {path}: its policy does not explore (ε = 0)')
    start_seed = 100 + int(model.meta['settings']['random_state']) if seed is None else seed
    common = dict(world=world, layout=layout, episodes=episodes, seed=start_seed, max_steps=get_world(world).max_steps)
    greedy, taken = evaluate_agent('belief', policy=policy.with_explore(0.0), tracker=model.make_tracker(),
                                   record_actions=True, **common)
    exploring, _ = evaluate_agent('belief', policy=policy, tracker=model.make_tracker(), **common)
    out = {'model': path, 'model_id': model.meta.get('model_id'), 'state': model.state_kind,
           'explore': policy.explore, 'starts': {'seed': start_seed, 'episodes': episodes},
           'greedy': {'mean_steps': float(greedy.steps.mean()), 'success_rate': float(greedy.success.mean())},
           'exploring': {'mean_steps': float(exploring.steps.mean()), 'success_rate': float(exploring.success.mean())},
           'paired_steps_exploring_minus_greedy': paired(greedy.steps, exploring.steps)}
    if model.state_kind == 'window':
        window_repeats, cycles = loops(world, layout, start_seed, taken, int(model.meta['k']))
        failed = ~greedy.success
        out['greedy'].update(
            failures=int(failed.sum()), loops=int((cycles & failed).sum()),
            loop_share_of_failures=float((cycles & failed).sum() / max(1, failed.sum())),
            loops_that_arrived=int((cycles & greedy.success).sum()),  # 0 unless a pose repeat within 1e-9 is not one
            window_repeats=int(window_repeats.sum()),
            window_repeats_that_arrived=int((window_repeats & greedy.success).sum()))
        out['exploring']['success_on_greedy_loops'] = (float(exploring.success[cycles & failed].mean())
                                                       if (cycles & failed).any() else None)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('models', nargs='+')
    parser.add_argument('--episodes', type=int, default=2000)
    parser.add_argument('--seed', type=int, default=None, help="start seed (default 100 + the model's training seed)")
    parser.add_argument('--out', default='', help='also write the lines to this JSON file')
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error(f'--episodes must be >= 1, got {args.episodes}')
    rows = []
    for path in args.models:
        rows.append(effect(path, args.episodes, args.seed))
        print(json.dumps(rows[-1]), flush=True)
    if args.out:
        Path(args.out).write_text(json.dumps(rows, indent=1) + '\n')


if __name__ == '__main__':
    main()
