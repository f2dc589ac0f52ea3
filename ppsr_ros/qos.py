"""QoS profiles of every topic of the ppsr_ros graph, in one place (README: Nodes)."""

from __future__ import annotations

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)

__all__ = ['RELIABLE', 'SENSOR', 'compatible_subscription_qos']

#: camera images and tactile pressures: best effort, keep last 5, volatile
SENSOR: QoSProfile = qos_profile_sensor_data

#: actions, ground truth and beliefs: reliable, keep last 100, volatile. The depth is larger than the
#: usual 10 so that a recorder that falls behind for a moment loses nothing.
RELIABLE = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)


def compatible_subscription_qos(offered: list[QoSProfile], *, depth: int = 1000) -> QoSProfile:
    """The subscription QoS that matches every offered publisher QoS without losing data needlessly.

    Reliable when every publisher is reliable, best effort otherwise (a reliable subscription does not
    match a best-effort publisher); transient local when every publisher is (a latched topic such as the
    room's ``markers``: what was published before the subscription is delivered too), else volatile (it
    matches both durabilities). rosbag2 chooses the same way.
    """
    reliable = bool(offered) and all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
    latched = bool(offered) and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )
