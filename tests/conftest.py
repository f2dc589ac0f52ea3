"""Test harness for the three tiers of tests (README, *Tests*).

* unit tests: plain pytest, no rclpy import;
* node tests (``@pytest.mark.node``): in-process rclpy, the ``ros_context`` fixture, ``spin_until``
  with a deadline;
* topic-level tests (``@pytest.mark.topic``): real executables as subprocesses through the
  ``processes`` fixture, which always stops them (SIGINT, then SIGTERM, then SIGKILL, each with a
  deadline), even when the test fails.

DDS stays on loopback, on the run's own domain (set by ``make test``; chosen here otherwise); ``make test``'s
workers (pytest-xdist, a test file each at a time) take that domain and the ones after it, one each.
"""

from __future__ import annotations

import atexit
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(os.getpid() % 100 + 1))
if os.environ.get('PYTEST_XDIST_WORKER', '').startswith('gw'):  # make test's workers (pytest-xdist): a domain each
    _worker = int(os.environ['PYTEST_XDIST_WORKER'][2:])
    os.environ['ROS_DOMAIN_ID'] = str((int(os.environ['ROS_DOMAIN_ID']) - 1 + _worker) % 100 + 1)
# numba's OpenMP threads sleep when a loop is done instead of spinning for it (GNU OpenMP's default): with two
# workers and their nodes on 2 cores, the spinning took cores the others waited for (make test in 5 min 11 s
# of which 7 min 54 s of CPU, against 5 min 56 s and 9 min 34 s spinning); the nodes the tests start inherit it
os.environ.setdefault('OMP_WAIT_POLICY', 'PASSIVE')
# solved optimum start sets go to a folder of this run, not the user's cache
os.environ['PPSR_CACHE_DIR'] = tempfile.mkdtemp(prefix='ppsr-test-cache-')
atexit.register(shutil.rmtree, os.environ['PPSR_CACHE_DIR'], True)

REPO = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent


