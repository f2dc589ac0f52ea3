"""``ppsr info``: check a bag through and say what is inside it, or what a model file holds."""

from __future__ import annotations

import argparse
from pathlib import Path

from ppsr_ros.errors import PpsrError

HELP = 'check a bag through and say what is inside it, or what a model file holds'


def add_arguments(info: argparse.ArgumentParser, worlds: list[str], layouts: list[str]) -> None:
    """The verb's options."""
    info.add_argument('path', metavar='BAG|MODEL', help='a bag folder (metadata.yaml + .mcap) or a model file (.npz)')


def cmd_info(args: argparse.Namespace) -> int:
    """Describe a bag (topics, counts, duration) after checking it through, or a model file."""
    from ppsr_ros.bagio import check_bag

    path = Path(args.path)
    if not path.exists():
        raise PpsrError(f'{path}: no such bag or model')
    if path.is_file():
        return _model_info(path)
    info = check_bag(path)
    print(f'bag:       {info.path}')
    print(f'files:     {", ".join(info.files)}')
    print(f'duration:  {info.duration_s:.3f} s')
    print(f'messages:  {info.message_count}')
    for t in info.topics.values():
        print(f'  {t.name:40s} {t.type:36s} {t.count:8d}')
    if info.custom:
        print('recorded:  ' + ', '.join(f'{k} {v}' for k, v in sorted(info.custom.items())))
    from ppsr_ros.worlds import WORLDS

    world = info.custom.get('world')
    if world and world not in WORLDS:
        known = ', '.join(sorted(WORLDS))
        print(f'note:      recorded in world {world!r:.40}, which this ppsr_ros does not know ({known}); '
              'ppsr train refuses it')
    print('checked:   every record and chunk checksum; counts and types as in metadata.yaml')
    return 0


def _model_info(path: Path) -> int:
    from ppsr_ros.model import load_model
    from ppsr_ros.planning import noise_label, revisit_label

    model = load_model(path)
    m = model.meta
    print(f'model:     {path} (id {model.model_id}, format {m["format_version"]}, ppsr_ros {m["code_version"]})')
    print(f'method:    {m["method"]}, d = {m["dim"]}, m = {m.get("m")}, k = {m["k"]}')
    print(f'world:     {m["world"]}{" (" + m["layout"] + " layout)" if m.get("layout") else ""}, '
          f'{m["obs_dim"]} values per observation, {m["n_actions"]} actions')
    a = model.arrays
    print(f'features:  {a["test_centres"].shape[0]} test and {a["hist_centres"].shape[0]} history basis functions, '
          f'{a["obs_centres"].shape[0]} observation centres'
          + (f'; history observations projected on {a["hist_projection"].shape[1]} principal axes'
             if 'hist_projection' in a else ''))
    print('bandwidths: ' + ', '.join(f'{k} {v:.4g}' for k, v in m['bandwidths'].items()))
    t = m['training']
    bags = ', '.join(src['bag'] for src in m['sources']) or 'bags it does not name'
    # a model written by a script may not record the episodes it read (ppsr train does)
    episodes = f'{t["episodes"]} episodes' if 'episodes' in t else 'the episodes'
    print(f'data:      {t["traces"]} traces from {episodes} of {bags}')
    if 'losses_after' in t:
        losses = ', '.join(f'{k} {t["losses_before"][k]:.4g} -> {v:.4g}' for k, v in t['losses_after'].items())
        print(f'priors:    {losses}')
    if model.has_policy:
        p = m['policy']
        print(f'policy:    {p.get("protocol", "paper")} protocol, state {p.get("state", "recursive")}, rewards '
              f'{p.get("rewards", "paper")}, k {p["neighbours"]}, gamma {p["gamma"]}, '
              f'explore {p.get("explore", 0.0):g}, '
              f'revisit {revisit_label(p)}{noise_label(p)}, '
              f'{len(a["plan_actions"])} belief-point transitions')
    print(f'created:   {m["created"]}, training took {t["seconds"]:.1f} s')
    return 0


main = cmd_info
