"""``/diagnostics`` from the running nodes, with levels that change when bad input arrives (README: Nodes)."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import spin_until

pytestmark = [pytest.mark.topic]
NS = '/diag'


def test_every_node_reports_and_warns_when_bad_input_arrives(small_room_model: Path, executor, processes,
                                                              tmp_path: Path) -> None:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from ppsr_msgs.msg import Action
    from sensor_msgs.msg import Image

    from ppsr_ros.qos import RELIABLE, SENSOR

    node = rclpy.create_node('diag_probe', context=executor.context)
    executor.add_node(node)
    statuses: dict[str, list] = {}

    def on_diag(msg: DiagnosticArray) -> None:
        for s in msg.status:
            statuses.setdefault(s.name, []).append(s)

    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 50)
    bad_action = node.create_publisher(Action, f'{NS}/action', RELIABLE)
    bad_image = node.create_publisher(Image, f'{NS}/camera/image_raw', SENSOR)
    processes.start('room_sim', '--ros-args', '-r', f'__ns:={NS}')
    processes.start('recorder', '--ros-args', '-r', f'__ns:={NS}', '-p', f'output:={tmp_path / "bag"}',
                    '-p', "topics:=['action', 'ground_truth']")
    processes.start('belief_runtime', '--ros-args', '-r', f'__ns:={NS}', '-p', f'model:={small_room_model}',
                    '-p', 'episodes:=100000', '-p', 'max_steps:=5')
    names = [f'{NS}/room_sim', f'{NS}/recorder', f'{NS}/belief_runtime']

    def seen(name: str, level: bytes, key: str = '') -> bool:
        return any(s.level == level and (not key or key in s.message) for s in statuses.get(name, []))

    assert spin_until(executor, lambda: all(seen(n, DiagnosticStatus.OK) for n in names), timeout=120.0), \
        {n: [(s.level, s.message) for s in v][-3:] for n, v in statuses.items()}
    values = {kv.key: kv.value for kv in statuses[f'{NS}/recorder'][-1].values}
    assert f'counts.{NS}/action' in values and f'gaps.{NS}/action' in values
    assert spin_until(executor, lambda: bad_action.get_subscription_count() >= 2
                      and bad_image.get_subscription_count() >= 1, timeout=60.0)

    # an action of an episode that does not exist: the simulator rejects it and says so
    def send_bad() -> bool:
        bad_action.publish(Action(episode=10**9, step=1, index=0))
        bad_image.publish(Image(height=1, width=1, encoding='rgb8', step=3, data=bytes(3)))  # a 1x1 image
        return seen(f'{NS}/room_sim', DiagnosticStatus.WARN, 'rejected') and \
            seen(f'{NS}/belief_runtime', DiagnosticStatus.WARN, 'rejected.')

    assert spin_until(executor, send_bad, timeout=60.0), \
        {n: [(s.level, s.message) for s in v][-3:] for n, v in statuses.items()}
    # and OK again once the bad input stops (a status after the warning: the level is about what rose)
    count = {n: len(statuses[n]) for n in names[::2]}
    assert spin_until(executor, lambda: all(any(s.level == DiagnosticStatus.OK for s in statuses[n][count[n]:])
                                            for n in names[::2]), timeout=60.0)
