"""``pen_sim``: the pen world as a ROS 2 node (``tactile/pressures``, ``ground_truth``)."""

from __future__ import annotations

from typing import Any

from ppsr_msgs.msg import TactilePressures

from ppsr_ros.errors import PpsrError
from ppsr_ros.node_util import run_node
from sim_nodes.pen import FINGERS, TAXELS, PenEnv
from sim_nodes.sim_node import SimNode

__all__ = ['PenSimNode', 'main']


class PenSimNode(SimNode):
    """The pen simulator, with the parameters of :class:`SimNode` (``start_state`` = [angle])."""

    world = 'pen'
    obs_type = TactilePressures
    obs_topic = 'tactile/pressures'
    default_noise = 0.02

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('pen_sim', **kwargs)

    def make_env(self, *, seed: int, noise: float) -> PenEnv:
        if self._start_policy == 'fixed' and self._start_state.shape != (1,):
            raise PpsrError('parameter start_state must be [angle] for start_policy fixed')
        return PenEnv(1, seed=seed, noise=noise)

    def observation_message(self, header_stamp: Any) -> TactilePressures:
        msg = TactilePressures()
        msg.header.stamp = header_stamp
        msg.header.frame_id = self._frame_id
        msg.episode = self.episode
        msg.step = self.step
        msg.pressures = [float(v) for v in self.env.observe()[0]]
        msg.fingers = FINGERS
        msg.taxels_per_finger = TAXELS
        return msg


def main(args: list[str] | None = None) -> int:
    """Run ``pen_sim`` until SIGINT/SIGTERM."""
    return run_node(lambda: PenSimNode(), args)


if __name__ == '__main__':
    raise SystemExit(main())
