"""Small helpers shared by the nodes: the executable's main loop and message <-> array conversions."""

from __future__ import annotations

import contextlib
import importlib
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from typing import Any, TypeVar

import rclpy
from builtin_interfaces.msg import Time
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node

from ppsr_ros.errors import PpsrError

__all__ = ['AUTOSTART', 'autostart', 'declare', 'import_type', 'interruptible', 'lifecycle_label', 'pose_message',
           'run_node', 'stamp_ns', 'time_from_ns', 'try_shutdown']

N = TypeVar('N', bound=Node)


def declare(node: Node, name: str, default: Any, description: str, *, low: float | None = None,
            high: float | None = None, choices: tuple[str, ...] = ()) -> Any:
    """Declare a read-only parameter with its description and range; its value (None when declared by type
    and not given).

    Every parameter is read once, when the node starts: a descriptor marks it read-only, so ``ros2 param
    set`` is refused ("Trying to set a read-only parameter") instead of accepted and ignored, and
    ``ros2 param describe`` shows the description, range and choices. ``default`` may be a value or a
    ``rclpy.parameter.Parameter.Type`` (no default).

    Raises:
        PpsrError: for a given value of the wrong type, out of range, not finite or not one of ``choices``.
    """
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
    from rclpy.exceptions import (
        InvalidParameterTypeException,
        InvalidParameterValueException,
        ParameterUninitializedException,
    )
    from rclpy.parameter import Parameter

    descriptor = ParameterDescriptor(description=description, read_only=True)
    if choices:
        descriptor.additional_constraints = 'one of: ' + ', '.join(choices)
    integer = (isinstance(default, int) and not isinstance(default, bool)) or default == Parameter.Type.INTEGER
    if low is not None or high is not None:
        if integer:
            descriptor.integer_range = [IntegerRange(from_value=int(low if low is not None else -(2**63)),
                                                     to_value=int(high if high is not None else 2**63 - 1), step=1)]
        else:
            big = sys.float_info.max
            descriptor.floating_point_range = [FloatingPointRange(
                from_value=float(low if low is not None else -big), to_value=float(high if high is not None else big),
                step=0.0)]
    try:
        value = node.declare_parameter(name, default, descriptor).value
    except (InvalidParameterValueException, InvalidParameterTypeException) as exc:
        raise PpsrError(f'parameter {name}: {" ".join(str(exc).split())}') from exc
    except ParameterUninitializedException:
        return None
    if value is None:
        return None
    if isinstance(value, float) and (low is not None or high is not None) and value != value:
        raise PpsrError(f'parameter {name}: NaN is not a valid value')
    if choices and value not in choices:
        raise PpsrError(f'parameter {name} must be one of {", ".join(choices)}, got {value!r}')
    return value


#: the description of the managed nodes' ``autostart`` parameter
AUTOSTART = 'configure and activate at start (false: wait for the lifecycle services, as a managed node)'


def autostart(node: Any, release: Callable[[], object]) -> None:
    """Configure and activate a lifecycle node at once (its ``autostart`` parameter), as a plain node starts.

    On a failed transition, or a SIGINT meanwhile, ``release()`` undoes what configure made before the
    error goes on (a failure ends the process with its one-line reason).

    Raises:
        PpsrError: when a transition fails, with the node's reason (``node.failure``).
    """
    from rclpy.lifecycle import TransitionCallbackReturn

    try:
        for step, trigger in (('configure', node.trigger_configure), ('activate', node.trigger_activate)):
            if trigger() != TransitionCallbackReturn.SUCCESS:
                raise PpsrError(getattr(node, 'failure', '') or f'the {step} transition failed')
    except BaseException:
        release()
        raise


def lifecycle_label(node: Any) -> str:
    """The lifecycle state of a managed node (``unconfigured``, ``inactive``, ``active``, ...)."""
    # rclpy (Jazzy) has no public getter; its own trigger_shutdown reads the state machine the same way
    return str(node._state_machine.current_state[1])  # noqa: SLF001


