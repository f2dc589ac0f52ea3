"""Every node's parameters through rclpy's parameter services from another process: described with their
ranges, refused when set at run time (read-only: nothing is applied after start), and a bad value at start
refused in one line."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import spin_until

pytestmark = [pytest.mark.topic]

#: executable -> (node name, extra arguments, a parameter with a range, its lowest valid value)
NODES = {
    'room_sim': ('room_sim', [], 'noise', 0.0),
    'pen_sim': ('pen_sim', [], 'noise', 0.0),
    'explorer': ('explorer', [], 'n_actions', 1),
    'recorder': ('recorder', ['-p', 'output:={tmp}/bag'], 'flush_period', 0.001),
    'belief_runtime': ('belief_runtime', ['-p', 'model:={model}'], 'observation_timeout', 0.001),
}


def _call(executor, future, timeout: float = 30.0):  # noqa: ANN001, ANN202
    assert spin_until(executor, future.done, timeout), 'no answer from the parameter service'
    return future.result()


@pytest.mark.parametrize('exe', sorted(NODES))
def test_parameters_are_described_ranged_and_read_only(exe: str, executor, processes, tmp_path: Path,
                                                       small_room_model: Path) -> None:
    import rclpy
    from rcl_interfaces.msg import ParameterType
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    name, extra, ranged, low = NODES[exe]
    ns = f'/params_{exe}'
    args = [a.format(tmp=tmp_path, model=small_room_model) for a in extra]
    proc = processes.start(exe, '--ros-args', '-r', f'__ns:={ns}', *args)
    node = rclpy.create_node(f'probe_{exe}', context=executor.context)
    executor.add_node(node)
    client = AsyncParameterClient(node, f'{ns}/{name}')
    assert spin_until(executor, lambda: client.services_are_ready() or proc.poll() is not None, 60.0)
    assert proc.poll() is None, processes.log(proc)

    names = _call(executor, client.list_parameters()).result.names
    own = [n for n in names if n != 'use_sim_time' and not n.startswith('qos_overrides')]
    descriptors = _call(executor, client.describe_parameters(own)).descriptors
    for d in descriptors:
        assert d.description, f'{exe}: {d.name} has no description'
        assert d.read_only, f'{exe}: {d.name} is not read-only'
    by_name = {d.name: d for d in descriptors}
    d = by_name[ranged]
    ranges = d.integer_range if d.type == ParameterType.PARAMETER_INTEGER else d.floating_point_range
    assert ranges and ranges[0].from_value == low, (exe, ranged, ranges)

    # a change at run time is refused with a reason (in range or not), and the value stays
    before = _call(executor, client.get_parameters([ranged])).values[0]
    for value in (low, -5):
        value = float(value) if isinstance(low, float) else int(value)
        result = _call(executor, client.set_parameters([Parameter(ranged, value=value)])).results[0]
        assert not result.successful and 'read-only' in result.reason, (exe, result)
    after = _call(executor, client.get_parameters([ranged])).values[0]
    assert after == before


@pytest.mark.parametrize('exe, args, expected', [
    ('room_sim', ['-p', 'noise:=-1.0'], 'parameter noise: '),
    ('room_sim', ['-p', 'layout:=moon'], 'parameter layout must be one of paper, swapped'),
    ('explorer', ['-p', 'n_actions:=300'], 'parameter n_actions: '),
    ('explorer', ['-p', 'rate:=5'], 'parameter rate: '),  # an integer where a number with a point is expected
    ('recorder', ['-p', 'output:=/tmp/x', '-p', 'flush_period:=3.0'], 'parameter flush_period: '),
    ('belief_runtime', ['-p', 'model:=/nonexistent.npz', '-p', 'max_steps:=0'], 'parameter max_steps: '),
])
def test_a_bad_value_at_start_is_refused_in_one_line(exe: str, args: list[str], expected: str, processes) -> None:
    proc = processes.start(exe, '--ros-args', '-r', f'__ns:=/bad_{exe}', *args)
    assert proc.wait(timeout=60) != 0
    lines = [line for line in processes.log(proc).splitlines() if line.strip()]
    assert len(lines) == 1 and expected in lines[0] and 'Traceback' not in lines[0], lines
