"""Bags without ROS: bad input, traces against the world's ground truth, the ppsr commands."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO

from ppsr_ros.bagio import BagWriter, bag_info, read_messages, recover_bag
from ppsr_ros.errors import BagError
from ppsr_ros.interfaces import typestore
from ppsr_ros.traces import load_episodes, make_traces
from sim_nodes.pen import PenWorld
from sim_nodes.room import RoomWorld

ROOM_BAG = REPO / 'bags' / 'room_paper'
SWAPPED_BAG = REPO / 'bags' / 'room_swapped'
PEN_BAG = REPO / 'bags' / 'pen'


def _gt_bytes(step: int) -> bytes:
    store = typestore()
    GroundTruth = store.types['ppsr_msgs/msg/GroundTruth']
    Header = store.types['std_msgs/msg/Header']
    Time = store.types['builtin_interfaces/msg/Time']
    msg = GroundTruth(Header(Time(1, step), 'x'), 0, step, np.array([1.0, 2.0, 3.0]), False)
    return bytes(store.serialize_cdr(msg, 'ppsr_msgs/msg/GroundTruth'))


def _small_bag(path: Path, n: int = 200) -> Path:
    with BagWriter(path, chunk_bytes=2000) as w:
        w.add_topic('/t/ground_truth', 'ppsr_msgs/msg/GroundTruth')
        for i in range(n):
            w.write('/t/ground_truth', 1_000_000 + i, _gt_bytes(i))
    return path


def test_writer_refuses_an_existing_path(tmp_path: Path) -> None:
    bag = _small_bag(tmp_path / 'b')
    before = sorted(p.name for p in bag.iterdir())
    with pytest.raises(BagError, match='exists; refusing to overwrite'):
        BagWriter(bag)
    assert sorted(p.name for p in bag.iterdir()) == before


def test_truncated_mcap_names_the_file(tmp_path: Path) -> None:
    bag = _small_bag(tmp_path / 'b')
    file = bag / bag_info(bag).files[0]
    data = file.read_bytes()
    file.write_bytes(data[: len(data) // 2])
    with pytest.raises(BagError, match=rf'{file.name}: truncated MCAP file'):
        list(read_messages(bag))
    # recover keeps what is intact and the bag reads again, the original kept aside
    info = recover_bag(bag)
    assert 0 < info.message_count < 200
    assert (bag / (file.name + '.orig')).is_file()
    steps = [int(m.step) for _, _, _, m in read_messages(bag)]
    assert steps == list(range(len(steps)))


def test_corrupted_mcap_names_the_file(tmp_path: Path) -> None:
    bag = _small_bag(tmp_path / 'b')
    file = bag / bag_info(bag).files[0]
    data = bytearray(file.read_bytes())
    data[40:400] = b'\xff' * 360
    file.write_bytes(bytes(data))
    with pytest.raises(BagError, match=rf'{file.name}'):
        list(read_messages(bag))
    bad_magic = tmp_path / 'c'
    shutil.copytree(bag, bad_magic)
    (bad_magic / file.name).write_bytes(b'not an mcap file at all')
    with pytest.raises(BagError, match='not an MCAP file'):
        list(read_messages(bad_magic))


def test_not_a_bag_and_missing_files(tmp_path: Path) -> None:
    with pytest.raises(BagError, match='not a bag directory'):
        bag_info(tmp_path / 'nope')
    bag = _small_bag(tmp_path / 'b')
    (bag / bag_info(bag).files[0]).unlink()
    with pytest.raises(BagError, match='listed in metadata.yaml but missing'):
        bag_info(bag)


def test_bag_without_the_needed_topics_lists_what_it_has(tmp_path: Path) -> None:
    bag = _small_bag(tmp_path / 'b')
    with pytest.raises(BagError, match=r"no 'action' topic for the room world; the bag has: /t/ground_truth"):
        load_episodes([bag], 'room')
    with pytest.raises(BagError, match='a bag of the pen world, not of the room world'):
        load_episodes([PEN_BAG], 'room')


def test_room_traces_equal_what_the_world_produces() -> None:
    """Replay each recorded episode from its step-0 label: images and poses must be the bag's."""
    world = RoomWorld('paper')
    episodes, report = load_episodes([ROOM_BAG], 'room')
    assert report.problems == [] and len(episodes) == 250 and report.steps == 5000
    for ep in episodes[:60]:
        pose = ep.states[:1]
        assert np.allclose(world.render(pose).reshape(-1) / 255.0, ep.observations[0])
        for t, a in enumerate(ep.actions, start=1):
            pose, bump = world.step(pose, np.array([a]))
            assert np.allclose(pose, ep.states[t:t + 1], atol=1e-12), (ep.episode, t)
            assert bump[0] == ep.collided[t]
            assert np.array_equal(np.rint(ep.observations[t] * 255), world.render(pose).reshape(-1))
    traces = make_traces(episodes, 7)
    assert len(traces) == 250 * (20 - 7 + 1)
    # each window is the episode's own steps: o_t then (a_{t+1}, o_{t+1}) ...
    ep = episodes[3]
    k = np.flatnonzero(traces.episode == ep.episode)[5]
    s = traces.start[k]
    assert np.array_equal(traces.actions[k], ep.actions[s:s + 7])
    assert np.array_equal(traces.observations[k], ep.observations[s:s + 8])
    assert np.array_equal(traces.states[k], ep.states[s:s + 8])


