"""Malformed input at every boundary of the ``ppsr`` commands, each run as a real process.

    python scripts/fuzz_inputs.py [--seed 0] [--per-class 12] [--json results/fuzz.json]

Builds small valid inputs (a room bag and a pen bag of 20 episodes cut from ``bags/``, a small
model with a policy), damages them class by class (truncated and bit-flipped MCAP files, hostile
``metadata.yaml``, wrong message types and sizes, non-finite values, damaged and edited model
files, out-of-range command-line values) and runs ``ppsr info | train | evaluate | recover`` on
each as a subprocess with a deadline. Every outcome is sorted into one of:

``refused``   non-zero exit, one line on stderr starting with ``error:``, no traceback;
``accepted``  exit 0 with exactly the output of the undamaged input (the damage hit nothing used);
``messy``     non-zero exit with a reason, but not in one ``error:`` line (e.g. argparse's usage + error);
``traceback`` a Python traceback on stderr, or ``internal error:`` (what ``ppsr`` prints for an exception it
              did not expect);
``silent``    exit 0 with output other than the undamaged input's (bad input used without a word);
``hang``      still running at the deadline;
``crash``     killed by a signal.

Prints one row per input class and the totals. The case builders are also used by
``tests/test_fuzz.py`` (in-process, with hypothesis choosing the damage).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import subprocess
import sys
import tempfile
import zipfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from ppsr_ros.bagio import BagWriter, bag_info  # noqa: E402
from ppsr_ros.interfaces import typestore  # noqa: E402

ANY = '*'  # a reference that accepts any output of a zero exit
#: the sample bag of each world under bags/
SAMPLE_BAGS = {'room': 'room_paper', 'pen': 'pen'}
OUTCOMES = ('refused', 'accepted', 'messy', 'traceback', 'silent', 'hang', 'crash')
MAGIC = b'\x89MCAP0\r\n'


# -- small valid inputs -----------------------------------------------------------------------------
def copy_bag(src: Path, dst: Path, episodes: int = 20, edit: Callable[[str, str, object], object] | None = None,
             retype: dict[str, str] | None = None) -> Path:
    """The first ``episodes`` episodes of ``src`` written to ``dst``; ``edit(topic, type, msg)`` may change a
    decoded message (return it, None to drop it, or bytes to write as they are); ``retype`` declares a topic
    as another type."""
    from mcap.reader import make_reader

    store = typestore()
    info = bag_info(src)
    retype = retype or {}
    decoded = []
    for f in info.files:
        with open(src / f, 'rb') as stream:
            for schema, channel, message in make_reader(stream).iter_messages(log_time_order=True):
                decoded.append((channel.topic, schema.name, message.log_time,
                                store.deserialize_cdr(message.data, schema.name)))
    # images carry no episode: keep those stamped no later than the last kept label
    last = max(_stamp(m) for _, _, _, m in decoded if hasattr(m, 'state') and m.episode < episodes)
    custom = {k: v for k, v in info.custom.items() if k != 'writer'} | {'episodes': str(episodes)}
    with BagWriter(dst, chunk_bytes=20000, custom=custom) as w:
        for t in info.topics.values():
            w.add_topic(t.name, retype.get(t.name, t.type), qos=t.qos)
        for topic, msgtype, log_time, msg in decoded:
            if (msg.episode >= episodes) if hasattr(msg, 'episode') else _stamp(msg) > last:
                continue
            out = edit(topic, msgtype, msg) if edit else msg
            if out is None:
                continue
            w.write(topic, log_time, out if isinstance(out, bytes) else bytes(store.serialize_cdr(out, msgtype)))
    return dst


def _stamp(msg: object) -> int:
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec  # type: ignore[attr-defined]


def small_bag(world: str, dst: Path, **kw: object) -> Path:
    """A valid bag of 20 episodes of ``world`` (``room`` or ``pen``) cut from the sample bags."""
    return copy_bag(ROOT / 'bags' / SAMPLE_BAGS[world], dst, **kw)  # type: ignore[arg-type]


TRAIN_ARGS = ['--method', 'spectral', '--dim', '3', '--basis', '60', '--obs-centres', '12', '--no-plan',
              '--quiet', '--force']
MODEL_TRAIN_ARGS = ['--method', 'spectral', '--dim', '3', '--basis', '60', '--obs-centres', '12',
                    '--protocol', 'paper', '--plan-traces', '200', '--quiet', '--force']
EVAL_ARGS = ['--episodes', '20', '--max-steps', '15', '--optimum-starts', '4']


# -- running ----------------------------------------------------------------------------------------
@dataclass
class Result:
    outcome: str
    rc: int | None
    stderr: str
    stdout: str


def ppsr(args: list[str], timeout: float = 120.0, cwd: Path | None = None) -> Result:
    """Run ``ppsr`` as a process; the outcome is filled in by :func:`classify`."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')
    try:
        out = subprocess.run([sys.executable, '-m', 'ppsr_ros.cli', *args], capture_output=True, text=True,
                             timeout=timeout, env=env, cwd=cwd)
    except subprocess.TimeoutExpired as exc:
        return Result('hang', None, str(exc.stderr or ''), str(exc.stdout or ''))
    return Result('', out.returncode, out.stderr, out.stdout)


