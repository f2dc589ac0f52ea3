"""``node_util.try_shutdown``, ``run_node`` and ``interruptible``: a Ctrl-C that races a node's start, its
callbacks or its stop is a clean stop."""

from __future__ import annotations

import signal
from collections.abc import Callable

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


def _spin_one_callback(callback: Callable[[], None], events: bool = True) -> int:
    """``run_node`` of a node whose 1 ms timer calls ``callback``; the process's SIGINT handler checked after."""
    from rclpy.node import Node

    before = signal.getsignal(signal.SIGINT)

    class Timed(Node):
        def __init__(self) -> None:
            super().__init__('timed')
            self.create_timer(0.001, callback)

    try:
        code = node_util.run_node(Timed, [], events=events)
    except KeyboardInterrupt:  # caught here, or it would stop the whole test session
        pytest.fail('the KeyboardInterrupt escaped run_node')
    assert signal.getsignal(signal.SIGINT) is before  # the process's handler is given back
    return code


def _busy() -> None:
    for _ in range(200_000):  # bytecode, where Python's default handler would raise at once
        pass


@pytest.mark.parametrize('events', [True, False], ids=['events', 'single'])
def test_a_ctrl_c_during_a_callback_lets_it_finish_and_stops_the_node(events: bool) -> None:
    """A SIGINT's ``KeyboardInterrupt`` raised inside a callback was cut where it landed: inside rclpy's
    pybind11 (``belief_runtime`` exited 1 with 'Unable to convert call argument'), inside rclpy's ``Future``
    (a traceback at exit), or half-way through a node's work. Now the callback completes and the node
    stops before the next one."""
    calls = []

    def tick() -> None:
        calls.append('start')
        signal.raise_signal(signal.SIGINT)  # a real SIGINT: rclpy's handler, then run_node's
        _busy()
        calls.append('end')

    assert _spin_one_callback(tick, events) == 0
    assert calls == ['start', 'end']  # one whole callback, then the stop
    assert not rclpy.ok()


def test_an_error_that_a_ctrl_c_caused_is_a_clean_stop(monkeypatch: pytest.MonkeyPatch) -> None:
    """An error rclpy or rcl raises because of the stop (a context shut down under an entity being made) may
    come before rclpy's signal thread has shut the context down (``rclpy.ok()`` still True here)."""
    def tick() -> None:
        monkeypatch.setattr(rclpy, 'ok', lambda **kwargs: True)  # the signal thread is not done yet
        signal.raise_signal(signal.SIGINT)
        raise RuntimeError("Unable to convert call argument '0' to Python object")

    assert _spin_one_callback(tick) == 0


def test_an_interruptible_block_is_cut_short_by_a_ctrl_c() -> None:
    calls = []

    def tick() -> None:
        with node_util.interruptible():
            signal.raise_signal(signal.SIGINT)
            _busy()
            calls.append('not cut short')
        calls.append('after the block')

    assert _spin_one_callback(tick) == 0
    assert calls == []


def test_a_ctrl_c_dropped_inside_an_interruptible_block_is_raised_as_it_ends() -> None:
    """llvmlite's ctypes callbacks drop a ``KeyboardInterrupt`` and numba's compile goes on: the block's
    caller must not go on as if no SIGINT came."""
    calls = []

    def tick() -> None:
        with node_util.interruptible():
            try:
                signal.raise_signal(signal.SIGINT)
                _busy()
            except KeyboardInterrupt:  # dropped, as a ctypes callback does
                calls.append('dropped')
            calls.append('block went on')
        calls.append('after the block')

    assert _spin_one_callback(tick) == 0
    assert calls == ['dropped', 'block went on']


def test_an_interruptible_block_after_a_ctrl_c_does_not_start() -> None:
    calls = []

    def tick() -> None:
        signal.raise_signal(signal.SIGINT)
        _busy()
        with node_util.interruptible():
            calls.append('started')

    assert _spin_one_callback(tick) == 0
    assert calls == []


def test_the_same_error_without_a_ctrl_c_is_raised() -> None:
    def tick() -> None:
        raise RuntimeError("Unable to convert call argument '0' to Python object")

    with pytest.raises(RuntimeError, match='Unable to convert'):
        _spin_one_callback(tick)
    assert not rclpy.ok()


def test_a_ctrl_c_that_stopped_one_node_does_not_stop_the_next() -> None:
    """A process (a test session) that builds a node after ``run_node`` stopped another must not find that
    stop's SIGINT still recorded: the next ``interruptible()`` block runs."""
    def tick() -> None:
        signal.raise_signal(signal.SIGINT)
        _busy()

    assert _spin_one_callback(tick) == 0
    ran = []
    try:
        with node_util.interruptible():
            ran.append(True)
    except KeyboardInterrupt:  # caught here, or it would stop the whole test session
        pytest.fail("the last node's SIGINT stopped the next one's interruptible block")
    assert ran == [True]


def test_a_second_ctrl_c_is_a_stop_like_the_first() -> None:
    """Under ``ros2 launch`` one Ctrl-C can reach a node twice (the terminal's and launch's): the second must
    not cut short what the first let finish (the recorder closing its bag)."""
    calls = []

    def tick() -> None:
        signal.raise_signal(signal.SIGINT)
        _busy()
        signal.raise_signal(signal.SIGINT)
        _busy()
        calls.append('end')

    assert _spin_one_callback(tick) == 0
    assert calls == ['end']
