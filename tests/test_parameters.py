"""Every node's parameters through rclpy's parameter services from another process: started from its
parameter file (``config/<exe>.yaml``, which must list exactly what the node declares, with its defaults),
described with their ranges, refused when set at run time (read-only: nothing is applied after start), and
a bad value at start refused in one line."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from conftest import REPO, await_answer, spin_until

pytestmark = [pytest.mark.topic]

#: parameters without a default (declared by type; unset has a meaning), so not in the parameter files
NO_DEFAULT = {'start_states', 'custom_data'}
#: executable -> (node name, extra arguments, a parameter with a range, its lowest valid value)
NODES = {
    'room_sim': ('room_sim', [], 'noise', 0.0),
    'pen_sim': ('pen_sim', [], 'noise', 0.0),
    'explorer': ('explorer', [], 'n_actions', 1),
    'recorder': ('recorder', ['-p', 'output:={tmp}/bag'], 'flush_period', 0.001),
    'belief_runtime': ('belief_runtime', ['-p', 'model:={model}'], 'observation_timeout', 0.001),
}


def _call(executor, send):  # noqa: ANN001, ANN202
    # list, get, describe and a refused set may be repeated: sent again every 10 s without an answer
    return await_answer(executor, send, 'the parameter service', resend_after=10.0)


@pytest.mark.parametrize('exe', sorted(NODES))
def test_parameters_are_described_ranged_and_read_only(exe: str, executor, processes, tmp_path: Path,
                                                       small_room_model: Path) -> None:
    import rclpy
    from rcl_interfaces.msg import ParameterType
    from rclpy.parameter import Parameter, parameter_value_to_python
    from rclpy.parameter_client import AsyncParameterClient

    name, extra, ranged, low = NODES[exe]
    ns = f'/params_{exe}'
    args = [a.format(tmp=tmp_path, model=small_room_model) for a in extra]
    params_file = REPO / 'config' / f'{exe}.yaml'
    proc = processes.start(exe, '--ros-args', '-r', f'__ns:={ns}', '--params-file', str(params_file), *args)
    node = rclpy.create_node(f'probe_{exe}', context=executor.context)
    executor.add_node(node)
    client = AsyncParameterClient(node, f'{ns}/{name}')
    assert spin_until(executor, lambda: client.services_are_ready() or proc.poll() is not None, 60.0)
    assert proc.poll() is None, processes.log(proc)

    names = _call(executor, lambda: client.list_parameters()).result.names
    builtin = {'use_sim_time', 'start_type_description_service'}  # every rclpy node has these
    own = [n for n in names if n not in builtin and not n.startswith('qos_overrides')]
    defaults = yaml.safe_load(params_file.read_text())['/**']['ros__parameters']
    assert set(own) == set(defaults) | (NO_DEFAULT & set(own)), (exe, sorted(own), sorted(defaults))
    given = {a.split(':=')[0] for a in args if ':=' in a}
    values = _call(executor, lambda: client.get_parameters(sorted(defaults))).values
    for key, value in zip(sorted(defaults), values, strict=True):
        if key not in given:  # the file's value is the node's default and what it runs with
            got = parameter_value_to_python(value)
            assert (list(got) if isinstance(got, (list, tuple)) or hasattr(got, 'tolist') else got) == defaults[key], \
                (exe, key, got, defaults[key])
    row = next(line for line in (REPO / 'README.md').read_text().splitlines() if line.startswith(f'| `{exe}` |'))
    assert all(f'`{key}`' in row for key in own), (exe, [k for k in own if f'`{k}`' not in row])  # README's table
    descriptors = _call(executor, lambda: client.describe_parameters(own)).descriptors
    for d in descriptors:
        assert d.description, f'{exe}: {d.name} has no description'
        assert d.read_only, f'{exe}: {d.name} is not read-only'
    by_name = {d.name: d for d in descriptors}
    d = by_name[ranged]
    ranges = d.integer_range if d.type == ParameterType.PARAMETER_INTEGER else d.floating_point_range
    assert ranges and ranges[0].from_value == low, (exe, ranged, ranges)

    # a change at run time is refused with a reason (in range or not), and the value stays
    before = _call(executor, lambda: client.get_parameters([ranged])).values[0]
    for value in (low, -5):
        value = float(value) if isinstance(low, float) else int(value)
        result = _call(executor, lambda v=value: client.set_parameters([Parameter(ranged, value=v)])).results[0]
        assert not result.successful and 'read-only' in result.reason, (exe, result)
    after = _call(executor, lambda: client.get_parameters([ranged])).values[0]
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