def test_swapped_and_pen_bags_match_their_worlds() -> None:
    world = RoomWorld('swapped')
    episodes, _ = load_episodes([SWAPPED_BAG], 'room')
    for ep in episodes[:20]:
        assert np.array_equal(np.rint(ep.observations * 255), world.render(ep.states).reshape(len(ep.states), -1))
    pen = PenWorld()
    episodes, _ = load_episodes([PEN_BAG], 'pen')
    for ep in episodes[:40]:
        angle = ep.states[:1, 0]
        for t, a in enumerate(ep.actions, start=1):
            angle, _ = pen.step(angle, np.array([a]))
            assert angle[0] == pytest.approx(ep.states[t, 0], abs=1e-12)
        # pressures are the noisy readings of the true angle (noise 0.02)
        resid = ep.observations - pen.pressures(ep.states[:, 0])
        assert np.abs(resid).max() < 0.15 and 0.01 < resid.std() < 0.03


def test_gaps_are_cut_and_reported(tmp_path: Path) -> None:
    """Drop one label from a copy of the sample bag: that episode is cut at the gap."""
    from rosbags.highlevel import AnyReader

    src, dst = ROOM_BAG, tmp_path / 'gappy'
    store = typestore()
    with AnyReader([src], default_typestore=store) as reader, BagWriter(dst) as writer:
        for c in reader.connections:
            writer.add_topic(c.topic, c.msgtype)
        for conn, t, raw in reader.messages():
            if conn.topic.endswith('ground_truth'):
                m = reader.deserialize(raw, conn.msgtype)
                if m.episode == 5 and m.step == 12:
                    continue
            writer.write(conn.topic, t, bytes(raw))
    episodes, report = load_episodes([dst], 'room')
    ep5 = next(e for e in episodes if e.episode == 5)
    assert len(ep5.actions) == 11
    assert report.problems == [f'{dst}: episode 5: gap: step 12 missing; kept 11 steps']


def _ppsr(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, '-m', 'ppsr_ros.cli', *args], capture_output=True, text=True, timeout=60)


def test_ppsr_info_and_errors(tmp_path: Path) -> None:
    out = _ppsr('info', str(ROOM_BAG))
    assert out.returncode == 0
    assert '/room/camera/image_raw' in out.stdout and '5250' in out.stdout
    bad = _ppsr('info', str(tmp_path / 'missing'))
    assert bad.returncode != 0 and bad.stderr.count('\n') == 1 and 'missing' in bad.stderr
    empty = tmp_path / 'empty'
    empty.mkdir()
    bad = _ppsr('recover', str(empty))
    assert bad.returncode != 0 and 'no .mcap files' in bad.stderr


