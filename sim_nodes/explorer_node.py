"""``explorer``: uniform random actions in fixed-length episodes, with a reset between them.

It works with either simulator: it calls ``reset`` to start each episode, sends ``action`` messages
with the episode and step, and waits for the ``ground_truth`` label of a step before it sends the
next one (resending after ``resend_timeout`` -- the simulator ignores repeats). When ``episodes``
episodes of ``steps`` steps are done it stops by itself and exits 0.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from ppsr_msgs.msg import Action, GroundTruth
from ppsr_msgs.srv import Reset
from rclpy.node import Node

from ppsr_ros.errors import PpsrError
from ppsr_ros.node_util import declare, run_node
from ppsr_ros.qos import RELIABLE

__all__ = ['ExplorerNode', 'main']


class ExplorerNode(Node):
    """Random exploration.

    Parameters: ``episodes`` (10), ``steps`` (20), ``seed`` (0), ``rate`` (actions per second,
    0 = as fast as the simulator answers), ``n_actions`` (6), ``resend_timeout`` (s, 1.0),
    ``wait_for_subscribers`` (start only once ``ground_truth`` has this many subscribers besides the
    explorer, e.g. 1 for a recorder), ``observation_topic`` (also waited on, '' = none),
    ``progress`` (print ``progress k/N`` on stdout after each episode).
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('explorer', **kwargs)
        declare(self, 'episodes', 10, 'episodes to run, then exit', low=1)
        declare(self, 'steps', 20, 'actions per episode', low=1)
        declare(self, 'seed', 0, 'seed of the random actions', low=0)
        declare(self, 'rate', 0.0, 'actions per second at most (0: as fast as the simulator answers)', low=0.0)
        declare(self, 'n_actions', 6, 'actions to draw from', low=1, high=255)
        declare(self, 'resend_timeout', 1.0, 'seconds before an unanswered action or reset is sent again', low=0.001)
        declare(self, 'wait_for_subscribers', 0, 'start once ground_truth has this many other subscribers', low=0)
        declare(self, 'observation_topic', '', 'also wait for a subscriber of this topic ('' none)')
        declare(self, 'progress', False, 'print progress k/N on stdout after each episode')
        self.progress = bool(self.get_parameter('progress').value)
        self.episodes = int(self.get_parameter('episodes').value)
        self.steps = int(self.get_parameter('steps').value)
        rate = float(self.get_parameter('rate').value)
        self.n_actions = int(self.get_parameter('n_actions').value)
        self.resend_timeout = float(self.get_parameter('resend_timeout').value)
        self.wait_for = int(self.get_parameter('wait_for_subscribers').value)
        self.obs_topic = str(self.get_parameter('observation_topic').value)
        if self.episodes < 1 or self.steps < 1:
            raise PpsrError(f'episodes and steps must be >= 1, got {self.episodes}, {self.steps}')
        if not np.isfinite(rate) or rate < 0:
            raise PpsrError(f'rate must be finite and >= 0, got {rate}')
        if not 1 <= self.n_actions <= 255:
            raise PpsrError(f'n_actions must be in 1..255, got {self.n_actions}')
        if not self.resend_timeout > 0:
            raise PpsrError(f'resend_timeout must be > 0, got {self.resend_timeout}')
        self.period = 1.0 / rate if rate > 0 else 0.0
        self._rng = np.random.default_rng(int(self.get_parameter('seed').value))

        self._pub = self.create_publisher(Action, 'action', RELIABLE)
        self.create_subscription(GroundTruth, 'ground_truth', self._on_label, RELIABLE)
        self._reset = self.create_client(Reset, 'reset')
        self.done_episodes = 0
        self.done = False
        self.sent = 0
        self.resent = 0
        self._state = 'waiting'  # waiting -> resetting -> stepping -> ... -> done
        self._episode = 0
        self._step = 0  # last step acknowledged
        self._pending: Action | None = None
        self._sent_at = 0.0
        self._next_at = 0.0
        self._settle_until: float | None = None
        self.create_timer(0.001 if self.period == 0 else min(self.period, 0.01), self._tick)

    def _ready(self) -> bool:
        if not self._reset.service_is_ready():
            return False
        if self.wait_for > 0:
            topics = ['ground_truth'] + ([self.obs_topic] if self.obs_topic else [])
            if any(self.count_subscribers(t) < self.wait_for + (t == 'ground_truth') for t in topics):
                return False
            # the simulator and the others matched with our action publisher (a matched count, not the graph)
            if self._pub.get_subscription_count() < 1 + self.wait_for:
                return False
            # graph discovery is per participant: let the other side match too
            now = time.monotonic()
            if self._settle_until is None:
                self._settle_until = now + 0.5
            return now >= self._settle_until
        return True

    def _tick(self) -> None:
        now = time.monotonic()
        if self._state == 'waiting' and self._ready():
            self._start_episode()
        elif self._state == 'stepping':
            if self._pending is None and now >= self._next_at:
                self._send_next(now)
            elif self._pending is not None and now - self._sent_at > self.resend_timeout:
                self._pub.publish(self._pending)
                self._sent_at = now
                self.resent += 1

    def _start_episode(self) -> None:
        self._state = 'resetting'
        self._reset.call_async(Reset.Request()).add_done_callback(self._on_reset_done)

    def _on_reset_done(self, future: Any) -> None:
        try:
            response = future.result()
        except Exception as exc:  # noqa: BLE001 -- a failed call is retried like a refused one
            response, why = None, f'{type(exc).__name__}: {exc}'
        else:
            why = getattr(response, 'message', 'no response')
        if response is None or not response.success:
            self.get_logger().error(f'reset failed ({why}); retrying', throttle_duration_sec=2.0)
            self._state = 'waiting'
            return
        self._episode = int(response.episode)
        self._step = 0
        self._pending = None
        self._next_at = time.monotonic() + self.period
        self._state = 'stepping'

    def _send_next(self, now: float) -> None:
        msg = Action()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = 'explorer'
        msg.episode = self._episode
        msg.step = self._step + 1
        msg.index = int(self._rng.integers(self.n_actions))
        self._pending = msg
        self._sent_at = now
        self._pub.publish(msg)
        self.sent += 1

    def _on_label(self, msg: GroundTruth) -> None:
        p = self._pending
        if self._state != 'stepping' or p is None or msg.episode != p.episode or msg.step != p.step:
            return
        self._step = p.step
        self._pending = None
        self._next_at = time.monotonic() + self.period
        if self._step >= self.steps:
            self.done_episodes += 1
            if self.progress:
                print(f'progress {self.done_episodes}/{self.episodes}', flush=True)
            if self.done_episodes >= self.episodes:
                self._state = 'done'
                self.done = True
            else:
                self._start_episode()


def main(args: list[str] | None = None) -> int:
    """Run ``explorer`` until its episodes are done (exit 0) or SIGINT/SIGTERM."""

    def finished(node: ExplorerNode) -> bool:
        return node.done

    def on_exit(node: ExplorerNode) -> int:
        node.get_logger().info(
            f'explorer: {node.done_episodes}/{node.episodes} episodes, {node.sent} actions sent, '
            f'{node.resent} resent')
        return 0

    return run_node(lambda: ExplorerNode(), args, finished=finished, on_exit=on_exit)


if __name__ == '__main__':
    raise SystemExit(main())
