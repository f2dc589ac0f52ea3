"""Damaged bags, damaged models and bad command-line values, through ``ppsr``'s own entry point.

Every input is either refused -- a non-zero exit and exactly one ``error:`` line on stderr -- or
accepted and then correct (the same output as the undamaged input, or a value inside its documented
range); never an exception, a traceback or a hang (each call runs under an alarm). hypothesis picks
the damage. ``scripts/fuzz_inputs.py`` runs the same classes as real processes and prints the table.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import shutil
import signal
import sys
import zipfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import REPO
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from ppsr_ros.cli import build_parser, main
from ppsr_ros.errors import BagError, ModelError, UsageError
from ppsr_ros.model import load_model
from ppsr_ros.planning import Visits
from ppsr_ros.protocols import BestSettings

sys.path.insert(0, str(REPO / 'scripts'))
import fuzz_inputs  # noqa: E402

FUZZ = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@contextlib.contextmanager
def alarm(seconds: int) -> Iterator[None]:
    """Fail instead of hanging: SIGALRM after ``seconds``."""
    def fire(signum: int, frame: object) -> None:
        raise TimeoutError(f'still running after {seconds} s')

    previous = signal.signal(signal.SIGALRM, fire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    """``ppsr ARGS`` in process: (exit status, stdout, stderr); an exception escaping ``main`` fails the test."""
    capsys.readouterr()
    with alarm(60):
        rc = main(list(args))
    out = capsys.readouterr()
    return rc, out.out, out.err


def refused_in_one_line(rc: int, err: str) -> bool:
    lines = [line for line in err.splitlines() if line.strip()]
    return rc in (1, 2) and len(lines) == 1 and lines[0].startswith('error: ')


@pytest.fixture(scope='module')
def room_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return fuzz_inputs.small_bag('room', tmp_path_factory.mktemp('fuzz') / 'room')


@pytest.fixture(scope='module')
def model(tmp_path_factory: pytest.TempPathFactory, room_bag: Path) -> Path:
    out = tmp_path_factory.mktemp('fuzzmodel') / 'm.npz'
    assert main(['train', str(room_bag), '--out', str(out), *fuzz_inputs.MODEL_TRAIN_ARGS]) == 0
    return out


def _copy(src: Path, dst: Path) -> Path:
    if dst.exists():
        shutil.rmtree(dst)
    shutil.copytree(src, dst)
    return dst


# -- bags ---------------------------------------------------------------------------------------------
@FUZZ
@given(where=st.floats(0.0, 1.0, exclude_max=True), bit=st.integers(0, 7), cut=st.booleans())
def test_a_damaged_mcap_file_is_refused_or_reads_the_same(capsys, tmp_path: Path, room_bag: Path, where: float,
                                                          bit: int, cut: bool) -> None:
    reference = run(capsys, 'info', str(room_bag))[1]
    bag = _copy(room_bag, tmp_path / 'b')
    file = fuzz_inputs.mcap_of(bag)
    offset = int(where * file.stat().st_size)
    fuzz_inputs.truncate(file, offset) if cut else fuzz_inputs.flip(file, offset, bit)
    rc, out, err = run(capsys, 'info', str(bag))
    if cut:  # a truncated file always misses its footer
        assert refused_in_one_line(rc, err) and 'truncated' in err, (rc, err)
    else:
        assert refused_in_one_line(rc, err) or (rc == 0 and out.replace(str(bag), str(room_bag)) == reference), err
    if rc:
        assert file.name in err or 'metadata.yaml' in err or str(bag) in err  # says which file


_VALUES = st.one_of(st.none(), st.booleans(), st.integers(-2**40, 2**40), st.floats(allow_nan=True),
                    st.integers(2**1023, 2**1100),  # JSON and YAML integers past float's range
                    st.text(max_size=12), st.lists(st.integers(), max_size=3), st.dictionaries(st.text(max_size=4),
                                                                                                st.integers(),
                                                                                                max_size=2))


def _paths(doc: object, prefix: tuple = ()) -> list[tuple]:
    """Every key path of a YAML document."""
    found = [prefix] if prefix else []
    if isinstance(doc, dict):
        for k, v in doc.items():
            found += _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            found += _paths(v, (*prefix, i))
    return found


@FUZZ
@given(data=st.data())
def test_edited_metadata_is_refused_or_read(capsys, tmp_path: Path, room_bag: Path, data: st.DataObject) -> None:
    """Any one field of ``metadata.yaml`` replaced by any value: a one-line refusal, or a bag that reads."""
    doc = yaml.safe_load((room_bag / 'metadata.yaml').read_text())
    path = data.draw(st.sampled_from(_paths(doc)))
    value = data.draw(_VALUES)
    target = doc
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    bag = _copy(room_bag, tmp_path / 'b')
    (bag / 'metadata.yaml').write_text(yaml.safe_dump(doc))
    rc, _, err = run(capsys, 'info', str(bag))
    assert rc == 0 or refused_in_one_line(rc, err), err


@pytest.mark.parametrize('name', sorted(fuzz_inputs.HOSTILE_YAML))
def test_hostile_metadata_is_refused_at_once(capsys, tmp_path: Path, room_bag: Path, name: str) -> None:
    bag = _copy(room_bag, tmp_path / 'b')
    (bag / 'metadata.yaml').write_text(fuzz_inputs.HOSTILE_YAML[name])
    for command in ('info', 'train'):
        rc, _, err = run(capsys, command, str(bag), *(['--out', str(tmp_path / 'm.npz'), *fuzz_inputs.TRAIN_ARGS]
                                                      if command == 'train' else []))
        assert refused_in_one_line(rc, err) and 'metadata.yaml' in err, err
    if name == 'alias bomb':
        assert 'aliases' in err


def _image(**values: object):  # noqa: ANN202
    def edit(topic: str, msgtype: str, msg: object) -> object:
        if msgtype == 'sensor_msgs/msg/Image' and msg.header.stamp.nanosec % 5 == 0:  # type: ignore[attr-defined]
            for k, v in values.items():
                setattr(msg, k, v)
        return msg
    return edit


def _label(**values: object):  # noqa: ANN202
    def edit(topic: str, msgtype: str, msg: object) -> object:
        if msgtype.endswith('GroundTruth') and msg.step == 3:  # type: ignore[attr-defined]
            for k, v in values.items():
                setattr(msg, k, v)
        return msg
    return edit


BAD_CONTENT = {
    'image of 299 bytes': (_image(data=np.zeros(299, np.uint8)), 'image of 299 bytes'),
    'image of 0 bytes': (_image(data=np.zeros(0, np.uint8)), 'image of 0 bytes'),
    'image 11x10': (_image(width=11), 'image is 11x10'),
    'image mono8': (_image(encoding='mono8'), "'mono8'"),
    'image rows of 0 bytes': (_image(step=0), 'rows of 0 bytes'),
    'empty state': (_label(state=np.zeros(0)), 'state of 0 values'),
    'NaN state': (_label(state=np.array([np.nan, 1.0, 2.0])), 'non-finite state'),
    'state of 5 values': (_label(state=np.ones(5)), 'state of 5 values'),
}


@pytest.mark.parametrize('name', sorted(BAD_CONTENT))
def test_bad_message_content_is_refused_naming_where(capsys, tmp_path: Path, name: str) -> None:
    edit, expected = BAD_CONTENT[name]
    bag = fuzz_inputs.small_bag('room', tmp_path / 'b', edit=edit)
    rc, _, err = run(capsys, 'train', str(bag), '--out', str(tmp_path / 'm.npz'), *fuzz_inputs.TRAIN_ARGS)
    assert refused_in_one_line(rc, err) and expected in err and str(bag) in err, err
    assert 'episode' in err or 'stamp' in err
    assert not (tmp_path / 'm.npz').exists()


def test_a_topic_of_another_type_is_refused(capsys, tmp_path: Path, room_bag: Path) -> None:
    from ppsr_ros.bagio import bag_info

    camera = next(t for t in bag_info(room_bag).topics if t.endswith('image_raw'))
    gt = 'ppsr_msgs/msg/GroundTruth'
    store = fuzz_inputs.typestore()

    def as_label(topic: str, msgtype: str, msg: object) -> object:
        if msgtype != 'sensor_msgs/msg/Image':
            return msg
        header = store.types['std_msgs/msg/Header'](msg.header.stamp, '')  # type: ignore[attr-defined]
        return bytes(store.serialize_cdr(store.types[gt](header, 0, 0, np.zeros(3), False), gt))

    bag = fuzz_inputs.small_bag('room', tmp_path / 'b', edit=as_label, retype={camera: gt})
    rc, _, err = run(capsys, 'train', str(bag), '--out', str(tmp_path / 'm.npz'), *fuzz_inputs.TRAIN_ARGS)
    assert refused_in_one_line(rc, err) and f'{camera} is of type {gt}' in err, err


def test_a_recovered_bag_keeps_its_custom_data(tmp_path: Path, room_bag: Path) -> None:
    from ppsr_ros.bagio import bag_info, check_bag, recover_bag

    bag = _copy(room_bag, tmp_path / 'b')
    recorded = bag_info(bag).custom
    assert recorded['world'] == 'room' and recorded['layout'] == 'paper'
    (bag / 'metadata.yaml').unlink()  # as after a SIGKILL
    file = fuzz_inputs.mcap_of(bag)
    fuzz_inputs.truncate(file, file.stat().st_size // 2)
    with pytest.raises(BagError, match='missing'):
        bag_info(bag)
    info = recover_bag(bag)
    assert info.custom == recorded
    assert check_bag(bag).message_count == info.message_count > 0


# -- models -------------------------------------------------------------------------------------------
@FUZZ
@given(where=st.floats(0.0, 1.0, exclude_max=True), bit=st.integers(0, 7))
def test_a_model_with_a_flipped_bit_is_refused_or_the_same(capsys, tmp_path: Path, model: Path, where: float,
                                                           bit: int) -> None:
    damaged = tmp_path / 'm.npz'
    shutil.copy(model, damaged)
    fuzz_inputs.flip(damaged, int(where * damaged.stat().st_size), bit)
    rc, out, err = run(capsys, 'info', str(damaged))
    assert refused_in_one_line(rc, err) or (rc == 0 and out.replace(str(damaged), str(model))
                                            == run(capsys, 'info', str(model))[1]), err


def _npy(header: str) -> bytes:
    """A version 1.0 .npy file of three float64 zeros whose header dict is ``header`` (CRC-valid in a zip)."""
    h = header.encode('latin1')
    h += b' ' * ((64 - (10 + len(h) + 1) % 64) % 64) + b'\n'
    return b'\x93NUMPY\x01\x00' + len(h).to_bytes(2, 'little') + h + np.zeros(3).tobytes()


@pytest.mark.parametrize('damage', ['unclosed header', 'encrypted flag'])
def test_a_model_whose_array_header_or_member_flags_are_damaged_is_refused(capsys, tmp_path: Path,
                                                                           damage: str) -> None:
    """What two flipped bits the fuzzing above found: numpy's header parser raising tokenize's error, and
    zipfile taking a member for an encrypted one (RuntimeError); both were an internal error."""
    whole = "{'descr': '<f8', 'fortran_order': False, 'shape': (3,), }"
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, 'w') as z:
        z.writestr('meta.npy', _npy(whole[:-1] if damage == 'unclosed header' else whole))
    raw = bytearray(buf.getvalue())
    if damage == 'encrypted flag':
        raw[6] |= 1  # the local header's general-purpose flags
        raw[raw.rfind(b'PK\x01\x02') + 8] |= 1  # and the central directory's
    bad = tmp_path / 'm.npz'
    bad.write_bytes(bytes(raw))
    with pytest.raises(ModelError, match='damaged'):
        load_model(bad)
    rc, _, err = run(capsys, 'info', str(bad))
    assert refused_in_one_line(rc, err), err


_META_FIELDS = ['world', 'layout', 'obs_dim', 'n_actions', 'dim', 'k', 'method', ('bandwidths', 'test'),
                ('bandwidths', 'history'), ('bandwidths', 'observation'), ('policy', 'neighbours'),
                ('policy', 'gamma'), ('policy', 'allowed'), ('policy', 'n_actions'), ('policy', 'state'),
                ('policy', 'converged'), ('policy', 'tolerance'), ('policy', 'explore'), ('policy', 'revisit'),
                ('policy', 'revisit_radius')]


@FUZZ
@given(field=st.sampled_from(_META_FIELDS), value=_VALUES)
@example(field=('bandwidths', 'observation'), value=1.3407807929942597e+154)  # its square overflowed
@example(field=('bandwidths', 'history'), value=1e-200)  # its square is 0
@example(field=('policy', 'revisit_radius'), value=2**1100)  # a JSON integer past float's range
def test_an_edited_model_is_refused_or_usable(tmp_path: Path, model: Path, field: object, value: object) -> None:
    """One meta field set to any value (the stored id updated, so only the checks can tell): a ModelError,
    or a model whose policy acts within its allowed actions."""
    from ppsr_ros.model import PsrModel

    base = load_model(model)
    meta = json.loads(json.dumps(base.meta))
    keys = field if isinstance(field, tuple) else (field,)
    target = meta
    for k in keys[:-1]:
        target = target[k]
    target[keys[-1]] = value
    path = tmp_path / 'edit.npz'
    meta['model_id'] = PsrModel(meta, base.arrays).model_id
    with open(path, 'wb') as f:
        np.savez_compressed(f, meta=np.array(json.dumps(meta)), **base.arrays)
    try:
        with alarm(30):
            edited = load_model(path)
    except ModelError as exc:
        assert '\n' not in str(exc) and str(path) in str(exc)
        return
    policy = edited.policy()
    tracker = edited.make_tracker()
    tracker.start(np.full((4, edited.meta['obs_dim']), 0.5))
    visits = Visits()  # the memory too, so that a revisit rule and radius are acted on (twice: a revisit)
    for _ in range(2):
        actions, values = policy.act(tracker.states(), episodes=np.arange(4), step=3, visits=visits)
        assert set(actions.tolist()) <= set(edited.meta['policy']['allowed']) and np.isfinite(values).all()


_SELECTION_FIELDS = ['plan_traces', 'plan_steps', ('selection', 'episodes'), ('selection', 'screen'),
                     ('selection', 'settings'), *(('selection', 'settings', k) for k in BestSettings().record())]


@settings(max_examples=300, deadline=None)
@given(field=st.sampled_from(_SELECTION_FIELDS), value=_VALUES | st.lists(_VALUES, max_size=3))
@example(field=('selection', 'settings', 'gammas'), value=[0.5, 1])
@example(field=('selection', 'settings', 'revisits'), value=[])
@example(field=('selection', 'settings', 'max_revisit_radius'), value=2**1100)  # past float's range
@example(field=('selection', 'screen'), value=2**1100)
def test_a_selection_record_is_refused_or_read_as_valid_settings(field: tuple | str, value: object) -> None:
    """The ``best`` selection record an oracle is planned from (:meth:`BestSettings.from_record`), one field set
    to any value: a one-line ValueError naming it, or settings every value of which the protocol can run, which
    read back the same from their own record."""
    policy = {'plan_traces': 3000, 'plan_steps': 4,
              'selection': {'episodes': 20, 'screen': 0.2, 'settings': BestSettings().record()}}
    keys = field if isinstance(field, tuple) else (field,)
    target = policy
    for k in keys[:-1]:
        target = target[k]
    target[keys[-1]] = value
    try:
        got = BestSettings.from_record(policy)
    except ValueError as exc:
        assert '\n' not in str(exc) and ('selection' in str(exc) or keys[-1] in str(exc)), str(exc)
        return
    assert min(got.traces, got.steps, got.select_episodes, got.max_neighbours, *got.neighbours) >= 1
    assert 0 < got.screen <= 1 and all(0 < g < 1 for g in (*got.gammas, got.max_gamma))
    assert all(0 <= e <= 1 for e in (*got.explores, got.max_explore)) and isinstance(got.grow, bool)
    assert set(got.revisits) <= {'same', 'next'} and set(got.rewards) <= {'paper', 'scaled'}
    assert all(math.isfinite(r) and r >= 0 for r in (*got.revisit_radii, got.max_revisit_radius))
    assert got.rewards and got.revisits and got.revisit_radii and got.explores
    again = {'plan_traces': got.traces, 'plan_steps': got.steps,
             'selection': {'episodes': got.select_episodes, 'screen': got.screen, 'settings': got.record()}}
    assert BestSettings.from_record(json.loads(json.dumps(again))) == got


def test_a_damaged_zip_member_is_refused(tmp_path: Path, model: Path) -> None:
    damaged = tmp_path / 'm.npz'
    fuzz_inputs.damage_zip_member(model, 'J.npy', damaged)
    with pytest.raises(ModelError, match=r"damaged or not a ppsr_ros model file \(member 'J'"):
        load_model(damaged)


def test_a_history_projection_is_trained_shown_and_kept(capsys, tmp_path: Path, room_bag: Path) -> None:
    """``ppsr train --history-components R``: the model has R axes, says so, and ``ppsr info`` shows them."""
    out = tmp_path / 'p.npz'
    rc, text, _ = run(capsys, 'train', str(room_bag), '--out', str(out), '--history-components', '12',
                      *fuzz_inputs.MODEL_TRAIN_ARGS)
    assert rc == 0 and 'history observations projected on 12 principal axes' in text
    assert load_model(out).arrays['hist_projection'].shape == (300, 12)
    rc, text, _ = run(capsys, 'info', str(out))
    assert rc == 0 and 'history observations projected on 12 principal axes' in text
    rc, _, err = run(capsys, 'train', str(room_bag), '--out', str(out), '--history-components', '300',
                     *fuzz_inputs.MODEL_TRAIN_ARGS)
    assert refused_in_one_line(rc, err) and 'history_components must be in 1..299' in err, err


@pytest.mark.parametrize('damage', ['dropped', 'fewer axes', 'as many axes as values', 'a vector', 'another size'])
def test_a_history_projection_that_does_not_fit_is_refused(tmp_path: Path, projected_room_model: Path,
                                                           damage: str) -> None:
    from ppsr_ros.model import PsrModel

    base = load_model(projected_room_model)
    arrays = dict(base.arrays)
    p = arrays['hist_projection']
    if damage == 'dropped':
        del arrays['hist_projection']
    else:
        arrays['hist_projection'] = {'fewer axes': p[:, :19], 'as many axes as values': np.eye(300),
                                     'a vector': p[:, 0], 'another size': p[:299]}[damage]
    meta = json.loads(json.dumps(base.meta))
    meta['model_id'] = PsrModel(meta, arrays).model_id
    path = tmp_path / 'edit.npz'
    with open(path, 'wb') as f:
        np.savez_compressed(f, meta=np.array(json.dumps(meta)), **arrays)
    want = {'dropped': r'hist_centres has shape \(\d+, 60\), expected \(\d+, 900\)',
            'fewer axes': r'hist_centres has shape \(\d+, 60\), expected \(\d+, 57\)',
            'as many axes as values': 'hist_projection has 300 axes, expected 1..299',
            'a vector': 'hist_projection has 300 axes, expected 1..299',
            'another size': r'hist_projection has shape \(299, 20\), expected \(300, 20\)'}[damage]
    with pytest.raises(ModelError, match=want):
        load_model(path)


# -- command-line values ------------------------------------------------------------------------------
#: option -> (lowest valid value, highest valid value, integer?)
RANGES = {
    ('train', '--dim'): (1, math.inf, True), ('train', '--k'): (1, math.inf, True),
    ('train', '--traces'): (0, math.inf, True), ('train', '--m'): (1, math.inf, True),
    ('train', '--iters'): (0, math.inf, True), ('train', '--seed'): (0, 2**32 - 1, True),
    ('train', '--history-components'): (0, math.inf, True),
    ('train', '--neighbours'): (1, math.inf, True), ('train', '--plan-traces'): (1, math.inf, True),
    ('train', '--gamma'): (0.0, 1.0, False), ('train', '--explore'): (0.0, 1.0, False),
    ('evaluate', '--episodes'): (1, math.inf, True),
    ('evaluate', '--max-steps'): (1, math.inf, True), ('evaluate', '--seed'): (0, 2**32 - 1, True),
    ('record', '--episodes'): (1, math.inf, True), ('record', '--split-bytes'): (0, math.inf, True),
    ('record', '--rate'): (0.0, math.inf, False), ('record', '--noise'): (0.0, math.inf, False),
}
_REQUIRED = {'train': ['BAG', '--method', 'ppsr', '--out', 'm.npz'], 'evaluate': ['M.npz'],
             'record': ['--world', 'room', '--out', 'x']}


@settings(max_examples=200, deadline=None)
@given(option=st.sampled_from(sorted(RANGES)),
       text=st.one_of(st.integers(-2**70, 2**70).map(str), st.floats(allow_nan=True, allow_infinity=True).map(repr),
                      st.text(max_size=8)))
def test_a_command_line_value_is_refused_or_inside_its_range(option: tuple[str, str], text: str) -> None:
    command, flag = option
    argv = [command, *_REQUIRED[command], f'{flag}={text}']
    if command == 'record' and flag != '--episodes':
        argv += ['--episodes', '1']
    try:
        args = build_parser().parse_args(argv)
    except UsageError as exc:
        assert '\n' not in str(exc) and flag in str(exc)
        return
    low, high, integer = RANGES[option]
    value = getattr(args, flag[2:].replace('-', '_'))
    assert math.isfinite(value) and low <= value <= high and (not integer or isinstance(value, int))
    if flag == '--gamma':
        assert 0.0 < value < 1.0
    if flag == '--explore':
        assert value < 1.0


@pytest.mark.parametrize('argv, expected', [
    (['train', 'BAG', '--method', 'ppsr', '--out', 'm', '--gamma', '1.5'], 'argument --gamma: must be a finite'),
    (['evaluate', 'M', '--episodes', '0'], 'argument --episodes: must be >= 1, got 0'),
    (['record', '--world', 'room', '--out', 'x', '--traces', '2', '--namespace', 'bad name!'],
     "'bad name!' is not a ROS namespace"),
])
def test_usage_errors_are_one_line_with_status_2(capsys, argv: list[str], expected: str) -> None:
    rc, _, err = run(capsys, *argv)
    assert rc == 2 and refused_in_one_line(rc, err) and expected in err, err


def test_an_output_below_a_regular_file_is_refused(capsys, tmp_path: Path, room_bag: Path, model: Path) -> None:
    blocker = tmp_path / 'file'
    blocker.write_text('x')
    for argv in (['train', str(room_bag), '--out', str(blocker / 'm.npz'), *fuzz_inputs.TRAIN_ARGS],
                 ['evaluate', str(model), *fuzz_inputs.EVAL_ARGS, '--json', str(blocker / 'r.json')],
                 ['record', '--world', 'room', '--traces', '1', '--out', str(blocker / 'bag')]):
        rc, _, err = run(capsys, *argv)
        assert rc == 2 and refused_in_one_line(rc, err) and f'{blocker} is a file, not a folder' in err, err


def test_an_unexpected_failure_is_one_line_unless_debug(capsys, monkeypatch: pytest.MonkeyPatch,
                                                        room_bag: Path) -> None:
    import ppsr_ros.bagio

    def boom(*args: object, **kwargs: object) -> None:
        raise RuntimeError('simulated bug')

    monkeypatch.setattr(ppsr_ros.bagio, 'check_bag', boom)
    rc, _, err = run(capsys, 'info', str(room_bag))
    assert rc == 70 and err.count('\n') == 1 and err.startswith('internal error: RuntimeError: simulated bug'), err
    with pytest.raises(RuntimeError, match='simulated bug'):
        main(['--debug', 'info', str(room_bag)])
