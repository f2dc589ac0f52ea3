"""``/diagnostics`` for the package's nodes: one ``diagnostic_msgs/DiagnosticStatus`` a node, about
once a second, as ``diagnostic_updater`` publishes them (README: Nodes).

The status carries the node's counts (the same ones its stop report prints) as key/value pairs,
nested keys joined by ``.``. Its level means something: ``WARN`` while a counter of bad events
(rejected input, filter resets, actions sent again, recorder gaps) rose since the last status,
``ERROR`` while a counter of failures (episodes ended by a timeout) did; ``OK`` otherwise.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

__all__ = ['Diagnostics', 'flatten']

TOPIC = '/diagnostics'  # absolute, like diagnostic_updater: one topic for every node of the system


def flatten(report: dict[str, Any], prefix: str = '') -> dict[str, Any]:
    """``{'rejected': {'size': 2}}`` -> ``{'rejected.size': 2}``."""
    out: dict[str, Any] = {}
    for key, value in report.items():
        if isinstance(value, dict):
            out.update(flatten(value, f'{prefix}{key}.'))
        else:
            out[f'{prefix}{key}'] = value
    return out


class Diagnostics:
    """Publish ``report()`` as the node's status on ``/diagnostics`` every ``period`` seconds.

    Args:
        node: the node (its fully qualified name is the status name).
        report: the node's counts, as its stop report has them.
        warn: keys (or key prefixes, e.g. ``'rejected.'``) whose rise means WARN.
        error: keys whose rise means ERROR.
    """

    def __init__(self, node: Node, report: Callable[[], dict[str, Any]], *, warn: Iterable[str] = (),
                 error: Iterable[str] = (), period: float = 1.0) -> None:
        self._node = node
        self._report = report
        self._warn, self._error = tuple(warn), tuple(error)
        self._last: dict[str, Any] = {}
        self._pub = node.create_publisher(DiagnosticArray, TOPIC, 10)
        self.published = 0
        node.create_timer(period, self.publish)

    def _rose(self, now: dict[str, Any], keys: tuple[str, ...]) -> list[str]:
        return [k for k, v in now.items() if isinstance(v, (int, float)) and not isinstance(v, bool)
                and any(k == w or (w.endswith('.') and k.startswith(w)) for w in keys) and v > self._last.get(k, 0)]

    def publish(self) -> None:
        now = flatten(self._report())
        errors, warnings = self._rose(now, self._error), self._rose(now, self._warn)
        status = DiagnosticStatus(name=self._node.get_fully_qualified_name(), hardware_id='')
        if errors:
            status.level, status.message = DiagnosticStatus.ERROR, 'rising: ' + ', '.join(errors)
        elif warnings:
            status.level, status.message = DiagnosticStatus.WARN, 'rising: ' + ', '.join(warnings)
        else:
            status.level, status.message = DiagnosticStatus.OK, 'ok'
        status.values = [KeyValue(key=k, value=str(v)) for k, v in now.items()]
        msg = DiagnosticArray()
        msg.header.stamp = self._node.get_clock().now().to_msg()
        msg.status = [status]
        self._pub.publish(msg)
        self._last = now
        self.published += 1
