"""Simulator and explorer nodes as separate processes over DDS; bad input to a simulator."""

from __future__ import annotations

import signal

import numpy as np
import pytest
from conftest import call_service, listen, spin_until, wait_for

pytestmark = [pytest.mark.topic]

K, L = 3, 6


def _listen(executor, ns: str, obs_type, obs_topic: str, name: str):
    from ppsr_msgs.msg import Action, GroundTruth

    from ppsr_ros.qos import RELIABLE, SENSOR, compatible_subscription_qos

    # best effort like the sensor publisher (a reliable reader would not match it), but a deep history:
    # with the sensor profile's depth of 5 a listener on a busy machine lost images it counts
    return listen(executor, name, {'action': (Action, f'{ns}/action', RELIABLE),
                                   'gt': (GroundTruth, f'{ns}/ground_truth', RELIABLE),
                                   'obs': (obs_type, f'{ns}/{obs_topic}', compatible_subscription_qos([SENSOR]))})


def _stamp(m) -> int:
    return m.header.stamp.sec * 10**9 + m.header.stamp.nanosec


@pytest.mark.parametrize('world', ['room', 'pen'])
def test_explorer_drives_a_sim_in_lockstep(world: str, executor, processes) -> None:
    from ppsr_msgs.msg import TactilePressures
    from sensor_msgs.msg import Image

    ns = f'/explore_{world}'
    obs_type, obs_topic = (Image, 'camera/image_raw') if world == 'room' else (TactilePressures, 'tactile/pressures')
    node, got = _listen(executor, ns, obs_type, obs_topic, f'listener_{world}')
    sim = processes.start(f'{world}_sim', '--ros-args', '-r', f'__ns:={ns}', '-p', 'seed:=4')
    # the listener matched with the simulator's publishers before any episode starts (a condition, not a
    # time: under load discovery is slow); the explorer then waits until its action publisher has
    # matched both the simulator and this listener (wait_for_subscribers = 1)
    subs = {s.topic_name.rsplit('/', 1)[-1]: s for s in node.subscriptions}
    assert spin_until(executor, lambda: subs['ground_truth'].get_publisher_count() >= 1
                      and subs[obs_topic.rsplit('/', 1)[-1]].get_publisher_count() >= 1, timeout=60.0)
    explorer = processes.start('explorer', '--ros-args', '-r', f'__ns:={ns}', '-p', f'episodes:={K}',
                               '-p', f'steps:={L}', '-p', 'wait_for_subscribers:=1',
                               '-p', f'observation_topic:={obs_topic}')
    assert spin_until(executor, lambda: explorer.poll() is not None, timeout=60.0), processes.log(explorer)
    assert explorer.returncode == 0, processes.log(explorer)
    spin_until(executor, lambda: len(got['gt']) >= K * (L + 1), timeout=30.0)
    assert processes.stop(sim, signal.SIGTERM) == 0, processes.log(sim)

    actions = got['action']
    assert len(actions) == K * L
    assert len({(a.episode, a.step) for a in actions}) == K * L
    labels = {}
    for g in got['gt']:
        assert (g.episode, g.step) not in labels
        labels[(g.episode, g.step)] = g
    observations: dict[int, list] = {}
    for o in got['obs']:
        observations.setdefault(_stamp(o), []).append(o)
    episodes = sorted({a.episode for a in actions})
    assert len(episodes) == K
    for a in actions:
        g = labels[(a.episode, a.step)]                 # exactly one label of the same episode/step,
        assert _stamp(g) == _stamp(a)                   # stamped with the action's stamp,
        assert len(observations[_stamp(a)]) == 1        # and exactly one observation with that stamp
    for e in episodes:
        assert sorted(s for (ep, s) in labels if ep == e) == list(range(L + 1))
    for o in got['obs']:
        if world == 'room':
            assert (o.height, o.width, o.encoding, o.step, len(o.data)) == (10, 10, 'rgb8', 30, 300)
        else:
            assert (o.fingers, o.taxels_per_finger, len(o.pressures)) == (3, 4, 12)
            assert (o.episode, o.step) in labels


