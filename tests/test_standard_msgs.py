"""What rviz and Foxglove draw: the simulators' true pose (``geometry_msgs/PoseStamped``), the room's walls and
goal (``visualization_msgs/MarkerArray``, latched) and the runtime's decoded pose
(``geometry_msgs/PoseWithCovarianceStamped``), checked against the ground truth (README: Nodes)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import spin_until

pytestmark = [pytest.mark.topic]


def _yaw(q: Any) -> float:
    return 2.0 * math.atan2(q.z, q.w)


def test_room_pose_markers_and_estimate(small_room_model: Path, executor, processes) -> None:
    import rclpy
    from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
    from ppsr_msgs.msg import Action, Belief, GroundTruth
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from visualization_msgs.msg import MarkerArray

    from ppsr_ros.qos import RELIABLE

    ns = '/std_msgs'
    processes.start('room_sim', '--ros-args', '-r', f'__ns:={ns}', '-p', 'frame_id:=room')
    probe = rclpy.create_node('std_probe', context=executor.context)
    executor.add_node(probe)
    got: dict[str, list] = {'pose': [], 'gt': [], 'estimate': [], 'action': [], 'belief': []}
    probe.create_subscription(PoseStamped, f'{ns}/pose', got['pose'].append, RELIABLE)
    probe.create_subscription(GroundTruth, f'{ns}/ground_truth', got['gt'].append, RELIABLE)
    probe.create_subscription(PoseWithCovarianceStamped, f'{ns}/pose_estimate', got['estimate'].append, RELIABLE)
    probe.create_subscription(Action, f'{ns}/action', got['action'].append, RELIABLE)
    probe.create_subscription(Belief, f'{ns}/belief', got['belief'].append, RELIABLE)
    # the walls are latched: a subscriber that comes after they were published still gets them
    assert spin_until(executor, lambda: ('room_sim', ns) in probe.get_node_names_and_namespaces(), 60.0)
    markers: list = []
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    probe.create_subscription(MarkerArray, f'{ns}/markers', markers.append, latched)
    assert spin_until(executor, lambda: markers, 60.0), 'no latched markers'
    by_text = {m.text: m for m in markers[0].markers}
    assert set(by_text) == {'north', 'east', 'south_w', 'south_e', 'west', 'obstacle', 'goal'}
    assert all(m.header.frame_id == 'room' for m in by_text.values())
    north = by_text['north']  # the paper layout's goal wall is blue, along y = 45
    assert (north.color.b, north.color.r, north.pose.position.y, north.scale.x) == (1.0, 0.0, 45.0, 45.0)

    runtime = processes.start('belief_runtime', '--ros-args', '-r', f'__ns:={ns}', '-p', f'model:={small_room_model}',
                    '-p', 'max_steps:=15', '-p', 'wait_for_subscribers:=2')  # the sim and this probe
    stamp = lambda m: (m.header.stamp.sec, m.header.stamp.nanosec)  # noqa: E731

    def matched() -> int:  # estimates whose action and belief this probe also has (discovery may lose the first)
        have = {stamp(a) for a in got['action']} & {stamp(b) for b in got['belief']}
        return sum(stamp(e) in have for e in got['estimate'])

    def truths() -> int:  # poses whose ground truth (another topic, the same stamp) has come too
        have = {stamp(g) for g in got['gt']}
        return sum(stamp(p) in have for p in got['pose'])

    def acted() -> bool:  # each estimate's action has come too (another topic: it can be a message behind)
        actions = {stamp(a) for a in got['action']}
        return bool(actions) and all(stamp(e) in actions for e in got['estimate'] if stamp(e) >= min(actions))

    # wait for all three at once: under load one topic's latest message lags another's (a run under two busy
    # loops saw 19 poses with their truth when 20 estimates had come)
    assert spin_until(executor, lambda: matched() >= 20 and truths() >= 20 and acted(), 120.0), \
        ({k: len(v) for k, v in got.items()}, processes.log(runtime))

    # the true pose is the ground truth's state, with the same stamp
    truth = {(g.header.stamp.sec, g.header.stamp.nanosec): g for g in got['gt']}
    for p in got['pose']:
        g = truth.get((p.header.stamp.sec, p.header.stamp.nanosec))
        if g is None:
            continue
        assert p.header.frame_id == 'room'
        assert (p.pose.position.x, p.pose.position.y) == pytest.approx(tuple(g.state[:2]), abs=1e-9)
        assert math.remainder(_yaw(p.pose.orientation) - g.state[2], 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    assert sum((p.header.stamp.sec, p.header.stamp.nanosec) in truth for p in got['pose']) >= 20

    # an estimate per action, stamped with it, in the simulator's frame, with a covariance over x, y and yaw
    first = min(stamp(a) for a in got['action'])
    actions = {stamp(a) for a in got['action']}
    est = got['estimate']
    assert all(stamp(e) in actions for e in est if stamp(e) >= first)
    assert all(e.header.frame_id == 'room' for e in est)
    cov = np.array([e.pose.covariance for e in est]).reshape(-1, 6, 6)
    assert (cov[:, [0, 1, 5], [0, 1, 5]] >= 0).all() and (cov[:, [0, 1], [0, 1]] > 0).any()
    assert np.all(np.delete(cov.reshape(len(est), 36), [0, 7, 35], axis=1) == 0)
    # and it is the model's decoder on the belief of that step (its quality: tests/test_pose.py)
    from ppsr_ros.model import load_model

    decoder = load_model(small_room_model).pose_decoder()
    beliefs = {(b.header.stamp.sec, b.header.stamp.nanosec): b.state for b in got['belief']}
    checked = 0
    for e in est:
        state = beliefs.get((e.header.stamp.sec, e.header.stamp.nanosec))
        if state is None:
            continue
        mean, var = decoder.decode(np.asarray(state))
        assert (e.pose.pose.position.x, e.pose.pose.position.y) == pytest.approx(tuple(mean[0, :2]), abs=1e-9)
        assert math.remainder(_yaw(e.pose.pose.orientation) - mean[0, 2], 2 * math.pi) == pytest.approx(0, abs=1e-9)
        assert cov_of(e)[[0, 7, 35]] == pytest.approx(var[0], abs=1e-12)
        checked += 1
    assert checked >= 20

    # the rviz2 config and the Foxglove layout name topics the running nodes publish, with the types they draw
    import json

    import yaml
    from conftest import REPO

    graph = {name.replace(ns, '/room', 1): types for name, types in probe.get_topic_names_and_types()}
    rviz = yaml.safe_load((REPO / 'config' / 'viz' / 'room.rviz').read_text())
    kinds = {'MarkerArray': 'visualization_msgs/msg/MarkerArray', 'Pose': 'geometry_msgs/msg/PoseStamped',
             'PoseWithCovariance': 'geometry_msgs/msg/PoseWithCovarianceStamped', 'Image': 'sensor_msgs/msg/Image'}
    shown = [(d['Class'].split('/')[-1], d['Topic']['Value']) for d in rviz['Visualization Manager']['Displays']
             if 'Topic' in d]
    assert len(shown) == 4 and all(kinds[kind] in graph.get(topic, []) for kind, topic in shown), (shown, graph)
    fox = json.loads((REPO / 'config' / 'viz' / 'room.foxglove.json').read_text())['configById']
    topics = [*fox['3D!room']['topics'], fox['Image!camera']['imageMode']['imageTopic']]
    assert all(t in graph for t in topics), (topics, sorted(graph))


def cov_of(msg: Any) -> np.ndarray:
    return np.asarray(msg.pose.covariance)
