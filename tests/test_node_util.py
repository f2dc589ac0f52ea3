"""``node_util.try_shutdown``: a Ctrl-C whose handler thread shut the context down first is a clean stop."""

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