def test_writer_splits_by_duration_and_both_readers_see_every_file(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    bag = tmp_path / 'split'
    with BagWriter(bag, max_file_seconds=1.0) as w:
        w.add_topic('/t/ground_truth', 'ppsr_msgs/msg/GroundTruth')
        for i in range(50):
            w.write('/t/ground_truth', 10**9 + i * 100_000_000, _gt_bytes(i))  # 0.1 s apart: 5 s
    info = bag_info(bag)
    assert len(info.files) == 5 and info.message_count == 50
    assert [int(m.step) for _, _, _, m in read_messages(bag)] == list(range(50))
    total = 0
    for name in info.files:
        with open(bag / name, 'rb') as f:
            summary = make_reader(f).get_summary()
            assert summary is not None and summary.statistics.message_count == 10
            assert {c.compression for c in summary.chunk_indexes} == {'zstd'}
            total += summary.statistics.message_count
    assert total == 50


@pytest.mark.parametrize('compression', ['zstd', 'lz4', ''])
def test_fast_mcap_writer_writes_the_bytes_the_mcap_library_writes(compression: str) -> None:
    """The recorder's MCAP writer against ``mcap.writer.Writer`` as the reference: same calls, same file.

    Two interleaved channels with out-of-order log times, a schema and a channel registered after
    messages, a flush in the middle and many small chunks: every record (chunks, message indexes,
    chunk indexes, statistics, summary offsets, CRCs) must come out byte for byte the same.
    """
    import io

    from mcap.writer import CompressionType, Writer

    from ppsr_ros.mcap_writer import McapWriter

    def fill(w: Writer | McapWriter) -> bytes:
        w.start(profile='ros2', library='test')
        s1 = w.register_schema('a/msg/A', 'ros2msg', b'int32 x')
        c1 = w.register_channel('/a', 'cdr', s1, {'k': 'v'})
        c2 = w.register_channel('/b', 'cdr', s1)
        for i in range(3000):
            if i == 1200:
                w.flush()
            if i == 2000:
                s2 = w.register_schema('b/msg/B', 'ros2msg', b'string s' * 500)  # larger than a chunk
                c3 = w.register_channel('/c', 'cdr', s2)
            channel = c3 if i >= 2000 and i % 7 == 0 else (c1 if i % 3 else c2)
            w.add_message(channel, 1000 + 7 * i - i % 5, bytes([i % 256]) * (i % 400), 5 + i, sequence=i)
        w.finish()
        return stream.getvalue()

    kind = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4, '': CompressionType.NONE}[compression]
    stream = io.BytesIO()
    reference = fill(Writer(stream, chunk_size=1 << 12, compression=kind))
    stream = io.BytesIO()
    ours = fill(McapWriter(stream, chunk_bytes=1 << 12, compression=compression))
    assert len(reference) > 100_000
    assert ours == reference


def test_a_bag_written_by_the_library_writer_is_the_same_bag(tmp_path: Path) -> None:
    """``BagWriter(writer='library')`` (``mcap.writer.Writer`` behind it) and the default fast writer: the same
    calls give the same files byte for byte and the same ``metadata.yaml`` counts and times."""
    import yaml

    def write(kind: str) -> Path:
        out = tmp_path / kind
        with BagWriter(out, chunk_bytes=1 << 12, max_file_bytes=30_000, custom={'world': 'room'}, file_stem='bag',
                       writer=kind) as w:
            w.add_topic('/a', 'std_msgs/msg/String')
            for i in range(2000):
                if i == 700:
                    w.flush()
                w.write('/a', 10_000 + 3 * i - i % 4, bytes([0, 1, 0, 0, 4, 0, 0, 0]) + b'abc\x00', 7 + i)
        return out

    fast, library = write('fast'), write('library')
    assert bag_info(fast).files == bag_info(library).files and len(bag_info(fast).files) > 1
    for name in bag_info(fast).files:
        assert (fast / name).read_bytes() == (library / name).read_bytes(), name
    meta = [yaml.safe_load((p / 'metadata.yaml').read_text())['rosbag2_bagfile_information'] for p in (fast, library)]
    for m in meta:
        m.pop('relative_file_paths', None)
    assert [(f['duration'], f['starting_time'], f['message_count']) for f in meta[0]['files']] == \
        [(f['duration'], f['starting_time'], f['message_count']) for f in meta[1]['files']]
    with pytest.raises(BagError, match='unknown MCAP writer'):
        BagWriter(tmp_path / 'x', writer='other')
