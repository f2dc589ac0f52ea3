"""``ppsr train`` / ``ppsr info MODEL`` and the model file: round trip, refusal, tampering."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO

from ppsr_ros.errors import ModelError
from ppsr_ros.model import load_model
from ppsr_ros.traces import load_episodes

ROOM = REPO / 'bags' / 'room_paper'
PEN = REPO / 'bags' / 'pen'
SMALL = ['--basis', '300', '--obs-centres', '60', '--traces', '1500', '--iters', '40', '--quiet', '--protocol', 'paper']


def _ppsr(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, '-m', 'ppsr_ros.cli', *args], capture_output=True, text=True,
                          timeout=300)


@pytest.fixture(scope='module')
def models(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp('models')
    out = {}
    for method in ('spectral', 'ppsr'):
        done = _ppsr('train', str(ROOM), '--method', method, '--dim', '4', '--out', str(d / method), *SMALL)
        assert done.returncode == 0, done.stderr
        assert 'wrote' in done.stdout and 'traces' in done.stdout
        out[method] = d / f'{method}.npz'
    return out


def test_trained_models_load_and_filter(models: dict[str, Path]) -> None:
    episodes, _ = load_episodes([ROOM], 'room')
    for method, path in models.items():
        model = load_model(path)
        assert model.meta['method'] == method and model.meta['dim'] == 4 and model.meta['world'] == 'room'
        assert model.meta['training']['traces'] == 1500 and model.meta['layout'] == 'paper'
        assert model.meta['sources'][0]['bag'] == str(ROOM)
        assert model.arrays['operators'].shape == (6, 60, 4, 4)
        # the room's default history map: each image on its 56 leading principal axes (ppsr_ros.worlds)
        assert model.meta['settings']['history_components'] == 56
        assert model.arrays['hist_projection'].shape == (300, 56)
        assert model.arrays['hist_centres'].shape == (300, 3 * 56)
        f = model.make_filter()
        beliefs = f.filter(episodes[0].actions, episodes[0].observations[1:])
        assert np.isfinite(beliefs).all() and f.resets == 0
        assert np.allclose(beliefs @ model.arrays['beta_inf'], 1.0)
        model.check_fits(world='room', obs_dim=300)
        with pytest.raises(ModelError, match='learned for the room world, not the pen world'):
            model.check_fits(world='pen', obs_dim=12)
        with pytest.raises(ModelError, match='expects observations of 300 values, got 12'):
            model.check_fits(world='room', obs_dim=12)
    assert 'losses_after' in load_model(models['ppsr']).meta['training']
    info = _ppsr('info', str(models['ppsr']))
    assert info.returncode == 0 and 'method:    ppsr, d = 4' in info.stdout and 'priors:' in info.stdout


def test_info_on_a_model_of_the_library_pipeline(small_room_model: Path) -> None:
    """A model from :func:`ppsr_ros.training.train_model` with no bag or episode count recorded (as a script may
    write it): ``ppsr info`` still describes it, policy included, instead of failing on the missing fields."""
    meta = load_model(small_room_model).meta
    assert meta['sources'] == [] and 'episodes' not in meta['training']
    info = _ppsr('info', str(small_room_model))
    assert info.returncode == 0, info.stderr
    assert 'traces from the episodes of bags it does not name' in info.stdout
    assert 'policy:    best protocol, state window' in info.stdout and 'created:' in info.stdout


def test_model_is_not_overwritten(models: dict[str, Path]) -> None:
    before = models['spectral'].read_bytes()
    done = _ppsr('train', str(ROOM), '--method', 'spectral', '--out', str(models['spectral']), *SMALL)
    assert done.returncode != 0 and 'refusing to overwrite' in done.stderr
    assert models['spectral'].read_bytes() == before


def _rewrite(src: Path, dst: Path, *, meta_edit=None, drop: str = '', replace: dict | None = None) -> Path:
    with np.load(src, allow_pickle=False) as data:
        contents = {k: data[k] for k in data.files}
    meta = json.loads(str(contents['meta']))
    if meta_edit:
        meta_edit(meta)
    contents['meta'] = np.array(json.dumps(meta))
    contents.pop(drop, None)
    contents.update(replace or {})
    with open(dst, 'wb') as f:
        np.savez(f, **contents)
    return dst


@pytest.mark.parametrize(('case', 'message'), [
    ('shape', 'J has shape'),
    ('missing', 'missing operators'),
    ('version', 'unknown model format version 99'),
    ('values', 'contents do not match the stored model id'),
    ('nan', 'beta_inf holds non-finite values'),
    ('garbage', 'not a ppsr_ros model file'),
])
def test_tampered_models_are_refused_in_one_line(models: dict[str, Path], tmp_path: Path, case: str,
                                                 message: str) -> None:
    src = models['spectral']
    dst = tmp_path / 'bad.npz'
    with np.load(src, allow_pickle=False) as data:
        J, beta_inf = data['J'], data['beta_inf']
    if case == 'shape':
        _rewrite(src, dst, replace={'J': J[:, :-1]})
    elif case == 'missing':
        _rewrite(src, dst, drop='operators')
    elif case == 'version':
        _rewrite(src, dst, meta_edit=lambda m: m.update(format_version=99))
    elif case == 'values':
        _rewrite(src, dst, replace={'J': J * 1.01})
    elif case == 'nan':
        _rewrite(src, dst, replace={'beta_inf': np.where(np.arange(len(beta_inf)) == 0, np.nan, beta_inf)})
    else:
        dst.write_bytes(b'PK\x03\x04 this is not a zip')
    with pytest.raises(ModelError, match=message):
        load_model(dst)
    done = _ppsr('info', str(dst))
    assert done.returncode != 0 and message in done.stderr and done.stderr.count('\n') == 1


def test_bad_bags_give_one_line_errors(tmp_path: Path) -> None:
    not_a_bag = tmp_path / 'empty'
    not_a_bag.mkdir()
    done = _ppsr('train', str(not_a_bag), '--method', 'spectral', '--out', str(tmp_path / 'm'))
    assert done.returncode != 0 and 'metadata.yaml: missing' in done.stderr and done.stderr.count('\n') == 1
    done = _ppsr('train', str(PEN), '--world', 'room', '--method', 'spectral', '--out', str(tmp_path / 'm'))
    assert done.returncode != 0 and 'a bag of the pen world, not of the room world' in done.stderr
    done = _ppsr('train', str(ROOM), str(PEN), '--method', 'spectral', '--out', str(tmp_path / 'm'))
    assert done.returncode != 0 and 'different worlds' in done.stderr
    assert not (tmp_path / 'm.npz').exists()


def test_pen_model_from_the_pen_bag(tmp_path: Path) -> None:
    done = _ppsr('train', str(PEN), '--method', 'ppsr', '--dim', '3', '--out', str(tmp_path / 'pen'),
                 '--iters', '40', '--quiet', '--protocol', 'paper')
    assert done.returncode == 0, done.stderr
    model = load_model(tmp_path / 'pen.npz')
    assert model.meta['world'] == 'pen' and model.meta['obs_dim'] == 12
    assert model.arrays['obs_centres'].shape == (12, 12) and model.arrays['J'].shape[1] <= 342
    # the pen's 12 values are not projected by default
    assert model.meta['settings']['history_components'] == 0 and 'hist_projection' not in model.arrays
    # the pen task closes the loop too: the learned agent turns the pen forward more often than chance
    done = _ppsr('evaluate', str(tmp_path / 'pen.npz'), '--episodes', '300', '--max-steps', '30',
                 '--json', str(tmp_path / 'pen.json'))
    assert done.returncode == 0, done.stderr
    agents = {a['method']: a for a in json.loads((tmp_path / 'pen.json').read_text())['agents']}
    assert agents['ppsr']['success_rate'] > agents['random']['success_rate'] + 0.15
    assert agents['oracle']['success_rate'] >= agents['ppsr']['success_rate']
    # the pen's optimum is exact, and no agent beats it
    assert agents['optimal']['success_rate'] == 1.0
    assert agents['optimal']['mean_steps'] == agents['optimal']['lower_bound_mean_steps']
    assert min(a['ratio_to_optimal'] for a in agents.values()) >= 1.0


def test_best_protocol_is_recorded_and_a_mismatch_refused(tmp_path: Path) -> None:
    # the sample bag as if `ppsr record --noise 4` had made it: the plan is still made at the world's
    # default, and ppsr train says so once; with --plan-noise (below) it says nothing
    noisy = tmp_path / 'noisy_bag'
    shutil.copytree(ROOM, noisy)
    meta = (noisy / 'metadata.yaml').read_text()
    assert meta.count('  custom_data:\n') == 1
    (noisy / 'metadata.yaml').write_text(meta.replace('  custom_data:\n', "  custom_data:\n    noise: '4'\n"))
    done = _ppsr('train', str(noisy), '--method', 'ppsr', '--dim', '3', '--out', str(tmp_path / 'best'),
                 '--basis', '200', '--obs-centres', '40', '--traces', '800', '--iters', '20', '--quiet',
                 '--plan-traces', '300', '--plan-steps', '4', '--select-episodes', '20', '--neighbours', '4',
                 '--gamma', '0.9', '--state-search', 'screen')
    assert done.returncode == 0, done.stderr
    assert done.stderr.count('recorded at sensor noise 4; planning for the world\'s default') == 1, done.stderr
    model = load_model(tmp_path / 'best.npz')
    p = model.meta['policy']
    assert p['protocol'] == 'best' and p['state'] in ('recursive', 'window-filter', 'window')
    assert p['rewards'] in ('paper', 'scaled') and p['neighbours'] == 4 and p['gamma'] == 0.9
    # 3 state kinds x 2 reward schemes on the screening share, then the fixed k and gamma on all points,
    # then 4 exploration probabilities without memory and with the exact and 3 near revisit rules (the
    # first, 0 without memory, is the previous run: measured once; 'same' is not run at other radii)
    tried = p['selection']['tried']
    radii = (0.0, 0.05, 0.1, 0.2)
    assert len(tried) == 7 + 4 + 4 * 4
    assert [t.get('points') for t in tried] == ['screen'] * 6 + [None] * 21
    explores = (0.0, 0.05, 0.1, 0.2)
    assert [(t['revisit'], t['revisit_radius'], t['explore']) for t in tried[7:]] == (
        [('same', 0.0, e) for e in explores] + [('next', r, e) for r in radii for e in explores])
    assert tried[7]['mean_steps'] == tried[6]['mean_steps']
    chosen = min(tried[7:], key=lambda t: t['mean_steps'])
    assert (p['explore'], p['revisit'], p['revisit_radius']) == (chosen['explore'], chosen['revisit'],
                                                                 chosen['revisit_radius'])
    pol = model.policy()
    assert (pol.explore, pol.revisit, pol.revisit_radius) == (p['explore'], p['revisit'], p['revisit_radius'])
    assert len(model.arrays['plan_actions']) == 300 * 4
    assert model.make_tracker().kind == p['state']
    assert p['selection']['settings']['state_search'] == 'screen'
    # the default, --state-search each: per state kind its 2 reward screens and its k x gamma (here one value),
    # the state of the fewest steps there, then exploration for that state alone
    each = _ppsr('train', str(noisy), '--method', 'ppsr', '--dim', '3', '--out', str(tmp_path / 'each'),
                 '--basis', '200', '--obs-centres', '40', '--traces', '800', '--iters', '20', '--quiet',
                 '--plan-traces', '300', '--plan-steps', '4', '--select-episodes', '20', '--neighbours', '4',
                 '--gamma', '0.9', '--revisit', 'next', '--revisit-radius', '0.1', '--plan-noise', '3')
    assert each.returncode == 0, each.stderr
    assert 'revisit next within 0.1, planned for sensor noise 3;' in each.stdout
    assert 'recorded at sensor noise' not in each.stderr
    q = load_model(tmp_path / 'each.npz').meta['policy']
    tried = q['selection']['tried']
    assert q['selection']['settings']['state_search'] == 'each'
    assert [t.get('points') for t in tried] == ['screen', 'screen', None] * 3 + [None] * 4
    grids = {t['state']: t['mean_steps'] for t in tried[:9] if t.get('points') is None}
    assert len(grids) == 3 and q['state'] == min(grids, key=grids.get)
    assert {t['state'] for t in tried[9:]} == {q['state']}
    assert [(t['revisit'], t['revisit_radius'], t['explore']) for t in tried[9:]] == [('next', 0.1, e)
                                                                                      for e in explores]
    assert (q['revisit'], q['revisit_radius']) == ('next', 0.1)  # fixed on the command line: one value each
    assert q['selection']['settings']['noise'] == 3.0 and p['selection']['settings']['noise'] is None
    shown = _ppsr('info', str(tmp_path / 'each.npz'))
    assert shown.returncode == 0 and 'revisit next within 0.1, planned for sensor noise 3,' in shown.stdout
    # every policy field out of range: refused in one line naming the field and the value
    refused = [(key, bad, f'{bad!r} is not one of') for key, bad in (
        ('state', 'drifting'), ('protocol', 'lucky'), ('rewards', 'generous'), ('revisit', 'sometimes'))]
    refused += [('explore', bad, r'.* is not a probability in \[0, 1\)') for bad in (1.0, -0.1, 'often')]
    refused += [('revisit_radius', bad, '.* is not a finite number >= 0') for bad in (-0.5, 'far', True)]
    for key, bad, refusal in refused:
        def edit(meta: dict, key: str = key, bad: object = bad) -> None:
            meta['policy'][key] = bad
            meta.pop('model_id', None)

        dst = _rewrite(tmp_path / 'best.npz', tmp_path / f'bad_{key}.npz', meta_edit=edit)
        with pytest.raises(ModelError, match=f'policy {key} {refusal}'):
            load_model(dst)
    # the paper protocol fixes its own settings: a best-protocol setting beside it is refused
    paper = _ppsr('train', str(ROOM), '--method', 'ppsr', '--out', str(tmp_path / 'paper'), '--protocol', 'paper',
                  '--explore', '0.1', '--revisit', 'next', '--revisit-radius', '0.1', '--plan-noise', '2', '--quiet')
    assert paper.returncode == 2 and paper.stderr.count('\n') == 1, paper.stderr
    assert '--explore, --revisit, --revisit-radius, --plan-noise: settings of the best protocol' in paper.stderr
    assert not (tmp_path / 'paper.npz').exists()


def test_the_same_inputs_and_seed_give_a_bit_identical_model(models: dict[str, Path], tmp_path: Path) -> None:
    """What results/model_identity.md relies on: training (and the paper planning) is a function of its inputs."""
    again = _ppsr('train', str(ROOM), '--method', 'spectral', '--dim', '4', '--out', str(tmp_path / 'again'), *SMALL)
    other = _ppsr('train', str(ROOM), '--method', 'spectral', '--dim', '4', '--out', str(tmp_path / 'other'),
                  '--seed', '1', *SMALL)
    assert again.returncode == 0 and other.returncode == 0, again.stderr + other.stderr

    def compare(a: Path, b: Path) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, str(REPO / 'scripts' / 'compare_models.py'), str(a), str(b)],
                              capture_output=True, text=True, timeout=60)

    same = compare(models['spectral'], tmp_path / 'again.npz')
    assert same.returncode == 0 and same.stdout.strip().endswith('all arrays bit-identical'), same.stdout
    assert 'plan_actions' in same.stdout  # the policy's arrays are compared too
    differ = compare(models['spectral'], tmp_path / 'other.npz')
    assert differ.returncode == 1 and 'test_centres' in differ.stdout and 'differs' in differ.stdout, differ.stdout
    broken = tmp_path / 'broken.npz'
    broken.write_bytes(b'not a zip')
    unreadable = compare(models['spectral'], broken)
    assert unreadable.returncode == 2 and 'cannot read' in unreadable.stderr


def test_the_line_for_bags_recorded_at_a_noise_names_their_noises_and_the_default_plan() -> None:
    """Without ``--plan-noise`` the plan is made at the world's default noise, whatever the bags were
    recorded at (measured better: README *Results*); ``ppsr train`` says so in one line naming the
    recorded noises, a damaged record shown cut short. (The line itself; that ``ppsr train`` prints it:
    ``test_best_protocol_is_recorded_and_a_mismatch_refused``, on a bag marked as recorded at noise 4.)"""
    from ppsr_ros.cli.train import recorded_noise_note

    assert recorded_noise_note([{}, {'world': 'room'}]) is None
    one = recorded_noise_note([{'noise': '4'}, {'noise': '4'}, {}])
    assert one is not None and 'recorded at sensor noise 4;' in one and "world's default" in one
    assert '--plan-noise' in one and '\n' not in one
    assert 'noise 2, 4;' in (recorded_noise_note([{'noise': '4'}, {'noise': '2'}]) or '')
    damaged = recorded_noise_note([{'noise': 'x' * 500}, {'noise': '4\n5'}]) or ''
    assert 'x' * 20 in damaged and 'x' * 21 not in damaged and '4 5' in damaged and '\n' not in damaged
