"""Reproduce the paper's planning comparison (Fig. 5) at its sizes, with several training seeds.

    python scripts/reproduce_paper.py --bag paper=BAG --bag swapped=BAG [--bag pen=BAG]
                                      [--seeds 0 1 2] [--episodes 10000] [--dims 1 2 3 4 5]
    python scripts/reproduce_paper.py --summarise     # only rebuild results/evaluation/README.md

For each task (room layout, or ``pen``) and training seed: ``ppsr train`` a spectral and a P-PSR
model at each d of ``--dims`` (m = 20, 5000 traces of 7 steps, the paper's feature sizes, belief
points from 5000 traces x 3 steps), then the closed-loop evaluation on 10,000 random starts with
``--subsets`` for the largest d (every subset of its dimensions tried on 1,000 other starts, the
best reported on the 10,000), and the belief quality: how well the true state can be recovered
(10-NN regression, R^2) from the filtered belief, against the same from the raw last 3
observations. Writes ``results/evaluation/<task>_seed<s>.json`` (a finished one is kept: rerunning
resumes) and ``results/evaluation/README.md``. Models go to ``<out>/models/`` (not committed).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from ppsr_ros.evaluation import run_evaluation, simulate_traces  # noqa: E402
from ppsr_ros.model import load_model  # noqa: E402

OUT = ROOT / 'results' / 'evaluation'  # default results folder; models go to <folder>/models


def r2(pred: np.ndarray, true: np.ndarray) -> float:
    return float(1.0 - ((pred - true) ** 2).sum() / ((true - true.mean(0)) ** 2).sum())


def belief_quality(model, layout: str, seed: int) -> dict[str, float]:  # noqa: ANN001
    """R^2 of 10-NN state regression from the filtered belief vs from the raw last 3 observations.

    Room: position (x, y) and heading (as cos, sin); pen: the angle (reported as position)."""
    world = model.meta['world']
    train, test = (simulate_traces(world, 3000, 10, layout=layout, seed=seed + s) for s in (500, 600))

    def beliefs(traces):  # noqa: ANN001, ANN202
        f = model.make_filter()
        b = np.tile(f.initial, (len(traces), 1))
        for t in range(traces.actions.shape[1]):
            b, _ = f.update_batch(b, traces.actions[:, t], traces.observations[:, t + 1])
        return b

    def raw(traces):  # noqa: ANN001, ANN202
        return traces.observations[:, -3:].reshape(len(traces), -1)

    out = {}
    for name, feat in (('belief', beliefs), ('last_3_images', raw)):
        x_tr, x_te = feat(train), feat(test)
        sd = x_tr.std(0) + 1e-12
        _, nn = cKDTree(x_tr / sd).query(x_te / sd, k=10)
        s_tr, s_te = train.states[:, -1], test.states[:, -1]
        if world == 'pen':
            out[f'{name}_position_r2'] = r2(s_tr[nn].mean(1), s_te)
            out[f'{name}_heading_r2'] = None  # type: ignore[assignment]
            continue
        pos = r2(s_tr[nn][:, :, :2].mean(1), s_te[:, :2])
        head_tr = np.stack([np.cos(s_tr[:, 2]), np.sin(s_tr[:, 2])], 1)
        head_te = np.stack([np.cos(s_te[:, 2]), np.sin(s_te[:, 2])], 1)
        out[f'{name}_position_r2'] = pos
        out[f'{name}_heading_r2'] = r2(head_tr[nn].mean(1), head_te)
    return out


def train(bag: Path, method: str, seed: int, out: Path, dim: int) -> float:
    t = time.monotonic()
    cmd = [sys.executable, '-m', 'ppsr_ros.cli', 'train', str(bag), '--method', method, '--dim', str(dim),
           '--traces', '5000', '--seed', str(seed), '--out', str(out), '--force', '--quiet']
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f'training failed: {done.stderr}')
    return time.monotonic() - t


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--bag', action='append', required=True, help='LAYOUT=BAG, once per layout')
    parser.add_argument('--seeds', type=int, nargs='+', default=[0, 1, 2])
    parser.add_argument('--episodes', type=int, default=10000)
    parser.add_argument('--max-steps', type=int, default=100)
    parser.add_argument('--pen-max-steps', type=int, default=30, help='step cap of the pen task (30)')
    parser.add_argument('--dims', type=int, nargs='+', default=[1, 2, 3, 4, 5])
    parser.add_argument('--out', default=str(OUT), help='results folder (default results/evaluation)')
    args = parser.parse_args()
    out_dir = Path(args.out)
    (out_dir / 'models').mkdir(parents=True, exist_ok=True)
    top = max(args.dims)
    for spec in args.bag:
        task, bag = spec.split('=', 1)
        layout = 'paper' if task == 'pen' else task
        for seed in args.seeds:
            out = out_dir / f'{task}_seed{seed}.json'
            if out.exists():
                print(f'[{task} seed {seed}] done already: {out}', flush=True)
                continue
            models = []
            for dim in sorted(args.dims, reverse=True):
                for method in ('spectral', 'ppsr'):
                    if method == 'ppsr' and dim < 2:
                        continue  # its first direction is the fixed normaliser: d = 1 is spectral d = 1
                    suffix = '' if dim == top else f'_d{dim}'
                    path = out_dir / 'models' / f'{task}_{method}{suffix}_seed{seed}.npz'
                    seconds = train(Path(bag), method, seed, path, dim)
                    models.append((f'{method}{suffix}_seed{seed}', load_model(path)))
                    print(f'[{task} seed {seed}] trained {method} d={dim} in {seconds:.1f} s', flush=True)
            full = [name for name, m in models if int(m.meta['dim']) == top]
            cap = args.pen_max_steps if task == 'pen' else args.max_steps
            result = run_evaluation(models, episodes=args.episodes, seed=100 + seed, max_steps=cap,
                                    layout=layout, subsets=full,
                                    report=lambda r: print(f'  {r["name"]:40s} mean {r["mean_steps"]:6.1f} '
                                                           f'success {r["success_rate"]:.1%}', flush=True))
            result['task'] = task
            result['bag'] = bag
            result['belief_quality'] = {name: belief_quality(m, layout, seed) for name, m in models if name in full}
            result['training'] = {name: m.meta['training'] for name, m in models}
            print('  belief quality', json.dumps(result['belief_quality']), flush=True)
            out.write_text(json.dumps(result, indent=2) + '\n')
    summarise(out_dir)


def cell(v: list[float], pct: bool = False) -> str:
    """``mean (min..max)`` of per-seed values."""
    def f(x: float) -> str:
        return f'{100 * x:.1f} %' if pct else f'{x:.1f}'

    return f'{f(float(np.mean(v)))} ({f(min(v))}..{f(max(v))})'


def summarise(folder: Path = OUT) -> None:
    """``results/evaluation/README.md``: mean and spread over the training seeds."""
    files = sorted(folder.glob('*_seed*.json'))
    by_layout: dict[str, list[dict]] = {}
    for f in files:
        r = json.loads(f.read_text())
        by_layout.setdefault(r.get('task', r['layout']), []).append(r)
    lines = ['# Planning results (paper Fig. 5 protocol)', '',
             'Made by `python scripts/reproduce_paper.py` (see its docstring). Each row: mean over the training',
             'seeds of the per-seed value, with the spread (min..max) over seeds. Steps to the goal are capped at',
             'the step limit (failures count the cap). Subsets are chosen on other episodes than the reported ones.',
             'What the numbers say, with the setting: [NOTES.md](NOTES.md).', '']
    for layout, runs in sorted(by_layout.items()):
        r0 = runs[0]
        title = 'Pen' if layout == 'pen' else f'Room, {layout} layout'
        top = len(r0['agents'][2]['dims'])  # the first model is the largest d
        lines += [f'## {title} — {r0["episodes"]} episodes, cap {r0["max_steps"]} steps, '
                  f'{len(runs)} training seeds', '',
                  '| agent | mean steps | median steps | success | mean reward |', '| --- | --- | --- | --- | --- |']
        keys: list[str] = []
        for a in r0['agents']:
            key = a['name'].split(' (')[0] if a['method'] != 'oracle' else a['name']
            if 'best subset' in key:
                key = f'{a["method"]} best subset'
            keys.append(key)
        for i, key in enumerate(keys):
            vals = {m: [r['agents'][i][m] for r in runs] for m in ('mean_steps', 'median_steps', 'success_rate',
                                                                    'mean_reward')}

            extra = ''
            if 'best subset' in key:
                extra = ' — ' + ', '.join(str([d + 1 for d in r['agents'][i]['dims']]) for r in runs)
            lines.append(f'| {key}{extra} | {cell(vals["mean_steps"])} | {cell(vals["median_steps"])} | '
                         f'{cell(vals["success_rate"], True)} | {cell(vals["mean_reward"])} |')
        lines += ['', 'Per state dimension d (re-learned at each d; mean over seeds of mean steps / mean reward; '
                  'the paper compares the reward):', '',
                  '| d | spectral steps | P-PSR steps | spectral reward | P-PSR reward |',
                  '| --- | --- | --- | --- | --- |']
        for d in range(1, top + 1):
            cells = []
            for metric in ('mean_steps', 'mean_reward'):
                for method in ('spectral', 'ppsr'):
                    v = [a[metric] for r in runs for a in r['agents']
                         if a['method'] == method and 'best subset' not in a['name'] and len(a['dims']) == d]
                    cells.append(f'{np.mean(v):.1f}' if v else '—')
            lines.append(f'| {d} | ' + ' | '.join(cells) + ' |')
        lines += ['', 'Subsets on the selection episodes (other starts; mean steps, mean over seeds): the first k',
                  'dimensions against the best subset.', '',
                  '| model | ' + ' | '.join(f'dims 1..{k}' for k in range(1, top + 1)) + ' | best subset |',
                  '| --- ' * (top + 2) + '|']
        for method in ('spectral', 'ppsr'):
            firsts = []
            for k in range(1, top + 1):
                v = [next(x['mean_steps'] for x in r['subset_selection'][f'{method}_seed{r["seed"] - 100}']['subsets']
                          if x['dims'] == list(range(k))) for r in runs]
                firsts.append(f'{np.mean(v):.1f}')
            best = [min(x['mean_steps'] for x in r['subset_selection'][f'{method}_seed{r["seed"] - 100}']['subsets'])
                    for r in runs]
            lines.append(f'| {method} | ' + ' | '.join(firsts) + f' | {np.mean(best):.1f} |')
        lines += ['', f'Belief quality (10-NN R², held-out simulated episodes of 10 steps; d = {top} models; '
                  'mean over seeds):', '']
        if layout == 'pen':
            lines += ['| model | angle from belief | angle from last 3 readings |', '| --- | --- | --- |']
        else:
            lines += ['| model | position from belief | heading from belief | position from last 3 images | '
                      'heading from last 3 images |', '| --- | --- | --- | --- | --- |']
        for name in r0['belief_quality']:
            method = name.split('_seed')[0]
            q = [r['belief_quality'][f'{method}_seed{r["seed"] - 100}'] for r in runs]
            m = {k: np.mean([x[k] for x in q]) for k in q[0] if q[0][k] is not None}
            if layout == 'pen':
                lines.append(f'| {method} | {m["belief_position_r2"]:.2f} | {m["last_3_images_position_r2"]:.2f} |')
            else:
                lines.append(f'| {method} | {m["belief_position_r2"]:.2f} | {m["belief_heading_r2"]:.2f} | '
                             f'{m["last_3_images_position_r2"]:.2f} | {m["last_3_images_heading_r2"]:.2f} |')
        lines.append('')
    lines += ['## Figures (training seed 0)', '']
    from ppsr_ros.figures import bars, belief_space

    for layout, runs in sorted(by_layout.items()):
        run0 = min(runs, key=lambda r: r['seed'])
        lines.append(f'![steps, {layout}]({bars(run0, folder).name})')
        for method in ('spectral', 'ppsr'):
            model_path = folder / 'models' / f'{layout}_{method}_seed{run0["seed"] - 100}.npz'
            if model_path.exists():
                fig = belief_space(load_model(model_path), folder / f'belief_{layout}_{method}.png',
                                   layout='paper' if layout == 'pen' else layout)
                lines.append(f'![belief space, {layout}, {method}]({fig.name})')
        lines.append('')
    (folder / 'README.md').write_text('\n'.join(lines) + '\n')
    print(f'wrote {folder / "README.md"}')


if __name__ == '__main__':
    if len(sys.argv) > 1 and sys.argv[1] == '--summarise':
        summarise()
    else:
        main()