def normalise(text: str) -> str:
    """Output without the parts that change from run to run (times, paths of the temporary files)."""
    text = re.sub(r'\d+\.\d+ s\b', 'T s', text)
    text = re.sub(r'\(\d+\.\d+/s\)', '', text)
    return re.sub(r'/tmp/\S+', '<path>', text)  # the damaged copy's path and the original's


def classify(result: Result, reference: str | None, must_say: str = '') -> str:
    """Sort one run into :data:`OUTCOMES` (``reference``: the undamaged input's normalised stdout; ``must_say``:
    words that make a zero exit an accepted one)."""
    if result.outcome == 'hang':
        return 'hang'
    if result.rc is not None and result.rc < 0:
        return 'crash'
    if 'Traceback (most recent call last)' in result.stderr:
        return 'traceback'
    if result.rc == 0:
        if must_say and must_say in result.stdout:
            return 'accepted'
        return 'accepted' if reference == ANY or normalise(result.stdout) == reference else 'silent'
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    if any(line.startswith('internal error:') for line in lines):
        return 'traceback'
    return 'refused' if len(lines) == 1 and lines[0].startswith('error: ') else 'messy'


# -- damage -----------------------------------------------------------------------------------------
def truncate(file: Path, offset: int) -> None:
    data = file.read_bytes()
    file.write_bytes(data[:offset])


def flip(file: Path, offset: int, bit: int) -> None:
    data = bytearray(file.read_bytes())
    data[offset] ^= 1 << bit
    file.write_bytes(bytes(data))


def mcap_of(bag: Path) -> Path:
    return bag / sorted(p.name for p in bag.glob('*.mcap'))[0]


HOSTILE_YAML = {
    'alias bomb': 'a: &a ["x","x","x","x","x","x","x","x","x"]\n' + ''.join(
        f'{c}: &{c} [{",".join(["*" + p] * 9)}]\n' for p, c in zip('abcdefgh', 'bcdefghi', strict=True))
    + 'rosbag2_bagfile_information: {custom_data: {world: *i}}\n',
    'not yaml': 'rosbag2_bagfile_information: [unclosed\n',
    'a list': '- 1\n- 2\n',
    'empty': '',
    'binary': '\x00\x01\x02\xff',
    'python tag': 'rosbag2_bagfile_information: !!python/object/apply:os.system ["echo hi"]\n',
}


