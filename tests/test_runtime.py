"""belief_runtime against room_sim over DDS: the ROS path acts exactly like the offline path."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import await_labels, listen, run_episodes, spin_until

from ppsr_ros.evaluation import evaluate_agent
from ppsr_ros.model import load_model
from sim_nodes.room import RoomWorld, goal_mask

pytestmark = [pytest.mark.topic]
MAX_STEPS = 25


def _exploring(path: Path, tmp_path_factory: pytest.TempPathFactory, radius: float = 0.0) -> Path:
    """The model acting with exploration (a random allowed action on a quarter of the steps) and with the
    memory of its states (``revisit='next'``, within ``radius``), so that the live path must draw its
    exploration and remember where it has been as the offline evaluation does, step for step."""
    model = load_model(path)
    model.meta['policy']['explore'] = 0.25
    model.meta['policy']['revisit'] = 'next'
    model.meta['policy']['revisit_radius'] = radius
    return model.save(tmp_path_factory.mktemp('exploring') / f'{path.stem}_exploring.npz')


@pytest.fixture(scope='module')
def model_path(small_room_model: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _exploring(small_room_model, tmp_path_factory)


def _offline(model_path: Path, starts: np.ndarray, *, greedy: bool = False, forgetful: bool = False,
             exact: bool = False) -> tuple[np.ndarray, np.ndarray]:
    model = load_model(model_path)
    policy = model.policy()
    if greedy:
        policy.explore = 0.0
    if forgetful:
        policy.revisit = 'same'
    if exact:
        policy.revisit_radius = 0.0
    stats, actions = evaluate_agent('belief', world='room', layout='paper', episodes=len(starts), seed=0,
                                    max_steps=MAX_STEPS, policy=policy, tracker=model.make_tracker(),
                                    record_actions=True, starts=starts)
    return actions, stats.success


def _choose_starts(model_path: Path) -> np.ndarray:
    """Deterministic: the first 2 successes and 2 failures of the offline agent among seeded starts."""
    candidates = RoomWorld().sample_poses(np.random.default_rng(2024), 60)
    candidates[:30, :2] = np.clip(candidates[:30, :2], 0, None)
    candidates[:30, 1] = np.maximum(candidates[:30, 1], 33.0)  # half of them near the blue wall
    _, success = _offline(model_path, candidates)
    ok, bad = np.flatnonzero(success)[:2], np.flatnonzero(~success)[:2]
    assert len(ok) >= 1 and len(bad) >= 1, success
    return candidates[np.concatenate([ok, bad])]


def _collector(executor, ns: str):
    from ppsr_msgs.msg import Action, Belief, GroundTruth

    from ppsr_ros.qos import RELIABLE

    return listen(executor, 'runtime_probe', {'action': (Action, f'{ns}/action', RELIABLE),
                                              'gt': (GroundTruth, f'{ns}/ground_truth', RELIABLE),
                                              'belief': (Belief, f'{ns}/belief', RELIABLE)})


def _runtime_args(ns: str, model_path: Path, starts: np.ndarray, subscribers: int, **params: object) -> list[str]:
    flat = ', '.join(repr(float(v)) for v in starts.ravel())
    extra = [x for k, v in params.items() for x in ('-p', f'{k}:={v}')]
    return ['--ros-args', '-r', f'__ns:={ns}', '-p', f'model:={model_path}', '-p', f'episodes:={len(starts)}',
            '-p', f'max_steps:={MAX_STEPS}', '-p', f'start_states:=[{flat}]',
            '-p', f'wait_for_subscribers:={subscribers}', *extra]


def test_live_actions_equal_the_offline_evaluation(model_path: Path, executor, processes) -> None:
    _live_equals_offline(model_path, executor, processes, '/runtime_eq')


def test_live_actions_equal_the_offline_evaluation_with_a_projected_history_map(
        projected_room_model: Path, tmp_path_factory: pytest.TempPathFactory, executor, processes) -> None:
    # and the memory within a radius: a state near one the episode has been in is a revisit
    path = _exploring(projected_room_model, tmp_path_factory, radius=0.5)
    assert 'hist_projection' in load_model(path).arrays
    _live_equals_offline(path, executor, processes, '/runtime_eq_projected')


def _live_equals_offline(model_path: Path, executor, processes, ns: str) -> None:
    starts = _choose_starts(model_path)
    offline, success = _offline(model_path, starts)
    assert not np.array_equal(offline, _offline(model_path, starts, greedy=True)[0])  # some steps explored
    assert not np.array_equal(offline, _offline(model_path, starts, forgetful=True)[0])  # some met a state again
    if load_model(model_path).policy().revisit_radius > 0.0:  # some met a state near one, not the same
        assert not np.array_equal(offline, _offline(model_path, starts, exact=True)[0])
    probe, got = _collector(executor, ns)
    sim = processes.start('room_sim', '--ros-args', '-r', f'__ns:={ns}')
    await_labels(executor, probe, ns, got['gt'])
    runtime = run_episodes(executor, processes, _runtime_args(ns, model_path, starts, 2), got['action'], len(starts),
                           got['gt'])
    processes.stop(sim)
    episodes = sorted({a.episode for a in got['action']})[:len(starts)]
    assert len(episodes) == len(starts)
    world = RoomWorld()
    for i, e in enumerate(episodes):
        mine = [a for a in got['action'] if a.episode == e]
        # an action sent again (its observation was late) is the same action: same step, index and stamp
        by_step = {a.step: (a.index, a.header.stamp.sec, a.header.stamp.nanosec) for a in mine}
        assert len({(a.step, a.index, a.header.stamp.sec, a.header.stamp.nanosec) for a in mine}) == len(by_step)
        live = [by_step[s][0] for s in sorted(by_step)]
        expected = [int(a) for a in offline[i] if a >= 0]
        assert live == expected, (i, live, expected)
        last = max((g for g in got['gt'] if g.episode == e), key=lambda g: g.step)
        reached = bool(goal_mask(world.render(np.array([last.state]))))
        assert reached == bool(success[i]), i
    beliefs = got['belief']
    assert beliefs and all(len(b.state) == 4 and np.isfinite(b.state).all() for b in beliefs)
    assert len({b.model_id for b in beliefs}) == 1
    assert '"rejected": {"encoding": 0, "size": 0' in processes.log(runtime)


def _fake_sim(executor, ns: str):  # noqa: ANN202
    """A simulator that answers ``reset`` and never a step: only the test's images reach the runtime.

    Returns the probe node, what it collects, its image publisher, the actions it heard and the first-observation
    stamps its resets announced (one per reset, in ns).
    """
    from ppsr_msgs.msg import Action
    from ppsr_msgs.srv import Reset
    from sensor_msgs.msg import Image

    from ppsr_ros.qos import RELIABLE, SENSOR

    node, got = _collector(executor, ns)
    image_pub = node.create_publisher(Image, f'{ns}/camera/image_raw', SENSOR)
    actions: list = []
    node.create_subscription(Action, f'{ns}/action', actions.append, RELIABLE)
    announced: list[int] = []

    def on_reset(request, response):  # noqa: ANN001, ANN202
        now = node.get_clock().now()
        announced.append(now.nanoseconds)
        response.success, response.episode = True, len(announced)
        response.header.stamp = now.to_msg()
        return response

    node.create_service(Reset, f'{ns}/reset', on_reset)
    return node, got, image_pub, actions, announced


def test_bad_input_is_rejected_and_never_acted_on(model_path: Path, executor, processes) -> None:
    from sensor_msgs.msg import Image

    from ppsr_ros.node_util import time_from_ns

    ns = '/runtime_bad'
    node, got, image_pub, actions, announced = _fake_sim(executor, ns)
    # no retry within the test: it holds the pending action's answer back on purpose
    runtime = processes.start('belief_runtime', *_runtime_args(ns, model_path, np.array([[22.5, 30.0, 1.0]]), 1,
                                                               observation_timeout=600.0))
    assert spin_until(executor, lambda: len(announced) >= 1 and image_pub.get_subscription_count() > 0,
                      timeout=30.0), processes.log(runtime)

    def image(stamp_ns: int, *, encoding: str = 'rgb8', size: int = 10, data: bytes | None = None) -> Image:
        msg = Image(height=size, width=size, encoding=encoding, step=size * 3)
        msg.data = data if data is not None else bytes(size * size * 3)
        msg.header.stamp = time_from_ns(stamp_ns)
        return msg

    good = RoomWorld().render(np.array([[22.5, 30.0, 1.0]]))[0].tobytes()
    now = node.get_clock().now().nanoseconds
    bad = [image(now + 10, encoding='bgr8'), image(now + 11, size=8), image(now + 12, encoding='mono8'),
           image(1),  # an image from long before the reset: stale
           image(now + 13, data=good)]  # a good image after the reset, but not the one the reset announced
    for msg in bad:
        image_pub.publish(msg)
        spin_until(executor, lambda: False, timeout=0.05)
    spin_until(executor, lambda: False, timeout=0.5)
    assert actions == []                                   # nothing acted on
    image_pub.publish(image(announced[0], data=good))  # the episode's first image, as announced
    assert spin_until(executor, lambda: len(actions) == 1, timeout=60.0), processes.log(runtime)
    first = actions[0]
    assert (first.step, first.episode) == (1, 1)
    for i in range(200):                                   # a flood of unsolicited images
        image_pub.publish(image(node.get_clock().now().nanoseconds + i, data=good))
    spin_until(executor, lambda: False, timeout=1.0)
    assert len(actions) == 1                               # none of them became an action
    stamp = first.header.stamp.sec * 10**9 + first.header.stamp.nanosec
    image_pub.publish(image(stamp, data=good))             # the answer to the pending action: served
    assert spin_until(executor, lambda: len(actions) == 2, timeout=60.0), processes.log(runtime)
    assert actions[1].step == 2
    assert processes.stop(runtime) == 0
    log = processes.log(runtime)
    report = log[log.index('belief_runtime stopped: '):].split(': ', 1)[1].splitlines()[0]
    import json

    rejected = json.loads(report)['rejected']
    assert json.loads(report)['lookup_threads'] == 1  # the default: the look-up on the worker's thread alone
    # the flood is partly dropped by the sensor-data QoS (keep last 5) before it reaches the node;
    # every one that does arrive is rejected
    assert rejected['encoding'] >= 2 and rejected['size'] >= 1 and rejected['stamp'] >= 2, rejected


def test_a_lost_observation_is_asked_for_again_then_the_episode_ends(model_path: Path, executor, processes) -> None:
    """A simulator that answers the reset but never a step: the runtime sends the same action again
    (same episode, step and stamp) ``observation_retries`` times, then ends the episode as failed and
    goes on with the next -- it never waits forever."""
    import json

    from sensor_msgs.msg import Image

    from ppsr_ros.node_util import time_from_ns

    ns = '/runtime_lost'
    node, _, image_pub, actions, announced = _fake_sim(executor, ns)
    first = RoomWorld().render(np.array([[22.5, 30.0, 1.0]]))[0].tobytes()
    starts = np.array([[22.5, 30.0, 1.0]] * 2)
    runtime = processes.start('belief_runtime', *_runtime_args(ns, model_path, starts, 1, observation_timeout=0.3,
                                                               observation_retries=2, lookup_threads=0))
    sent = 0
    while sent < 2:  # answer each reset with its first image only
        assert spin_until(executor, lambda s=sent: len(announced) > s and image_pub.get_subscription_count() > 0,
                          timeout=30.0), processes.log(runtime)
        msg = Image(height=10, width=10, encoding='rgb8', step=30, data=first)
        msg.header.stamp = time_from_ns(announced[sent])
        sent += 1
        want = 3 * sent  # the action and its two repeats
        while not spin_until(executor, lambda w=want: len(actions) >= w, timeout=1.0):
            assert runtime.poll() is None, processes.log(runtime)
            image_pub.publish(msg)  # best effort: send the first image until the first action shows
    assert spin_until(executor, lambda: runtime.poll() is not None, timeout=30.0), processes.log(runtime)
    assert runtime.returncode == 0, processes.log(runtime)
    for episode in (1, 2):
        mine = [a for a in actions if a.episode == episode]
        assert len(mine) == 3, [(a.episode, a.step) for a in actions]
        assert {(a.step, a.index, a.header.stamp.sec, a.header.stamp.nanosec) for a in mine} == {
            (mine[0].step, mine[0].index, mine[0].header.stamp.sec, mine[0].header.stamp.nanosec)}
    log = processes.log(runtime)
    report = json.loads(log[log.index('belief_runtime stopped: '):].split(': ', 1)[1].splitlines()[0])
    assert (report['episodes'], report['resent'], report['timed_out']) == (2, 4, 2), report
    import numba

    assert report['lookup_threads'] == numba.config.NUMBA_NUM_THREADS  # 0: all of numba's threads