def test_sim_rejects_bad_actions_and_keeps_serving(executor, processes) -> None:
    from ppsr_msgs.msg import Action
    from ppsr_msgs.srv import Reset
    from sensor_msgs.msg import Image

    from ppsr_ros.node_util import time_from_ns
    from ppsr_ros.qos import RELIABLE

    ns = '/bad_input'
    node, got = _listen(executor, ns, Image, 'camera/image_raw', 'bad_listener')
    pub = node.create_publisher(Action, f'{ns}/action', RELIABLE)
    reset = node.create_client(Reset, f'{ns}/reset')
    sim = processes.start('room_sim', '--ros-args', '-r', f'__ns:={ns}', '-p', 'start_policy:=fixed',
                          '-p', 'start_state:=[10.0, 10.0, 0.0]')
    assert spin_until(executor, lambda: reset.service_is_ready() and pub.get_subscription_count() > 0,
                      timeout=20.0), processes.log(sim)
    # a reset may be sent again when its answer is lost; each starts an episode, from the same pose
    answer = call_service(executor, reset, Reset.Request(state=[20.0, 10.0, 1.5707963267948966]), resend_after=10.0)
    ep = answer.episode
    assert answer.success and ep >= 1
    assert spin_until(executor, lambda: any(g.episode == ep for g in got['gt']), timeout=30.0)
    n_gt = len(got['gt'])

    def send(ep: int, step: int, index: int, ns_stamp: int) -> None:
        a = Action(episode=ep, step=step, index=index)
        a.header.stamp = time_from_ns(ns_stamp)
        pub.publish(a)

    send(ep, 1, 6, 101)      # index out of range
    send(ep - 1, 1, 3, 102)  # old episode
    send(ep, 3, 3, 103)      # step out of sequence
    send(ep, 0, 3, 104)      # step 0 is the reset's
    spin_until(executor, lambda: False, timeout=1.0)
    assert len(got['gt']) == n_gt                          # nothing published for them
    send(ep, 1, 4, 200)      # a good one: forward
    send(ep, 1, 4, 201)      # its duplicate with another stamp: ignored
    assert spin_until(executor, lambda: len(got['gt']) == n_gt + 1, timeout=30.0)
    spin_until(executor, lambda: False, timeout=0.5)
    assert len(got['gt']) == n_gt + 1
    g = got['gt'][-1]
    assert (g.episode, g.step, _stamp(g)) == (ep, 1, 200)
    assert np.allclose(g.state, [20.0, 11.0, np.pi / 2])  # the world moved exactly once, from the given pose
    # the same action again (same stamp): its observation once more, the world not stepped (images are best
    # effort, so ask until two have come)
    repeats = 0
    while len([m for m in got['obs'] if _stamp(m) == 200]) < 2 and repeats < 5:
        send(ep, 1, 4, 200)
        repeats += 1
        spin_until(executor, lambda r=repeats: len(got['gt']) >= n_gt + 1 + r and
                   len([m for m in got['obs'] if _stamp(m) == 200]) >= 2, timeout=3.0)
    assert spin_until(executor, lambda: len(got['gt']) == n_gt + 1 + repeats, timeout=30.0)
    for again in got['gt'][n_gt + 1:]:
        assert (again.episode, again.step, _stamp(again)) == (ep, 1, 200) and list(again.state) == list(g.state)
    images = [bytes(m.data) for m in got['obs'] if _stamp(m) == 200]
    assert len(images) >= 2
    assert images[0] == images[1]  # the very same image (its noise included), not a new one
    bad = Reset.Request(state=[22.5, 22.5, 0.0])            # inside the obstacle
    refused = call_service(executor, reset, bad, resend_after=10.0)
    assert not refused.success and 'free space' in refused.message
    assert processes.stop(sim) == 0
    log = processes.log(sim)
    assert 'rejected action' in log and 'out of range' in log
    assert wait_for(lambda: sim.poll() is not None, 1.0)