def yaml_edits(meta: dict) -> Iterator[tuple[str, dict]]:
    """Structurally wrong ``metadata.yaml`` documents (edits of a valid one)."""
    import copy

    info = meta['rosbag2_bagfile_information']
    for key in ('topics_with_message_count', 'relative_file_paths', 'starting_time', 'duration', 'message_count'):
        m = copy.deepcopy(meta)
        del m['rosbag2_bagfile_information'][key]
        yield f'no {key}', m
    for key, value in (('message_count', 'many'), ('message_count', -5), ('starting_time', 'now'),
                       ('relative_file_paths', ['../../etc/passwd']), ('relative_file_paths', 'x.mcap'),
                       ('topics_with_message_count', [{'topic_metadata': 7}]), ('version', 99),
                       ('duration', {'nanoseconds': -10}), ('relative_file_paths', [])):
        m = copy.deepcopy(meta)
        m['rosbag2_bagfile_information'][key] = value
        yield f'{key} = {value!r}', m
    m = copy.deepcopy(meta)
    m['rosbag2_bagfile_information']['topics_with_message_count'][0]['topic_metadata']['type'] = 'no/msg/Such'
    yield 'unknown type', m
    m = copy.deepcopy(meta)
    m['rosbag2_bagfile_information']['custom_data'] = {'world': 'moon'}
    yield 'custom world moon', m
    del info


# -- the cases --------------------------------------------------------------------------------------
@dataclass
class Case:
    klass: str
    name: str
    args: list[str]
    reference: str | None = None   # normalised stdout of the undamaged input, when accepting is allowed
    must_say: str = ''             # or: accepted when the output says this (the input's problem, in words)


