"""The recorder as a separate process: round trip through two independent readers, crash recovery."""

from __future__ import annotations

import signal
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import spin_until, wait_for

pytestmark = [pytest.mark.topic]

NS = '/rec_test'


def _publishers(node):
    from ppsr_msgs.msg import Action, GroundTruth
    from sensor_msgs.msg import Image

    from ppsr_ros.qos import RELIABLE, SENSOR

    return {
        f'{NS}/camera/image_raw': (node.create_publisher(Image, f'{NS}/camera/image_raw', RELIABLE), Image),
        f'{NS}/ground_truth': (node.create_publisher(GroundTruth, f'{NS}/ground_truth', RELIABLE), GroundTruth),
        f'{NS}/action': (node.create_publisher(Action, f'{NS}/action', RELIABLE), Action),
        f'{NS}/sensor_image': (node.create_publisher(Image, f'{NS}/sensor_image', SENSOR), Image),
    }


def _make(cls, i: int, t0: int):
    from ppsr_ros.node_util import time_from_ns

    msg = cls()
    msg.header.stamp = time_from_ns(t0 + i * 1000)
    if cls.__name__ == 'Image':
        msg.height = msg.width = 10
        msg.encoding, msg.step = 'rgb8', 30
        msg.data = ((np.arange(300) + i) % 256).astype(np.uint8).tobytes()
    elif cls.__name__ == 'GroundTruth':
        msg.episode, msg.step, msg.state = 1, i, [float(i), 2.0, -0.5]
    else:
        msg.episode, msg.step, msg.index = 1, i, i % 6
    return msg


def _start_recorder(processes, bag: Path, *extra: str):
    topics = "['camera/image_raw', 'ground_truth', 'action', 'sensor_image']"
    return processes.start('recorder', '--ros-args', '-r', f'__ns:={NS}', '-p', f'output:={bag}',
                           '-p', f'topics:={topics}', *extra)


def _wait_matched(executor, pubs, proc, processes) -> None:
    ok = spin_until(executor, lambda: all(p.get_subscription_count() >= 1 for p, _ in pubs.values())
                    or proc.poll() is not None, timeout=20.0)
    assert ok and proc.poll() is None, processes.log(proc)


def _read_rosbags(bag: Path) -> dict[str, list]:
    from rosbags.highlevel import AnyReader

    from ppsr_ros.interfaces import typestore

    out: dict[str, list] = {}
    with AnyReader([bag], default_typestore=typestore()) as reader:
        for conn, _, raw in reader.messages():
            out.setdefault(conn.topic, []).append((conn.msgtype, reader.deserialize(raw, conn.msgtype)))
    return out


def _read_mcap(bag: Path) -> dict[str, list]:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from ppsr_ros.bagio import bag_info

    out: dict[str, list] = {}
    for file in (bag / f for f in bag_info(bag).files):  # metadata order: _10 after _9
        with open(file, 'rb') as f:
            for schema, channel, _, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
                out.setdefault(channel.topic, []).append((schema.name, msg))
    return out


