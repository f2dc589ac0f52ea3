"""belief_runtime in process (pen model): bad pressures are rejected by kind and never acted on."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, spin_until

pytestmark = pytest.mark.node


@pytest.fixture(scope='module')
def pen_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small P-PSR pen model with the paper protocol's policy, by the one training pipeline."""
    from ppsr_ros.traces import load_episodes, make_traces
    from ppsr_ros.training import train_model

    episodes, _ = load_episodes([REPO / 'bags' / 'pen'], 'pen')
    traces = make_traces(episodes, 7)
    model = train_model(traces, world='pen', method='ppsr', dim=3, n_basis=150, n_obs_centres=12, iters=30,
                        protocol='paper', plan_traces=len(traces), plan_steps=3)
    return model.save(tmp_path_factory.mktemp('pen') / 'pen.npz')


def test_pen_runtime_rejects_bad_pressures(pen_model: Path, executor) -> None:
    import rclpy
    from ppsr_msgs.msg import Action, TactilePressures
    from ppsr_msgs.srv import Reset
    from rclpy.parameter import Parameter

    from ppsr_ros.node_util import time_from_ns
    from ppsr_ros.qos import RELIABLE, SENSOR
    from ppsr_ros.runtime_node import RuntimeNode

    ns = '/rt_node_pen'
    runtime = RuntimeNode(context=executor.context, namespace=ns,
                          parameter_overrides=[Parameter('model', value=str(pen_model)),
                                               Parameter('episodes', value=1)])
    probe = rclpy.create_node('rt_probe', namespace=ns, context=executor.context)
    executor.add_node(runtime)
    executor.add_node(probe)
    try:
        actions: list = []
        probe.create_subscription(Action, 'action', actions.append, RELIABLE)
        pub = probe.create_publisher(TactilePressures, 'tactile/pressures', SENSOR)
        announced: list[int] = []  # the first-observation stamp of each reset

        def on_reset(request, response):  # noqa: ANN001, ANN202
            now = probe.get_clock().now()
            announced.append(now.nanoseconds)
            response.success, response.episode = True, 1
            response.header.stamp = now.to_msg()
            return response

        probe.create_service(Reset, 'reset', on_reset)
        assert spin_until(executor, lambda: len(announced) == 1 and pub.get_subscription_count() > 0, 20.0)

        def pressures(values, stamp: int) -> TactilePressures:  # noqa: ANN001
            msg = TactilePressures(episode=1, step=0, pressures=[float(v) for v in values], fingers=3,
                                   taxels_per_finger=4)
            msg.header.stamp = time_from_ns(stamp)
            return msg

        now = announced[0]
        for msg in (pressures([math.nan] + [0.5] * 11, now), pressures([0.5] * 11, now),
                    pressures([math.inf] * 12, now)):
            pub.publish(msg)
            spin_until(executor, lambda: False, 0.1)
        assert runtime.rejected['non_finite'] == 2 and runtime.rejected['length'] == 1, runtime.rejected
        assert actions == []
        pub.publish(pressures(np.full(12, 0.5), now + 3))  # good, but not the announced one: not acted on
        assert spin_until(executor, lambda: runtime.rejected['stamp'] == 1, 10.0), runtime.rejected
        assert actions == []
        pub.publish(pressures(np.full(12, 0.5), now))  # the announced first observation: acted on
        assert spin_until(executor, lambda: len(actions) == 1, 10.0), runtime.rejected
        assert actions[0].episode == 1 and actions[0].step == 1 and 0 <= actions[0].index < 6
    finally:
        runtime.stop()


def test_a_configure_cut_short_releases_what_it_made(pen_model: Path, executor,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    """A SIGINT can land anywhere in configure (make test saw it once while the kernels compiled): the node releases
    what configure had made, no more, and the interrupt goes on (the process's clean stop), not an error."""
    from rclpy.lifecycle import TransitionCallbackReturn
    from rclpy.parameter import Parameter

    from ppsr_ros import runtime_node
    from ppsr_ros.runtime_node import RuntimeNode

    real = runtime_node.load_model

    def interrupted_warm_up(path: str):  # noqa: ANN202  the model loads, its kernels' warm-up is interrupted
        model = real(path)

        def make_tracker(*args: object, **kwargs: object):  # noqa: ANN202
            raise KeyboardInterrupt

        model.make_tracker = make_tracker
        return model

    params = [Parameter('model', value=str(pen_model))]
    monkeypatch.setattr(runtime_node, 'load_model', interrupted_warm_up)
    with pytest.raises(KeyboardInterrupt):
        RuntimeNode(context=executor.context, namespace='/rt_cut_short', parameter_overrides=params)
    monkeypatch.setattr(runtime_node, 'load_model', real)

    node = RuntimeNode(context=executor.context, namespace='/rt_cut_short_managed',
                       parameter_overrides=[*params, Parameter('autostart', value=False)])
    try:
        def topics() -> set[str]:
            return {p.topic_name for p in node.publishers}

        before = topics()  # the node's own (rosout, parameter events, lifecycle): not configure's
        node._load()  # what configure had made when a SIGINT cut it short after loading the model  # noqa: SLF001
        node._release()  # noqa: SLF001
        assert node.model is None and topics() == before
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        made = topics() - before
        assert {'/rt_cut_short_managed/action', '/rt_cut_short_managed/belief',
                '/rt_cut_short_managed/pose_estimate'} <= made
        assert node.trigger_cleanup() == TransitionCallbackReturn.SUCCESS
        assert topics() == before and node.model is None
    finally:
        node.destroy_node()