def build_cases(work: Path, rng: random.Random, per_class: int) -> Iterator[Case]:
    """Every case, built into ``work`` (each damaged input in its own folder)."""
    import shutil

    import yaml

    room = small_bag('room', work / 'room')
    pen = small_bag('pen', work / 'pen')
    ref_info = normalise(ppsr(['info', str(room)]).stdout)
    model = work / 'model.npz'
    made = ppsr(['train', str(room), '--out', str(model), *MODEL_TRAIN_ARGS])
    if made.rc != 0:
        raise SystemExit(f'cannot make the base model: {made.stderr.strip()}')
    ref_train = normalise(ppsr(['train', str(room), '--out', str(work / 'ref.npz'), *TRAIN_ARGS]).stdout)
    ref_model_info = normalise(ppsr(['info', str(model)]).stdout)
    ref_eval = normalise(ppsr(['evaluate', str(model), *EVAL_ARGS]).stdout)
    n = [0]

    def fresh(src: Path) -> Path:
        n[0] += 1
        dst = work / f'case{n[0]}'
        (shutil.copytree if src.is_dir() else shutil.copy)(src, dst)
        return dst

    def bag_cases(klass: str, bag: Path) -> Iterator[Case]:
        yield Case(klass, 'info', ['info', str(bag)], ref_info)
        yield Case(klass, 'train', ['train', str(bag), '--out', str(bag) + '.npz', *TRAIN_ARGS], ref_train)

    size = mcap_of(room).stat().st_size
    for offset in sorted(rng.sample(range(size), per_class)):
        bag = fresh(room)
        truncate(mcap_of(bag), offset)
        for c in bag_cases('mcap truncated', bag):
            yield Case(c.klass, f'{c.name} at {offset}', c.args)
            # recover on what is left: refused, or a bag that reads
        yield Case('recover', f'truncated at {offset}', ['recover', str(bag)], ANY)
        yield Case('recover', f'info after recovering at {offset}', ['info', str(bag)], ANY)
    for offset in sorted(rng.sample(range(size), per_class)):
        bag = fresh(room)
        flip(mcap_of(bag), offset, rng.randrange(8))
        for c in bag_cases('mcap bit flipped', bag):
            yield Case(c.klass, f'{c.name} at {offset}', c.args, c.reference)
    meta_text = (room / 'metadata.yaml').read_text()
    for name, text in HOSTILE_YAML.items():
        bag = fresh(room)
        (bag / 'metadata.yaml').write_text(text)
        for c in bag_cases('metadata.yaml hostile', bag):
            yield Case(c.klass, f'{c.name}: {name}', c.args)
    for name, doc in yaml_edits(yaml.safe_load(meta_text)):
        bag = fresh(room)
        (bag / 'metadata.yaml').write_text(yaml.safe_dump(doc))
        for c in bag_cases('metadata.yaml wrong fields', bag):
            # info describes a bag of an unknown world, saying so; train refuses it
            yield Case(c.klass, f'{c.name}: {name}', c.args, c.reference if name == 'unknown type' else None,
                       'does not know' if name == 'custom world moon' and c.name == 'info' else '')
    store = typestore()

    def content(name: str, world: str, edit: Callable | None = None, retype: dict | None = None) -> Iterator[Case]:
        bag = small_bag(world, work / f'content{n[0]}', edit=edit, retype=retype)
        n[0] += 1
        for c in bag_cases(f'{world} bag content', bag):  # info summarises a well-formed bag of bad content
            yield Case(c.klass, f'{c.name}: {name}', c.args, ANY if c.name == 'info' else None)

    image = 'sensor_msgs/msg/Image'

    def on_image(change: Callable[[object], object], every: int = 1) -> Callable:
        count = [0]

        def edit(topic: str, msgtype: str, msg: object) -> object:
            if msgtype != image:
                return msg
            count[0] += 1
            return change(msg) if count[0] % every == 0 else msg
        return edit

    def set_field(**values: object) -> Callable[[object], object]:
        def change(msg: object) -> object:
            for k, v in values.items():
                setattr(msg, k, v)
            return msg
        return change

    def on_step(suffix: str, step: int, **values: object) -> Callable:
        """Set ``values`` on the messages of type ``...suffix`` of this step of every episode."""
        def edit(topic: str, msgtype: str, msg: object) -> object:
            if msgtype.endswith(suffix) and getattr(msg, 'step', 0) == step:
                for k, v in values.items():
                    setattr(msg, k, v)
            return msg
        return edit

    def on_gt(**values: object) -> Callable:
        return on_step('GroundTruth', 3, **values)

    def on_action(**values: object) -> Callable:
        return on_step('Action', 2, **values)

    yield from content('images of 299 bytes', 'room', on_image(set_field(data=np.zeros(299, np.uint8)), 7))
    yield from content('images of 0 bytes', 'room', on_image(set_field(data=np.zeros(0, np.uint8)), 7))
    yield from content('images 11x10', 'room', on_image(set_field(width=11), 5))
    yield from content('images mono8', 'room', on_image(set_field(encoding='mono8'), 5))
    yield from content('image step 0 bytes', 'room', on_image(set_field(step=0), 5))
    yield from content('empty state[]', 'room', on_gt(state=np.zeros(0)))
    yield from content('NaN state', 'room', on_gt(state=np.array([np.nan, 1.0, 2.0])))
    yield from content('inf state', 'room', on_gt(state=np.array([1.0, np.inf, 2.0])))
    yield from content('state of 5 values', 'room', on_gt(state=np.ones(5)))
    yield from content('action index 7', 'room', on_action(index=7))
    yield from content('action index 255', 'room', on_action(index=255))
    yield from content('episode 2^32-1', 'room', on_gt(episode=2**32 - 1))
    def on_pressures(values: Callable[[object], object]) -> Callable:
        count = [0]

        def edit(topic: str, msgtype: str, msg: object) -> object:
            if msgtype.endswith('TactilePressures'):
                count[0] += 1
                if count[0] % 7 == 0:
                    msg.pressures = values(msg)  # type: ignore[attr-defined]
            return msg
        return edit

    yield from content('pressures NaN', 'pen', on_pressures(lambda m: np.full(len(m.pressures), np.nan, np.float32)))
    yield from content('pressures of 3 values', 'pen', on_pressures(lambda m: np.ones(3, np.float32)))
    gt_type = 'ppsr_msgs/msg/GroundTruth'

    def image_as_gt(topic: str, msgtype: str, msg: object) -> object:
        if msgtype == image:
            Header = store.types['std_msgs/msg/Header']
            gt = store.types[gt_type](Header(msg.header.stamp, ''), 0, 0, np.zeros(3), False)
            return bytes(store.serialize_cdr(gt, gt_type))
        return msg
    room_info = bag_info(room)
    camera = next(t for t in room_info.topics if t.endswith('image_raw'))
    yield from content('camera topic of type GroundTruth', 'room', image_as_gt, retype={camera: gt_type})

    def garbage_images(topic: str, msgtype: str, msg: object) -> object:
        if msgtype == image:
            return b'\x00\x01\x00\x00' + bytes(40)
        return msg
    yield from content('undecodable images', 'room', garbage_images)

    # -- models
    data = model.read_bytes()
    for offset in sorted(rng.sample(range(len(data)), 3 * per_class)):
        m = work / f'flip{offset}.npz'
        raw = bytearray(data)
        raw[offset] ^= 1 << rng.randrange(8)
        m.write_bytes(bytes(raw))
        yield Case('model bytes flipped', f'info at {offset}', ['info', str(m)], ref_model_info)
        yield Case('model bytes flipped', f'evaluate at {offset}', ['evaluate', str(m), *EVAL_ARGS], ref_eval)
    for offset in sorted(rng.sample(range(len(data)), per_class)):
        m = work / f'trunc{offset}.npz'
        m.write_bytes(data[:offset])
        yield Case('model truncated', f'info at {offset}', ['info', str(m)])
    for name, path in model_edits(model, work):
        yield Case('model edited', f'info: {name}', ['info', str(path)])
        yield Case('model edited', f'evaluate: {name}', ['evaluate', str(path), *EVAL_ARGS])

    # -- command-line values
    out = work / 'cli'
    out.mkdir()
    (out / 'file').write_text('x')
    bad_train = [['--dim', '0'], ['--dim', '-2'], ['--k', '-1'], ['--k', '0'], ['--traces', '-5'],
                 ['--basis', '-1'], ['--obs-centres', '-3'], ['--m', '0'], ['--iters', '-1'],
                 ['--weights', 'nan', 'nan', 'nan'], ['--weights', '-1', '1', '1'], ['--seed', '-1'],
                 ['--gamma', '1.5'], ['--gamma', '0'], ['--gamma', 'nan'], ['--neighbours', '0'],
                 ['--plan-traces', '0'], ['--plan-steps', '0'], ['--select-episodes', '0'], ['--dim', 'x'],
                 ['--dim', '100000']]
    for extra in bad_train:
        args = ['train', str(room), '--out', str(out / 'm.npz'), *[a for a in TRAIN_ARGS if a != '--no-plan'],
                *extra]
        if '--protocol' not in args and any(e.startswith(('--gamma', '--neighbours', '--plan', '--select'))
                                            for e in extra):
            args += ['--protocol', 'paper']
        yield Case('cli values', 'train ' + ' '.join(extra), args)
    yield Case('cli paths', 'train out below a file', ['train', str(room), '--out', str(out / 'file' / 'm.npz'),
                                                     *TRAIN_ARGS])
    yield Case('cli paths', 'train missing bag', ['train', str(out / 'nope'), '--out', str(out / 'n.npz'),
                                                  *TRAIN_ARGS])
    yield Case('cli paths', 'train a file as bag', ['train', str(out / 'file'), '--out', str(out / 'n.npz'),
                                                    *TRAIN_ARGS])
    yield Case('cli paths', 'train world pen on a room bag', ['train', str(room), '--world', 'pen', '--out',
                                                              str(out / 'n.npz'), *TRAIN_ARGS])
    for extra in (['--episodes', '0'], ['--episodes', '-3'], ['--seed', '-1'], ['--max-steps', '0'],
                  ['--optimum-starts', '-1'], ['--episodes', 'ten']):
        yield Case('cli values', 'evaluate ' + ' '.join(extra), ['evaluate', str(model), *EVAL_ARGS, *extra])
    yield Case('cli paths', 'evaluate json below a file', ['evaluate', str(model), *EVAL_ARGS, '--json',
                                                           str(out / 'file' / 'r.json')])
    yield Case('cli paths', 'evaluate figures below a file', ['evaluate', str(model), *EVAL_ARGS, '--figures',
                                                              str(out / 'file' / 'f')])
    yield Case('cli paths', 'evaluate a bag as model', ['evaluate', str(room), *EVAL_ARGS])
    yield Case('cli paths', 'evaluate pen model with layout swapped',
               ['evaluate', str(model), *EVAL_ARGS, '--layout', 'moon'])
    for extra in (['--traces', '0'], ['--traces', '-1'], ['--steps', '0'], ['--split-bytes', '-1'],
                  ['--split-seconds', '-1'], ['--rate', '-1'], ['--noise', 'nan'], ['--noise', '-1'],
                  ['--seed', '-1'], ['--namespace', 'bad name!']):
        yield Case('cli values', 'record ' + ' '.join(extra),
                   ['record', '--world', 'room', '--out', str(out / f'r{n[0]}'), '--traces', '2', *extra])
        n[0] += 1
    yield Case('cli paths', 'record out below a file', ['record', '--world', 'room', '--traces', '1', '--out',
                                                        str(out / 'file' / 'bag')])
    yield Case('cli paths', 'info of a model as a dir', ['info', str(out)])
    yield Case('cli paths', 'recover a file', ['recover', str(out / 'file')])
    del pen


