"""``room_sim``: the room world as a ROS 2 node (camera ``camera/image_raw``, ``ground_truth``)."""

from __future__ import annotations

from typing import Any

from sensor_msgs.msg import Image

from ppsr_ros.errors import PpsrError
from ppsr_ros.node_util import declare, run_node
from sim_nodes.room import IMAGE_SIZE, LAYOUTS, RoomEnv
from sim_nodes.sim_node import SimNode

__all__ = ['RoomSimNode', 'main']


class RoomSimNode(SimNode):
    """The room simulator. Parameters of :class:`SimNode` plus ``layout`` (``'paper'`` | ``'swapped'``)."""

    obs_type = Image
    obs_topic = 'camera/image_raw'
    default_noise = 0.0

    def __init__(self, **kwargs: Any) -> None:
        self._layout = 'paper'
        super().__init__('room_sim', **kwargs)

    def make_env(self, *, seed: int, noise: float) -> RoomEnv:
        declare(self, 'layout', 'paper', 'room layout', choices=tuple(sorted(LAYOUTS)))
        self._layout = str(self.get_parameter('layout').value)
        if self._layout not in LAYOUTS:
            raise PpsrError(f'parameter layout must be one of {sorted(LAYOUTS)}, got {self._layout!r}')
        if self._start_policy == 'fixed' and self._start_state.shape != (3,):
            raise PpsrError('parameter start_state must be [x, y, theta] for start_policy fixed')
        return RoomEnv(1, layout=self._layout, seed=seed, noise=noise)

    def observation_message(self, header_stamp: Any) -> Image:
        msg = Image()
        msg.header.stamp = header_stamp
        msg.header.frame_id = self._frame_id
        msg.height = IMAGE_SIZE
        msg.width = IMAGE_SIZE
        msg.encoding = 'rgb8'
        msg.is_bigendian = 0
        msg.step = IMAGE_SIZE * 3
        msg.data = self.env.observe()[0].tobytes()
        return msg


def main(args: list[str] | None = None) -> int:
    """Run ``room_sim`` until SIGINT/SIGTERM."""
    return run_node(lambda: RoomSimNode(), args)


if __name__ == '__main__':
    raise SystemExit(main())
