"""``belief_runtime`` and ``recorder`` as managed nodes, driven through the lifecycle services
(``lifecycle_msgs``) from another process: configure -> activate -> deactivate -> activate -> cleanup
-> shutdown, with topics flowing only while active and nothing lost across a pause (README: Nodes)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest
from conftest import call_service, spin_until

pytestmark = [pytest.mark.topic]

_AFTER = {'configure': 'inactive', 'activate': 'active', 'deactivate': 'inactive', 'cleanup': 'unconfigured',
          'shutdown': 'finalized'}  # the primary state each transition ends in when it succeeds


class Managed:
    """Lifecycle and diagnostics of one node, seen from a probe node of the test."""

    def __init__(self, executor: Any, probe: Any, name: str, proc: Any) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from lifecycle_msgs.srv import ChangeState, GetState

        self.executor, self.name, self.proc = executor, name, proc  # proc: the node's process
        self.change = probe.create_client(ChangeState, f'{name}/change_state')
        self.get = probe.create_client(GetState, f'{name}/get_state')
        self.status: list[dict[str, str]] = []  # this node's /diagnostics values, in order
        probe.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 50)

    def _on_diag(self, msg: Any) -> None:
        for s in msg.status:
            if s.name == self.name:
                self.status.append({kv.key: kv.value for kv in s.values})

    def state(self) -> str:
        from lifecycle_msgs.srv import GetState

        # asking again is harmless: under load an answer was lost for 60 s (see conftest.await_answer)
        return call_service(self.executor, self.get, GetState.Request(), resend_after=10.0).current_state.label

    def transition(self, label: str, timeout: float = 60.0) -> bool:
        """Request ``label`` and return its success. A transition is not sent twice blindly: when no answer
        comes within 10 s, the node's state says whether the request was carried out (its answer lost) or
        never arrived, and only then is it sent again. A node that was asked to shut down may exit with
        the answer unsent (under load it did): there its process's exit says it was carried out."""
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState

        self.since = len(self.status)  # statuses that came before the answer may be older than the transition
        request = ChangeState.Request(transition=Transition(label=label))
        before = self.state()
        assert spin_until(self.executor, self.change.service_is_ready, timeout), f'{self.name}/change_state not served'
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            future = self.change.call_async(request)
            if spin_until(self.executor, future.done, min(10.0, max(0.0, deadline - time.monotonic()))):
                return future.result().success
            if label == 'shutdown' and spin_until(self.executor, lambda: self.proc.poll() is not None, 30.0):
                return self.proc.returncode == 0
            now = self.state()
            if now != before:  # carried out, only the answer was lost
                return now == _AFTER[label]
        raise AssertionError(f'no answer from {self.name}/change_state ({label}) within {timeout} s')

    since = 0

    def after(self, state: str) -> list[dict[str, str]]:
        """This node's statuses since the last transition, in ``state`` (so made after it)."""
        return [s for s in self.status[self.since:] if s.get('lifecycle') == state]

    def settled(self, state: str, key: str, value: int, statuses: int = 2) -> bool:
        """Wait for ``statuses`` statuses in a row since the last transition, in ``state``, with ``key`` = ``value``."""
        def ok() -> bool:
            last = self.after(state)[-statuses:]
            return len(last) == statuses and all(int(s.get(key, -1)) == value for s in last)
        return spin_until(self.executor, ok, 60.0)