#: where a planar axis goes in a ROS pose covariance (row-major 6 x 6 over x, y, z, roll, pitch, yaw)
_COVARIANCE_INDEX = {'x': 0, 'y': 7, 'yaw': 35}


def pose_message(axes: tuple[str, ...], values: Any, stamp: Any, frame_id: str, variance: Any = None) -> Any:
    """A state as ``geometry_msgs/PoseStamped`` (or, with ``variance``, ``PoseWithCovarianceStamped``).

    ``axes`` names what each value is (``x``, ``y``, ``yaw``: a world record's ``pose_axes``); the
    axes a state does not have are 0, with a variance of 0 in the covariance.
    """
    import math

    from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped

    pose = dict(zip(axes, (float(v) for v in values), strict=True))
    msg = PoseStamped() if variance is None else PoseWithCovarianceStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    target = msg.pose if variance is None else msg.pose.pose
    target.position.x, target.position.y = pose.get('x', 0.0), pose.get('y', 0.0)
    yaw = pose.get('yaw', 0.0)
    target.orientation.z, target.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
    if variance is not None:
        cov = [0.0] * 36
        for axis, v in zip(axes, variance, strict=True):
            cov[_COVARIANCE_INDEX[axis]] = float(v)
        msg.pose.covariance = cov
    return msg


def import_type(name: str) -> Any:
    """The rclpy message class of a ``pkg/msg/Name`` type name."""
    pkg, kind, cls = name.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), cls)


