"""The ``ros2 run`` layout, built with the real build tool (colcon) and resolved as ros2run does."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO, spin_until, wait_for

pytestmark = [pytest.mark.slow, pytest.mark.topic]

NODES = {'room_sim': 'room_sim', 'pen_sim': 'pen_sim', 'explorer': 'explorer', 'recorder': 'recorder',
         'belief_runtime': 'belief_runtime'}
TOOLS = ['ppsr']
# a topic a node makes only once it has started: belief_runtime's configure compiles its kernels first (this
# install's numba cache starts empty), and a SIGINT during that compile can be taken only when it ends, where
# llvmlite's ctypes callbacks drop its KeyboardInterrupt (a fresh-clone run stopped it 10 s into the compile)
READY = {'belief_runtime': 'action'}


@pytest.fixture(scope='module')
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    ws = tmp_path_factory.mktemp('ws')
    venv = Path(sys.prefix)
    env = dict(os.environ, AMENT_PREFIX_PATH=str(venv), CMAKE_PREFIX_PATH=str(venv),
               PATH=f'{venv / "bin"}{os.pathsep}{os.environ["PATH"]}')
    cmd = [str(venv / 'bin' / 'colcon'), '--log-base', str(ws / 'log'), 'build',
           '--base-paths', str(REPO), str(REPO / 'msg_defs'),
           '--build-base', str(ws / 'build'), '--install-base', str(ws / 'install'),
           '--cmake-args', '-G', 'Ninja', '-DBUILD_TESTING=OFF', f'-DPython3_EXECUTABLE={sys.executable}']
    done = subprocess.run(cmd, cwd=ws, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return ws / 'install'


def _sourced_env(install: Path) -> dict[str, str]:
    """What sourcing ``install/setup.bash`` sets for these two packages."""
    py = f'python{sys.version_info.major}.{sys.version_info.minor}'
    return dict(
        os.environ,
        AMENT_PREFIX_PATH=os.pathsep.join([str(install / 'ppsr_ros'), str(install / 'ppsr_msgs'), sys.prefix]),
        PYTHONPATH=os.pathsep.join([str(install / 'ppsr_ros' / 'lib' / py / 'site-packages'),
                                    str(install / 'ppsr_msgs' / 'lib' / py / 'site-packages')]),
        LD_LIBRARY_PATH=os.pathsep.join([str(install / 'ppsr_msgs' / 'lib'),
                                         os.environ.get('LD_LIBRARY_PATH', '')]),
    )


def _resolve(env: dict[str, str], exe: str) -> Path:
    """ros2run's resolution: ament index -> package prefix -> ``lib/<package>/<exe>``."""
    code = ('import os, sys; from ament_index_python.packages import get_package_prefix; '
            f'p = os.path.join(get_package_prefix("ppsr_ros"), "lib", "ppsr_ros", {exe!r}); '
            'print(p if os.access(p, os.X_OK) else "")')
    out = subprocess.run([sys.executable, '-c', code], env=env, cwd=env['AMENT_PREFIX_PATH'].split(os.pathsep)[0],
                         capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    return Path(out.stdout.strip())


def test_marker_and_manifest_installed(workspace: Path) -> None:
    assert (workspace / 'ppsr_ros' / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'ppsr_ros').is_file()
    assert (workspace / 'ppsr_ros' / 'share' / 'ppsr_ros' / 'package.xml').is_file()
    assert (workspace / 'ppsr_msgs' / 'share' / 'ppsr_msgs' / 'msg' / 'Action.msg').is_file()
    # a parameter file per node, where `ros2 run ... --params-file $(ros2 pkg prefix ppsr_ros)/share/...` finds it
    installed = sorted(p.name for p in (workspace / 'ppsr_ros' / 'share' / 'ppsr_ros' / 'config').glob('*.yaml'))
    assert installed == sorted(p.name for p in (REPO / 'config').glob('*.yaml')) == sorted(f'{n}.yaml' for n in NODES)
    viz = sorted(p.name for p in (workspace / 'ppsr_ros' / 'share' / 'ppsr_ros' / 'config' / 'viz').iterdir())
    assert viz == ['room.foxglove.json', 'room.rviz']


def test_installed_code_is_imported(workspace: Path) -> None:
    env = _sourced_env(workspace)
    out = subprocess.run([sys.executable, '-c', 'import ppsr_ros, ppsr_msgs.msg; '
                          'print(ppsr_ros.__file__); print(ppsr_msgs.msg.__file__)'],
                         env=env, cwd=workspace, capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    for line in out.stdout.split():
        assert line.startswith(str(workspace)), line


@pytest.mark.parametrize('exe', TOOLS)
def test_tools_run_by_ros2run_resolution(workspace: Path, exe: str) -> None:
    env = _sourced_env(workspace)
    path = _resolve(env, exe)
    assert path.name == exe and path.is_relative_to(workspace / 'ppsr_ros' / 'lib' / 'ppsr_ros')
    done = subprocess.run([str(path), '--help'], env=env, cwd=workspace, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert 'usage' in done.stdout.lower()


@pytest.mark.parametrize('exe', sorted(NODES))
def test_nodes_start_and_stop_cleanly(workspace: Path, exe: str, executor, processes, tmp_path: Path,
                                      small_room_model: Path) -> None:
    import rclpy

    env = _sourced_env(workspace)
    path = _resolve(env, exe)
    assert path.is_relative_to(workspace / 'ppsr_ros' / 'lib' / 'ppsr_ros'), path
    ns = f'/layout_{exe}'
    extra = {'recorder': ['-p', f'output:={tmp_path / "bag"}'],
             'belief_runtime': ['-p', f'model:={small_room_model}']}.get(exe, [])
    proc = processes.start(str(path), '--ros-args', '-r', f'__ns:={ns}', *extra,
                           env={k: env[k] for k in ('AMENT_PREFIX_PATH', 'PYTHONPATH', 'LD_LIBRARY_PATH')})
    probe = rclpy.create_node('layout_probe', context=executor.context)
    executor.add_node(probe)
    def started() -> bool:
        return (NODES[exe], ns) in probe.get_node_names_and_namespaces() and (
            exe not in READY or probe.count_publishers(f'{ns}/{READY[exe]}') > 0)

    up = spin_until(executor, lambda: started() or proc.poll() is not None,
                    timeout=120.0)  # a deadline, not a wait: busy cores start nodes slowly
    assert up and proc.poll() is None, processes.log(proc)
    assert processes.stop(proc, signal.SIGINT) == 0, processes.log(proc)
    assert wait_for(lambda: proc.poll() is not None, 1.0)
