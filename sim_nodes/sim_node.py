"""The event-driven simulator node shared by the room and the pen (README: Nodes).

The world steps once per accepted action and publishes exactly one observation and one
ground-truth label for it, both stamped with the action's stamp. A repeat of the latest action
(same episode and step) does not step again: the same observation and label are published once
more, so an agent whose observation was lost (images are best effort) can ask again. Subclasses
only say how to build the environment and how to turn its observation into a message.
"""

from __future__ import annotations

from abc import abstractmethod
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped
from ppsr_msgs.msg import Action, GroundTruth
from ppsr_msgs.srv import Reset
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from visualization_msgs.msg import MarkerArray

from ppsr_ros.diagnostics import Diagnostics
from ppsr_ros.errors import PpsrError
from ppsr_ros.node_util import declare, pose_message
from ppsr_ros.qos import RELIABLE, SENSOR
from ppsr_ros.worlds import get_world

__all__ = ['SimNode']

_LOG_THROTTLE_S = 2.0


def _same_stamp(stamp: Any, msg: Any) -> bool:
    return stamp.sec == msg.header.stamp.sec and stamp.nanosec == msg.header.stamp.nanosec


class SimNode(Node):
    """Base of ``room_sim`` and ``pen_sim``.

    Parameters: ``seed`` (int, 0), ``noise`` (float, world default), ``start_policy``
    (``'random'`` | ``'fixed'``), ``start_state`` (float[], used by ``'fixed'``), ``frame_id``.
    """

    #: the world record's name, observation message type and relative topic, set by subclasses
    world: str
    obs_type: Any
    obs_topic: str
    default_noise: float
    n_actions: int = 6

    def __init__(self, name: str, **kwargs: Any) -> None:
        super().__init__(name, **kwargs)
        declare(self, 'seed', 0, 'seed of the start states and the sensor noise', low=0)
        declare(self, 'noise', self.default_noise,
                'sensor noise standard deviation (room: uint8 units, pen: pressure units)', low=0.0)
        declare(self, 'start_policy', 'random', 'how an empty reset starts an episode', choices=('random', 'fixed'))
        declare(self, 'start_state', [0.0], 'the start state of start_policy fixed (room [x, y, theta], pen [angle])')
        declare(self, 'frame_id', name, 'frame_id of the published headers')
        self._seed = int(self.get_parameter('seed').value)
        noise = float(self.get_parameter('noise').value)
        if not np.isfinite(noise) or noise < 0:
            raise PpsrError(f'parameter noise must be finite and >= 0, got {noise}')
        self._start_policy = str(self.get_parameter('start_policy').value)
        if self._start_policy not in ('random', 'fixed'):
            raise PpsrError(f"parameter start_policy must be 'random' or 'fixed', got {self._start_policy!r}")
        self._start_state = np.asarray(self.get_parameter('start_state').value, dtype=np.float64)
        self._frame_id = str(self.get_parameter('frame_id').value)
        self.env = self.make_env(seed=self._seed, noise=noise)
        self.counters = {'applied': 0, 'duplicate': 0, 'republished': 0, 'rejected': 0, 'resets': 0}
        self._last: tuple[Any, GroundTruth, PoseStamped] | None = None  # the latest observation, label, pose
        self.episode = 0
        self.step = 0

        self._obs_pub = self.create_publisher(self.obs_type, self.obs_topic, SENSOR)
        self._gt_pub = self.create_publisher(GroundTruth, 'ground_truth', RELIABLE)
        self._pose_pub = self.create_publisher(PoseStamped, 'pose', RELIABLE)  # the true pose, for rviz/Foxglove
        self._pose_axes = get_world(self.world).pose_axes
        markers = self.markers()
        if markers.markers:  # the world drawn once, latched: a late subscriber (rviz) still gets it
            latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
            self._marker_pub = self.create_publisher(MarkerArray, 'markers', latched)
            self._marker_pub.publish(markers)
        self.create_subscription(Action, 'action', self._on_action, RELIABLE)
        self.create_service(Reset, 'reset', self._on_reset)
        self.diagnostics = Diagnostics(self, lambda: {**self.counters, 'episode': self.episode, 'step': self.step},
                                       warn=('rejected',))
        try:
            self._start(None if self._start_policy == 'random' else self._start_state)
        except ValueError as exc:
            raise PpsrError(f'parameter start_state: {exc}') from exc
        self._publish(self.get_clock().now().to_msg())

    # -- world adapter (subclasses) -------------------------------------------------------------
    @abstractmethod
    def make_env(self, *, seed: int, noise: float) -> Any:
        """Build the one-world environment."""

    @abstractmethod
    def observation_message(self, header_stamp: Any) -> Any:
        """The current observation as a message (header filled in by the subclass)."""

    def markers(self) -> MarkerArray:
        """The world as ``visualization_msgs/MarkerArray`` (published once, latched); none by default."""
        return MarkerArray()

    # -- behaviour ------------------------------------------------------------------------------
    def _start(self, state: np.ndarray | None) -> None:
        self.env.reset(None if state is None else state[None, :])
        self.step = 0

    def _publish(self, stamp: Any) -> None:
        obs = self.observation_message(stamp)
        self._obs_pub.publish(obs)
        gt = GroundTruth()
        gt.header.stamp = stamp
        gt.header.frame_id = self._frame_id
        gt.episode = self.episode
        gt.step = self.step
        gt.state = [float(v) for v in self.env.poses[0]]
        gt.collided = bool(self.env.collided[0])
        self._gt_pub.publish(gt)
        pose = pose_message(self._pose_axes, self.env.poses[0], stamp, self._frame_id)
        self._pose_pub.publish(pose)
        self._last = (obs, gt, pose)

    def _reject(self, why: str) -> None:
        self.counters['rejected'] += 1
        self.get_logger().warning(
            f'rejected action: {why} (rejected so far: {self.counters["rejected"]})',
            throttle_duration_sec=_LOG_THROTTLE_S)

    def _on_action(self, msg: Action) -> None:
        if msg.episode == self.episode and 1 <= msg.step <= self.step:
            self.counters['duplicate'] += 1  # at-least-once delivery, exactly-once stepping
            if msg.step == self.step and self._last is not None and _same_stamp(msg.header.stamp, self._last[0]):
                self.counters['republished'] += 1  # the agent asks again for an observation it lost
                self._obs_pub.publish(self._last[0])
                self._gt_pub.publish(self._last[1])
                self._pose_pub.publish(self._last[2])
            return
        if msg.episode != self.episode:
            self._reject(f'episode {msg.episode}, current episode is {self.episode}')
            return
        if msg.step != self.step + 1:
            self._reject(f'step {msg.step} in episode {msg.episode}, expected {self.step + 1}')
            return
        if msg.index >= self.n_actions:
            self._reject(f'index {msg.index} out of range 0..{self.n_actions - 1}')
            return
        self.env.step(np.array([msg.index]))
        self.step += 1
        self.counters['applied'] += 1
        self._publish(msg.header.stamp)

    def _on_reset(self, request: Reset.Request, response: Reset.Response) -> Reset.Response:
        state = np.asarray(request.state, dtype=np.float64)
        if state.size == 0:
            state_or_none = None if self._start_policy == 'random' else self._start_state
        else:
            state_or_none = state
        try:
            self._start(state_or_none)
        except ValueError as exc:
            self.counters['rejected'] += 1
            response.success = False
            response.message = f'reset refused: {exc}'
            response.episode = self.episode
            self.get_logger().warning(response.message, throttle_duration_sec=_LOG_THROTTLE_S)
            return response
        self.episode += 1
        self.counters['resets'] += 1
        stamp = self.get_clock().now().to_msg()
        self._publish(stamp)
        response.header.stamp = stamp
        response.success = True
        response.message = f'episode {self.episode} started'
        response.episode = self.episode
        return response