def model_edits(model: Path, work: Path) -> Iterator[tuple[str, Path]]:
    """Model files with one edited meta field or array (the stored id updated, so only the checks can tell)."""
    from ppsr_ros.model import load_model

    base = load_model(model)

    def write(name: str, meta_change: Callable[[dict], None] | None = None,
              array_change: Callable[[dict], None] | None = None, keep_id: bool = False) -> tuple[str, Path]:
        import copy

        meta = copy.deepcopy(base.meta)
        arrays = {k: v.copy() for k, v in base.arrays.items()}
        if meta_change:
            meta_change(meta)
        if array_change:
            array_change(arrays)
        from ppsr_ros.model import PsrModel

        edited = PsrModel(meta, arrays)
        if not keep_id:
            try:
                meta['model_id'] = edited.model_id
            except Exception:  # noqa: BLE001 -- an edit the id cannot be computed for: none stored
                meta.pop('model_id', None)
        path = work / f'edit_{len(list(work.glob("edit_*")))}.npz'
        with open(path, 'wb') as f:
            np.savez_compressed(f, meta=np.array(json.dumps(meta)), **arrays)
        return name, path

    def setp(*keys: str, value: object) -> Callable[[dict], None]:
        def change(meta: dict) -> None:
            d = meta
            for k in keys[:-1]:
                d = d[k]
            d[keys[-1]] = value
        return change

    yield write('world moon', setp('world', value='moon'))
    yield write('world pen', setp('world', value='pen'))
    yield write('layout moon', setp('layout', value='moon'))
    yield write('bandwidth 0', setp('bandwidths', 'observation', value=0.0))
    yield write('bandwidth -1', setp('bandwidths', 'history', value=-1.0))
    yield write('bandwidth NaN', setp('bandwidths', 'test', value=float('nan')))
    yield write('bandwidth string', setp('bandwidths', 'test', value='wide'))
    yield write('neighbours 0', setp('policy', 'neighbours', value=0))
    yield write('neighbours -4', setp('policy', 'neighbours', value=-4))
    yield write('neighbours 1e9', setp('policy', 'neighbours', value=10**9))
    yield write('gamma 1.5', setp('policy', 'gamma', value=1.5))
    yield write('gamma NaN', setp('policy', 'gamma', value=float('nan')))
    yield write('allowed [9]', setp('policy', 'allowed', value=[9]))
    yield write('allowed [-1]', setp('policy', 'allowed', value=[-1]))
    yield write('allowed []', setp('policy', 'allowed', value=[]))
    yield write('state moon', setp('policy', 'state', value='moon'))
    yield write('dim "3"', setp('dim', value='3'))
    yield write('k 0', setp('k', value=0))
    yield write('obs_dim 299', setp('obs_dim', value=299))
    yield write('n_actions 9', setp('n_actions', value=9))
    yield write('meta a list', lambda m: m.clear())
    yield write('policy a string', setp('policy', value='greedy'))
    yield write('NaN in J', array_change=lambda a: a['J'].__setitem__((0, 0), np.nan))
    yield write('J transposed', array_change=lambda a: a.__setitem__('J', a['J'].T.copy()))
    yield write('plan_actions 7', array_change=lambda a: a['plan_actions'].__setitem__(0, 7))
    yield write('plan_actions float', array_change=lambda a: a.__setitem__('plan_actions', a['plan_actions'] * 1.0))
    yield write('no operators', array_change=lambda a: a.pop('operators'))
    yield write('object array', array_change=lambda a: a.__setitem__('J', a['J'].astype(np.complex128)))
    yield write('id not updated', array_change=lambda a: a['J'].__setitem__((0, 0), 2.0), keep_id=True)
    # a damaged member of the zip: inflate fails
    path = work / 'zipdamage.npz'
    damage_zip_member(model, 'J.npy', path)
    yield 'damaged zip member', path


