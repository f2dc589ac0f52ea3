"""``node_util.try_shutdown`` and ``run_node``: a Ctrl-C that races a node's start or stop is a clean stop."""

from __future__ import annotations

import signal

import pytest
import rclpy
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

from ppsr_ros import node_util


def test_losing_the_shutdown_race_to_the_signal_handler_is_a_clean_stop(monkeypatch: pytest.MonkeyPatch) -> None:
    real = rclpy.try_shutdown
    rclpy.init()
    try:
        def raced() -> None:  # the handler's thread shuts the context down between try_shutdown's check and call
            real()
            raise _rclpy.RCLError('failed to shutdown: rcl_shutdown already called on the given context')

        monkeypatch.setattr(rclpy, 'try_shutdown', raced)
        node_util.try_shutdown()  # no exception: the context is down, as asked
        assert not rclpy.ok()
    finally:
        real()


def test_a_shutdown_error_that_leaves_the_context_running_is_raised(monkeypatch: pytest.MonkeyPatch) -> None:
    real = rclpy.try_shutdown
    rclpy.init()
    try:
        def failing() -> None:
            raise _rclpy.RCLError('failed to shutdown: something else')

        monkeypatch.setattr(rclpy, 'try_shutdown', failing)
        with pytest.raises(_rclpy.RCLError, match='something else'):
            node_util.try_shutdown()
        assert rclpy.ok()
    finally:
        real()
    assert not rclpy.ok()


def test_a_ctrl_c_that_lands_while_a_failed_start_is_handled_is_a_clean_stop(monkeypatch: pytest.MonkeyPatch) -> None:
    """The race a CI run met: SIGINT while the node is still being built makes rcl refuse the rest of it
    (an RCLError), and the same SIGINT's KeyboardInterrupt then lands in the handler's ``rclpy.ok()``."""
    real_ok = rclpy.ok
    calls = []

    def interrupted(**kwargs: object) -> bool:
        calls.append(kwargs)
        if len(calls) == 1:
            raise KeyboardInterrupt
        return real_ok(**kwargs)

    def factory() -> None:
        monkeypatch.setattr(rclpy, 'ok', interrupted)
        raise _rclpy.RCLError("Failed to create lifecycle state machine: rcl node's context is invalid")

    try:
        code = node_util.run_node(factory, [])
    except KeyboardInterrupt:  # caught here, or it would stop the whole test session
        pytest.fail('the KeyboardInterrupt escaped run_node')
    assert code == 0
    assert calls and not real_ok()


def test_a_failed_start_with_the_context_running_is_raised() -> None:
    def factory() -> None:
        raise _rclpy.RCLError('something else')

    with pytest.raises(_rclpy.RCLError, match='something else'):
        node_util.run_node(factory, [])
    assert not rclpy.ok()


def test_a_ctrl_c_that_cpp_turns_into_another_error_is_a_clean_stop(monkeypatch: pytest.MonkeyPatch) -> None:
    """The race a CI run met in ``belief_runtime``: a SIGINT while the ``EventsExecutor`` converts a message
    for a callback comes out of ``spin_once`` as pybind11's ``RuntimeError`` (its ``KeyboardInterrupt`` is
    dropped), before rclpy's signal thread has shut the context down. Here a callback takes a real SIGINT
    and turns its ``KeyboardInterrupt`` into that error, with the context still up as it was in that run."""
    from rclpy.node import Node

    before = signal.getsignal(signal.SIGINT)
    seen = []

    class Interrupted(Node):
        def __init__(self) -> None:
            super().__init__('interrupted')
            self.create_timer(0.001, self.tick)

        def tick(self) -> None:
            monkeypatch.setattr(rclpy, 'ok', lambda **kwargs: True)  # the signal thread is not done yet
            try:
                signal.raise_signal(signal.SIGINT)
                for _ in range(10_000_000):  # the handler's KeyboardInterrupt lands here, at once
                    pass
            except KeyboardInterrupt:
                seen.append(True)
                raise RuntimeError("Unable to convert call argument '0' to Python object") from None

    try:
        code = node_util.run_node(Interrupted, [], events=True)
    except KeyboardInterrupt:  # caught here, or it would stop the whole test session
        pytest.fail('the KeyboardInterrupt escaped run_node')
    assert seen == [True]
    assert code == 0
    assert signal.getsignal(signal.SIGINT) is before  # the process's handler is given back


def test_the_same_error_without_a_ctrl_c_is_raised() -> None:
    from rclpy.node import Node

    class Failing(Node):
        def __init__(self) -> None:
            super().__init__('failing')
            self.create_timer(0.001, self.tick)

        def tick(self) -> None:
            raise RuntimeError("Unable to convert call argument '0' to Python object")

    with pytest.raises(RuntimeError, match='Unable to convert'):
        node_util.run_node(Failing, [], events=True)
    assert not rclpy.ok()