def stamp_ns(stamp: Time) -> int:
    """A ``builtin_interfaces/Time`` as integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def time_from_ns(ns: int) -> Time:
    """Integer nanoseconds as a ``builtin_interfaces/Time``."""
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def try_shutdown() -> None:
    """``rclpy.try_shutdown()``, which may lose a race with the SIGINT/SIGTERM handler's thread.

    That thread shuts the default context down by itself; when it does so between ``try_shutdown``'s
    check and its own ``rcl_shutdown``, rclpy raises ``RCLError: rcl_shutdown already called on the given
    context`` (ros2/rclpy#1352, fixed upstream by ros2/rclpy#1353) and a clean Ctrl-C exited 1. A context
    that is shut down is what was asked for: only an error that leaves it running is raised.
    """
    try:
        rclpy.try_shutdown()
    except _rclpy.RCLError:
        if rclpy.ok():
            raise


class _Sigint:
    """A SIGINT recorded, not raised: rclpy's own handler (installed by ``rclpy.init``, chaining to this one)
    shuts the context down, and :func:`run_node`'s loop ends between callbacks.

    Python's default handler raises ``KeyboardInterrupt`` at whatever bytecode runs next, and where that is
    inside rclpy or C++ it breaks things other than the node: in the ``EventsExecutor``, a SIGINT while
    pybind11 converted a message for a callback came out of ``spin_once`` as ``RuntimeError: Unable to
    convert call argument '0' to Python object`` before the context was down (``belief_runtime`` exited 1 on
    6 of 260 Ctrl-Cs of a flooded node, ``scripts/ctrl_c_sweep.py``); in the ``SingleThreadedExecutor`` one
    that landed inside rclpy's ``Future.__init__`` left a ``Future`` whose ``__del__`` then raised
    ``AttributeError`` (2 of 60); a callback (the recorder writing a message) can be cut anywhere. Only a
    computation that asks for it, :func:`interruptible`, gets a ``KeyboardInterrupt``.
    """

    def __init__(self) -> None:
        self.received = False
        self.raising = 0  # > 0: inside interruptible(), the handler raises
        self._previous: Any = None

    @contextlib.contextmanager
    def installed(self) -> Iterator[None]:
        self.received, self.raising = False, 0
        if threading.current_thread() is not threading.main_thread():  # (signals reach the main thread only)
            yield
            return
        self._previous = signal.signal(signal.SIGINT, self._handle)
        try:
            yield
        finally:
            if self._previous is not None:
                signal.signal(signal.SIGINT, self._previous)
            self._previous = None
            self.received = False  # (a node built later in this process, outside run_node, starts afresh)

    def _handle(self, signum: int, frame: object) -> None:
        self.received = True
        if self.raising:
            raise KeyboardInterrupt


_SIGINT = _Sigint()


@contextlib.contextmanager
def interruptible() -> Iterator[None]:
    """Let a SIGINT cut the computation inside short with ``KeyboardInterrupt``, where :func:`run_node`
    otherwise only records it (a long one that creates no ROS entity: ``belief_runtime``'s model load and
    first compile, 10 s and more on a cold numba cache).

    A ``KeyboardInterrupt`` that lands in one of llvmlite's ctypes callbacks is dropped by them and the
    compile goes on: it is raised again when the block ends, so a recorded SIGINT never lets the block's
    caller go on as if none came.
    """
    if _SIGINT.received:
        raise KeyboardInterrupt
    _SIGINT.raising += 1
    try:
        yield
    finally:
        _SIGINT.raising -= 1
    if _SIGINT.received:
        raise KeyboardInterrupt


def run_node(factory: Callable[[], N], args: list[str] | None = None,
             finished: Callable[[N], bool] | None = None,
             on_exit: Callable[[N], int] | None = None, *, events: bool = False) -> int:
    """Own the executor of one node: spin until shutdown (SIGINT/SIGTERM) or ``finished(node)``.

    A SIGINT is recorded, not raised (see :class:`_Sigint`): the callback at hand completes, and the loop
    ends before the next one; only a block under :func:`interruptible` is cut short where it is.

    Args:
        factory: builds the node (after ``rclpy.init``).
        args: command-line arguments (ROS arguments included).
        finished: polled between callbacks; the node stops when it returns True.
        on_exit: called before the node is destroyed; its return value is the exit code.
        events: spin rclpy's ``EventsExecutor`` (C++, experimental in Jazzy) instead of the
            ``SingleThreadedExecutor``. Its executor thread returns to waiting far sooner after a
            callback, so a worker thread handed work by that callback gets the GIL ~0.25 ms sooner
            (measured by ``benchmarks/runtime_latency.py``).

    Returns:
        The process exit code: 0 on a clean stop, 1 when the node could not be built.
    """
    with _SIGINT.installed():
        rclpy.init(args=args)

        def running() -> bool:  # (else a stop was asked for, and an error at hand came from it: a clean exit)
            return rclpy.ok() and not _SIGINT.received

        code = 0
        node: N | None = None
        try:
            try:
                node = factory()
                executor = EventsExecutor() if events else SingleThreadedExecutor()
                executor.add_node(node)
                while running() and not (finished is not None and finished(node)):
                    executor.spin_once(timeout_sec=0.1)
            except (KeyboardInterrupt, ExternalShutdownException):
                pass
            except PpsrError as exc:  # invalid parameters: one line, non-zero exit
                if running():  # (else a SIGINT shut the context down while the node was starting)
                    print(f'error: {exc}', file=sys.stderr)
                    code = 1
            except Exception:
                # a SIGINT while the node was still being built shuts the context down under it, and rcl then
                # refuses to create the rest (e.g. 'rcl node's context is invalid'): that is a clean stop
                if running():
                    raise
        except KeyboardInterrupt:
            # a KeyboardInterrupt (from interruptible(), or a SIGINT before the handler was in place) can land
            # inside one of the handlers above (a CI run saw it in the rclpy.ok() after a node's construction
            # failed under it): still a clean stop
            pass
        finally:
            if node is not None:
                if on_exit is not None:
                    code = on_exit(node) or code
                node.destroy_node()
            try_shutdown()
    return code