def test_runtime_lifecycle_pauses_and_resumes_its_episode(small_room_model: Path, executor, processes) -> None:
    import rclpy
    from ppsr_msgs.msg import Action

    from ppsr_ros.qos import RELIABLE

    ns = '/lc_rt'
    processes.start('room_sim', '--ros-args', '-r', f'__ns:={ns}')
    proc = processes.start('belief_runtime', '--ros-args', '-r', f'__ns:={ns}', '-p', f'model:={small_room_model}',
                           '-p', 'autostart:=false', '-p', 'max_steps:=1000', '-p', 'stop_at_goal:=false')
    probe = rclpy.create_node('lc_rt_probe', context=executor.context)
    executor.add_node(probe)
    actions: list[Any] = []
    probe.create_subscription(Action, f'{ns}/action', actions.append, RELIABLE)
    node = Managed(executor, probe, f'{ns}/belief_runtime', proc)

    assert node.state() == 'unconfigured'
    assert node.transition('configure') and node.state() == 'inactive'
    # configured but inactive: a second of statuses with no action sent, and none received
    assert node.settled('inactive', 'actions', 0), node.status[-3:]
    assert actions == []
    assert node.transition('activate') and node.state() == 'active'
    assert spin_until(executor, lambda: len(actions) >= 10, 60.0), processes.log(proc)

    assert node.transition('deactivate') and node.state() == 'inactive'
    assert spin_until(executor, lambda: node.after('inactive'), 30.0)
    sent = int(node.after('inactive')[-1]['actions'])
    assert node.settled('inactive', 'actions', sent), node.status[-3:]  # nothing sent while paused
    assert spin_until(executor, lambda: len(actions) == sent, 30.0) and len(actions) == sent, \
        (sent, [(a.episode, a.step) for a in actions])
    last = actions[-1]

    assert node.transition('activate')
    assert spin_until(executor, lambda: len(actions) >= sent + 10, 60.0), processes.log(proc)
    # the paused episode goes on where it stopped: the next step of the same episode, no reset between
    resumed = actions[sent]
    assert (resumed.episode, resumed.step) == (last.episode, last.step + 1), (last, resumed)
    steps = [(a.episode, a.step) for a in actions if a.episode == last.episode]
    assert steps == [(last.episode, s) for s in range(1, len(steps) + 1)], steps

    assert node.transition('deactivate') and node.transition('cleanup') and node.state() == 'unconfigured'
    assert node.transition('shutdown')
    assert spin_until(executor, lambda: proc.poll() is not None, 30.0), 'belief_runtime did not exit on shutdown'
    assert proc.returncode == 0, processes.log(proc)


def test_recorder_lifecycle_writes_only_while_active_and_loses_nothing(executor, processes, tmp_path: Path) -> None:
    import rclpy
    from std_msgs.msg import String

    from ppsr_ros.bagio import read_messages
    from ppsr_ros.qos import RELIABLE

    ns = '/lc_rec'
    bag = tmp_path / 'bag'
    proc = processes.start('recorder', '--ros-args', '-r', f'__ns:={ns}', '-p', f'output:={bag}',
                           '-p', 'autostart:=false', '-p', "topics:=['chatter']")
    probe = rclpy.create_node('lc_rec_probe', context=executor.context)
    executor.add_node(probe)
    pub = probe.create_publisher(String, f'{ns}/chatter', RELIABLE)
    node = Managed(executor, probe, f'{ns}/recorder', proc)
    topic = f'{ns}/chatter'

    assert node.state() == 'unconfigured' and not bag.exists()
    assert node.transition('configure') and node.state() == 'inactive' and bag.is_dir()
    assert spin_until(executor, lambda: pub.get_subscription_count() >= 1, 60.0), processes.log(proc)

    def burst(tag: str, n: int = 100) -> list[str]:
        sent = [f'{tag} {i}' for i in range(n)]
        for text in sent:
            pub.publish(String(data=text))
        return sent

    skipped = burst('inactive before')
    assert node.settled('inactive', 'paused', 100, statuses=1), (node.status[-3:], processes.log(proc))
    assert node.transition('activate')
    kept = burst('active 1')
    assert node.settled('active', f'counts.{topic}', 100, statuses=1), node.status[-3:]
    assert node.transition('deactivate')
    skipped += burst('inactive 2')
    assert node.settled('inactive', 'paused', 200, statuses=1), node.status[-3:]
    assert node.transition('activate')
    kept += burst('active 3')
    assert node.settled('active', f'counts.{topic}', 200, statuses=1), node.status[-3:]
    assert node.transition('deactivate') and node.transition('cleanup') and node.state() == 'unconfigured'

    texts = [msg.data for _, _, _, msg in read_messages(bag, [topic])]
    assert texts == kept, (len(texts), texts[:3], [t for t in texts if t not in kept][:3])
    assert not set(skipped) & set(texts)
    assert node.transition('configure') is False  # the bag exists now: refused, and the node says why
    assert node.state() == 'unconfigured'
    assert node.transition('shutdown')
    assert spin_until(executor, lambda: proc.poll() is not None, 30.0), 'recorder did not exit on shutdown'
    assert proc.returncode == 0, processes.log(proc)
