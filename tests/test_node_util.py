"""``node_util.try_shutdown`` and ``run_node``: a Ctrl-C that races a node's start or stop is a clean stop."""

from __future__ import annotations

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
