"""ppsr_msgs: live messages cross processes over Fast DDS, and the bag side decodes the live bytes."""

from __future__ import annotations

import math
import sys
import textwrap

import numpy as np
import pytest
from conftest import REPO, spin_until

pytestmark = pytest.mark.node

PUBLISHER = textwrap.dedent('''
    import sys, rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from ppsr_msgs.msg import Action, Belief
    rclpy.init()
    node = rclpy.create_node('probe_publisher')
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pa = node.create_publisher(Action, 'probe/action', qos)
    pb = node.create_publisher(Belief, 'probe/belief', qos)
    try:
        i = 0
        while rclpy.ok():
            a = Action(episode=7, step=i, index=i % 6)
            a.header.frame_id = 'probe'
            pa.publish(a)
            pb.publish(Belief(episode=7, step=i, state=[0.5, -1.25, float(i)], action=3, value=-2.5,
                              model_id='m1'))
            i += 1
            rclpy.spin_once(node, timeout_sec=0.05)
    except Exception:
        pass
    finally:
        rclpy.try_shutdown()
''')


@pytest.mark.topic
def test_action_and_belief_cross_processes(executor, processes) -> None:
    from ppsr_msgs.msg import Action, Belief
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    node = __import__('rclpy').create_node('probe_listener', context=executor.context)
    executor.add_node(node)
    got_a: list = []
    got_b: list = []
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(Action, 'probe/action', got_a.append, qos)
    node.create_subscription(Belief, 'probe/belief', got_b.append, qos)
    proc = processes.start(sys.executable, '-c', PUBLISHER)
    assert spin_until(executor, lambda: len(got_a) >= 3 and len(got_b) >= 3, timeout=20.0), \
        processes.log(proc)
    a, b = got_a[-1], got_b[-1]
    assert (a.episode, a.index, a.header.frame_id) == (7, a.step % 6, 'probe')
    assert b.episode == 7 and b.action == 3 and b.value == -2.5 and b.model_id == 'm1'
    assert list(b.state) == [0.5, -1.25, float(b.step)]
    assert processes.stop(proc) in (0, -2)


def _samples():
    from ppsr_msgs.msg import Action, Belief, GroundTruth, TactilePressures

    a = Action(episode=3, step=4, index=5)
    a.header.stamp.sec, a.header.stamp.nanosec, a.header.frame_id = 12, 345, 'cam'
    b = Belief(episode=1, step=2, state=[1.0, -2.0, 3.5], action=4, value=-7.25, model_id='abc')
    g = GroundTruth(episode=9, step=10, state=[1.5, 2.5, -0.25], collided=True)
    t = TactilePressures(episode=2, step=1, pressures=[0.25, 0.5, 0.75], fingers=1, taxels_per_finger=3)
    return [('Action', a), ('Belief', b), ('GroundTruth', g), ('TactilePressures', t)]


def _fields_equal(live, bag) -> None:
    for name in live.get_fields_and_field_types():
        lv, bv = getattr(live, name), getattr(bag, name)
        if hasattr(lv, 'get_fields_and_field_types'):
            _fields_equal(lv, bv)
        elif isinstance(bv, np.ndarray):
            assert np.allclose(np.asarray(lv, dtype=float), bv), name
        elif isinstance(lv, float):
            assert math.isclose(lv, bv), name
        else:
            assert lv == bv, name


def test_rclpy_bytes_decode_with_rosbags_from_msg_defs() -> None:
    from rclpy.serialization import deserialize_message, serialize_message

    from ppsr_ros.interfaces import typestore

    store = typestore(str(REPO / 'msg_defs' / 'ppsr_msgs' / 'msg'))
    for name, msg in _samples():
        raw = serialize_message(msg)
        decoded = store.deserialize_cdr(raw, f'ppsr_msgs/msg/{name}')
        _fields_equal(msg, decoded)
        # and back: the bag side's bytes are what rclpy reads
        again = deserialize_message(bytes(store.serialize_cdr(decoded, f'ppsr_msgs/msg/{name}')), type(msg))
        assert again == msg, name


def test_type_hashes_match_rosidl() -> None:
    """The typestore built from msg_defs gives the RIHS01 hash that rosidl generated at build time."""
    import json
    from pathlib import Path

    import ppsr_msgs

    from ppsr_ros.interfaces import typestore

    share = Path(sys.prefix) / 'share' / 'ppsr_msgs' / 'msg'
    assert share.is_dir(), f'ppsr_msgs is not installed into {sys.prefix} ({ppsr_msgs.__file__})'
    store = typestore(str(REPO / 'msg_defs' / 'ppsr_msgs' / 'msg'))
    for name in ('Action', 'Belief', 'GroundTruth', 'TactilePressures'):
        hashes = json.loads((share / f'{name}.json').read_text())['type_hashes']
        rosidl = next(h['hash_string'] for h in hashes if h['type_name'] == f'ppsr_msgs/msg/{name}')
        assert store.hash_rihs01(f'ppsr_msgs/msg/{name}') == rosidl, name