def wait_for(predicate: Callable[[], bool], timeout: float, step: float = 0.02) -> bool:
    """Poll ``predicate`` until it is true or ``timeout`` seconds pass; returns its last value."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step)
    return predicate()


class Processes:
    """Starts executables of the venv as separate processes and stops every one of them (through the
    package's one supervisor, :class:`ppsr_ros.supervise.Supervisor`)."""

    def __init__(self, log_dir: Path) -> None:
        from ppsr_ros.supervise import Supervisor

        self._sup = Supervisor(log_dir)
        self._names: dict[int, str] = {}

    def start(self, exe: str, *args: str, env: dict[str, str] | None = None) -> subprocess.Popen[bytes]:
        path = BIN / exe if (BIN / exe).exists() else Path(exe)
        name = f'{exe.replace("/", "_")}-{len(self._names)}'
        proc = self._sup.start(name, [str(path), *args], env=env)
        self._names[id(proc)] = name
        return proc

    def log(self, proc: subprocess.Popen[bytes]) -> str:
        return self._sup.log(self._names[id(proc)])

    @staticmethod
    def stop(proc: subprocess.Popen[bytes], sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
        """Stop one process: ``sig``, then SIGTERM, then SIGKILL of its group, with deadlines."""
        from ppsr_ros.supervise import Supervisor

        return Supervisor.stop(proc, sig, timeout)

    def stop_all(self) -> None:
        self._sup.stop_all(timeout=5.0)


@pytest.fixture
def processes(tmp_path: Path) -> Iterator[Processes]:
    procs = Processes(tmp_path)
    try:
        yield procs
    finally:
        procs.stop_all()


@pytest.fixture(scope='session')
def ros_context() -> Iterator[object]:
    """One rclpy context for the in-process node tests of the session."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


@pytest.fixture
def executor(ros_context: object) -> Iterator[object]:
    """A single-threaded executor on the session context; its nodes are destroyed afterwards."""
    from rclpy.executors import SingleThreadedExecutor

    ex = SingleThreadedExecutor(context=ros_context)
    try:
        yield ex
    finally:
        for node in list(ex.get_nodes()):
            ex.remove_node(node)
            node.destroy_node()
        ex.shutdown(timeout_sec=1.0)


def spin_until(executor: object, predicate: Callable[[], bool], timeout: float) -> bool:
    """Spin ``executor`` until ``predicate()`` holds or the deadline passes."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        executor.spin_once(timeout_sec=0.02)  # type: ignore[attr-defined]
    return predicate()


def await_answer(executor: object, send: Callable[[], object], what: str, timeout: float = 60.0,
                 resend_after: float | None = None) -> object:
    """``send()`` a request (it returns the answer's future) and wait for the answer until ``timeout``.

    An answer can be lost when the server's response writer has not yet matched this client's reader
    (the client sees the server ready before that matching; Fast DDS's server waits 100 ms for the
    match and then drops the answer, ros2/rmw_fastrtps#390 and #467): under load a reset went
    unanswered for 10 s, a ``list_parameters`` for 30 s and, in CI, a lifecycle ``get_state`` for 60 s.
    With ``resend_after`` the request is sent again each time that many seconds pass without an
    answer, so use it only for requests that may be repeated.
    """
    deadline = time.monotonic() + timeout
    while True:
        future = send()
        left = deadline - time.monotonic()
        if spin_until(executor, future.done, max(0.0, left if resend_after is None else min(left, resend_after))):
            return future.result()  # type: ignore[attr-defined]
        if time.monotonic() >= deadline:
            raise AssertionError(f'no answer from {what} within {timeout} s')


def call_service(executor: object, client: object, request: object, timeout: float = 60.0,
                 resend_after: float | None = None) -> object:
    """Wait for ``client``'s server, then call it with ``request`` through :func:`await_answer`."""
    name = client.srv_name  # type: ignore[attr-defined]
    assert spin_until(executor, client.service_is_ready, timeout), f'{name} not served'  # type: ignore[attr-defined]
    return await_answer(executor, lambda: client.call_async(request), name, timeout,  # type: ignore[attr-defined]
                        resend_after)


def listen(executor: object, name: str, topics: dict[str, tuple[type, str, object]]
           ) -> tuple[object, dict[str, list]]:
    """A probe node on ``executor`` that appends every message of ``topics`` (key: (type, topic, qos))
    to ``got[key]``; returns the node and ``got``."""
    import rclpy

    node = rclpy.create_node(name, context=executor.context)  # type: ignore[attr-defined]
    executor.add_node(node)  # type: ignore[attr-defined]
    got: dict[str, list] = {key: [] for key in topics}
    for key, (msg_type, topic, qos) in topics.items():
        node.create_subscription(msg_type, topic, got[key].append, qos)
    return node, got


def await_labels(executor: object, node: object, ns: str, labels: list, timeout: float = 60.0) -> None:
    """Wait until ``ground_truth`` of the simulator in ``ns`` reaches ``labels`` (a list that ``node``'s
    subscription appends to): reset the simulator and look for the label it publishes, again until one
    arrives. A matched subscription is not enough: the simulator's writer may match it later (volatile
    samples sent before that are lost to it), which under load cost a test every label of an episode.
    The resets use up episodes before the test's own."""
    from ppsr_msgs.srv import Reset

    client = node.create_client(Reset, f'{ns}/reset')  # type: ignore[attr-defined]
    deadline = time.monotonic() + timeout
    assert spin_until(executor, client.service_is_ready, timeout), f'no {ns}/reset service'
    while time.monotonic() < deadline:
        episode = await_answer(executor, lambda: client.call_async(Reset.Request()), f'{ns}/reset',  # type: ignore[attr-defined]
                               max(0.0, deadline - time.monotonic()), resend_after=10.0).episode  # type: ignore[attr-defined]
        if spin_until(executor, lambda e=episode: any(g.episode == e for g in labels), 1.0):
            return
    raise AssertionError(f'no label on {ns}/ground_truth within {timeout} s')


def run_episodes(executor: object, processes: Processes, runtime_args: list[str], actions: list, n: int,
                 labels: list, timeout: float = 90.0) -> subprocess.Popen[bytes]:
    """Run ``belief_runtime`` (``episodes:=0``, until stopped) until ``actions`` (a probe's list) holds an
    action of an episode after ``n`` of them and ``labels`` (the probe's ground truth) that episode's first
    label, then stop it; returns the stopped process.

    Waiting for the next episode, not for the runtime to exit, is what makes the first ``n`` complete: a
    reliable writer delivers in order, so once one action (label) of episode ``n + 1`` is in, every
    earlier one is; an exiting runtime can take its last unacknowledged actions with it (under load that
    lost a test a whole episode). ``start_states`` cycle, so episode ``n + 1`` starts like the first.
    """
    args: list[str] = []
    for a in runtime_args:  # drop any '-p episodes:=N': this one runs until stopped
        if a.startswith('episodes:=') and args and args[-1] == '-p':
            args.pop()
        else:
            args.append(a)
    proc = processes.start('belief_runtime', *args, '-p', 'episodes:=0')
    def complete() -> bool:
        episodes = sorted({a.episode for a in actions})
        return len(episodes) > n and any(g.episode >= episodes[n] for g in labels)

    ok = spin_until(executor, lambda: complete() or proc.poll() is not None, timeout)
    assert ok and proc.poll() is None, processes.log(proc)
    assert processes.stop(proc) == 0, processes.log(proc)
    return proc


#: the small test models' best-protocol planning (:func:`_small_room_model`)
SMALL_BEST = dict(traces=3000, steps=4, select_episodes=20, states=('window',), rewards=('scaled',),
                  neighbours=(4,), gammas=(0.9,), explores=(0.0,))


def _small_room_model(path: Path, **learning: object) -> Path:
    """The small P-PSR of the paper-layout sample bag, by the one training pipeline, planned by the best protocol
    on the non-recursive window state over simulated walks (a few seconds)."""
    from ppsr_ros.protocols import BestSettings
    from ppsr_ros.traces import load_episodes, make_traces
    from ppsr_ros.training import train_model

    episodes, _ = load_episodes([REPO / 'bags' / 'room_paper'], 'room')
    best = BestSettings(**SMALL_BEST)
    model = train_model(make_traces(episodes, 7), world='room', method='ppsr', dim=4, layout='paper', n_basis=400,
                        n_obs_centres=80, iters=60, protocol='best', best=best, **learning)
    return model.save(path)


@pytest.fixture(scope='session')
def small_room_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small P-PSR model (:func:`_small_room_model`) on all 300 values of each image (no projection: the
    room's default projects them, ``projected_room_model``)."""
    return _small_room_model(tmp_path_factory.mktemp('model') / 'small_room.npz', history_components=0)


@pytest.fixture(scope='session')
def projected_room_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The small model with its history observations projected on 20 principal axes."""
    return _small_room_model(tmp_path_factory.mktemp('model') / 'projected_room.npz', history_components=20)