def damage_zip_member(archive: Path, member: str, out: Path) -> None:
    """``archive`` with 8 bytes of ``member``'s compressed data overwritten, written to ``out``."""
    import struct

    raw = bytearray(archive.read_bytes())
    with zipfile.ZipFile(archive) as z:
        offset = z.getinfo(member).header_offset
    name_len, extra_len = struct.unpack_from('<HH', raw, offset + 26)  # the local header's own lengths
    start = offset + 30 + name_len + extra_len + 10
    raw[start:start + 8] = b'\xff' * 8
    out.write_bytes(bytes(raw))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--per-class', type=int, default=12, help='damaged offsets per byte-level class (12)')
    parser.add_argument('--json', default='', help='write every outcome here')
    parser.add_argument('--show', type=int, default=3, help='examples to print per bad outcome (3)')
    parser.add_argument('--only', nargs='*', default=[], help='run only the input classes that contain one of these')
    args = parser.parse_args()
    rng = random.Random(args.seed)
    table: dict[str, dict[str, int]] = {}
    examples: dict[str, list[str]] = {}
    rows = []
    with tempfile.TemporaryDirectory(prefix='ppsr-fuzz-') as tmp:
        for case in build_cases(Path(tmp), rng, args.per_class):
            if args.only and not any(part in case.klass for part in args.only):
                continue
            result = ppsr(case.args, timeout=120.0)
            outcome = classify(result, case.reference, case.must_say)
            table.setdefault(case.klass, dict.fromkeys(OUTCOMES, 0))[outcome] += 1
            last = (result.stderr.strip().splitlines() or [''])[-1]
            rows.append({'class': case.klass, 'case': case.name, 'outcome': outcome, 'rc': result.rc,
                         'message': last})
            if outcome not in ('refused', 'accepted'):
                examples.setdefault(outcome, []).append(f'{case.klass} / {case.name}: {last[:160]}')
            print(f'{outcome:9s} {case.klass} / {case.name}: {last[:140]}', flush=True)
    print()
    print(f'| input class | cases | {" | ".join(OUTCOMES)} |')
    print('|---|---:|' + '---:|' * len(OUTCOMES))
    total = dict.fromkeys(OUTCOMES, 0)
    for klass, counts in table.items():
        print(f'| {klass} | {sum(counts.values())} | ' + ' | '.join(str(counts[o]) for o in OUTCOMES) + ' |')
        for o in OUTCOMES:
            total[o] += counts[o]
    print(f'| **all** | {sum(total.values())} | ' + ' | '.join(str(total[o]) for o in OUTCOMES) + ' |')
    for outcome, lines in examples.items():
        print(f'\n{outcome}:')
        for line in lines[:args.show]:
            print(f'  {line}')
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({'table': table, 'cases': rows}, indent=1) + '\n')
    bad = sum(total[o] for o in ('messy', 'traceback', 'silent', 'hang', 'crash'))
    return 1 if bad else 0


if __name__ == '__main__':
    raise SystemExit(main())