def test_round_trip_through_two_readers(executor, processes, tmp_path: Path) -> None:
    import rclpy

    node = rclpy.create_node('rec_pub', context=executor.context)
    executor.add_node(node)
    pubs = _publishers(node)
    bag = tmp_path / 'bag'
    # small split size: several files, each a valid MCAP
    proc = _start_recorder(processes, bag, '-p', 'max_file_bytes:=4000', '-p', 'chunk_bytes:=1000')
    _wait_matched(executor, pubs, proc, processes)
    t0 = time.time_ns()
    sent: dict[str, list] = {t: [] for t in pubs}
    sent_at: dict[str, list] = {t: [] for t in pubs}  # wall clock just before and after each publish
    for i in range(150):
        for topic, (pub, cls) in pubs.items():
            if topic.endswith('sensor_image') and i >= 20:
                continue
            msg = _make(cls, i, t0)
            before = time.time_ns()
            pub.publish(msg)
            sent_at[topic].append((before, time.time_ns()))
            sent[topic].append(msg)
        executor.spin_once(timeout_sec=0.0)
        time.sleep(0.002)
    spin_until(executor, lambda: False, timeout=1.0)
    assert processes.stop(proc, signal.SIGINT) == 0, processes.log(proc)
    assert 'recorder stopped' in processes.log(proc)
    assert len(list(bag.glob('*.mcap'))) > 1

    from ppsr_ros.bagio import bag_info

    info = bag_info(bag)
    for readers in (_read_rosbags(bag), _read_mcap(bag)):
        for topic in (f'{NS}/camera/image_raw', f'{NS}/ground_truth', f'{NS}/action'):
            got = readers[topic]
            assert len(got) == len(sent[topic]) == info.topics[topic].count, topic
            for (msgtype, g), s in zip(got, sent[topic], strict=True):
                assert msgtype == f'{type(s).__module__.split(".")[0]}/msg/{type(s).__name__}'
                assert (g.header.stamp.sec, g.header.stamp.nanosec) == (s.header.stamp.sec, s.header.stamp.nanosec)
                if hasattr(s, 'data'):
                    assert bytes(g.data) == bytes(s.data) and g.encoding == 'rgb8'
                else:
                    assert g.step == s.step and g.episode == s.episode
        # the sensor-data publisher (best effort) was matched and recorded too
        assert len(readers[f'{NS}/sensor_image']) >= 15
    # publish time = the sender's DDS stamp, taken inside publish(); log time = when the recorder's
    # DDS reader received it: after the send, and well before the recorder stopped
    from mcap.reader import make_reader

    times: dict[str, list] = {}
    for file in (bag / f for f in info.files):
        with open(file, 'rb') as f:
            for _, channel, record in make_reader(f).iter_messages(log_time_order=False):
                times.setdefault(channel.topic, []).append((record.publish_time, record.log_time))
    for topic in (f'{NS}/camera/image_raw', f'{NS}/ground_truth', f'{NS}/action'):
        for (published, logged), (before, after) in zip(times[topic], sent_at[topic], strict=True):
            assert before <= published <= after, topic
            assert published < logged < after + 1_000_000_000, topic


def test_sigkill_then_recover_keeps_all_but_the_last_second(executor, processes, tmp_path: Path) -> None:
    import rclpy

    from ppsr_ros.bagio import bag_info, read_messages, recover_bag
    from ppsr_ros.errors import BagError

    node = rclpy.create_node('rec_pub_kill', context=executor.context)
    executor.add_node(node)
    pubs = _publishers(node)
    pub, cls = pubs[f'{NS}/ground_truth']
    bag = tmp_path / 'killed'
    proc = _start_recorder(processes, bag, '-p', 'flush_period:=0.5')
    _wait_matched(executor, pubs, proc, processes)
    sent_at: list[tuple[float, int]] = []
    t0 = time.time_ns()
    i = 0
    # the condition, not a time: at least 250 messages sent more than a second ago (with the cores
    # busy 3 s of publishing once gave only 179)
    while sum(t <= time.monotonic() - 1.0 for t, _ in sent_at[:300]) < 250:
        pub.publish(_make(cls, i, t0))
        sent_at.append((time.monotonic(), i))
        i += 1
        executor.spin_once(timeout_sec=0.0)
        time.sleep(0.005)
    killed_at = time.monotonic()
    proc.send_signal(signal.SIGKILL)
    assert wait_for(lambda: proc.poll() is not None, 5.0)
    with pytest.raises(BagError, match='metadata.yaml: missing.*ppsr recover'):
        bag_info(bag)
    info = recover_bag(bag)
    must_have = {k for t, k in sent_at if t <= killed_at - 1.0}
    assert len(must_have) > 200
    steps = {int(m.step) for topic, _, _, m in read_messages(bag) if topic.endswith('ground_truth')}
    assert must_have <= steps, sorted(must_have - steps)[:10]
    assert info.topics[f'{NS}/ground_truth'].count == len(steps)
    # and the second reader agrees
    assert len(_read_mcap(bag)[f'{NS}/ground_truth']) == len(steps)


def test_existing_output_is_refused_and_left_alone(processes, tmp_path: Path) -> None:
    bag = tmp_path / 'exists'
    bag.mkdir()
    (bag / 'keep.txt').write_text('precious')
    proc = _start_recorder(processes, bag)
    assert wait_for(lambda: proc.poll() is not None, 20.0)
    assert proc.returncode != 0
    assert 'refusing to overwrite' in processes.log(proc)
    assert sorted(p.name for p in bag.iterdir()) == ['keep.txt']
