"""``room_sim``: the room world as a ROS 2 node (camera ``camera/image_raw``, ``ground_truth``)."""

from __future__ import annotations

from typing import Any

from sensor_msgs.msg import Image
from visualization_msgs.msg import Marker, MarkerArray

from ppsr_ros.errors import PpsrError
from ppsr_ros.node_util import declare, run_node
from sim_nodes.room import COLOURS, GOAL_BOUNDS, IMAGE_SIZE, LAYOUTS, OBSTACLE, ROOM_SIZE, WALL_HEIGHT, RoomEnv
from sim_nodes.sim_node import SimNode

__all__ = ['RoomSimNode', 'main']


class RoomSimNode(SimNode):
    """The room simulator. Parameters of :class:`SimNode` plus ``layout`` (``'paper'`` | ``'swapped'``)."""

    world = 'room'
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


    def markers(self) -> MarkerArray:
        """The walls in their layout's colours, the obstacle, and the box that holds every goal pose."""
        half, wall = ROOM_SIZE / 2, 0.2
        x0, x1, y0, y1 = OBSTACLE
        boxes = {  # segment -> (centre x, centre y, size x, size y)
            'north': (half, ROOM_SIZE, ROOM_SIZE, wall), 'east': (ROOM_SIZE, half, wall, ROOM_SIZE),
            'south_w': (half / 2, 0.0, half, wall), 'south_e': (1.5 * half, 0.0, half, wall),
            'west': (0.0, half, wall, ROOM_SIZE), 'obstacle': ((x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0)}
        goal = GOAL_BOUNDS[self._layout]
        out = MarkerArray()
        for i, (name, (cx, cy, sx, sy)) in enumerate([*boxes.items(), ('goal', (
                sum(goal['x']) / 2, sum(goal['y']) / 2, goal['x'][1] - goal['x'][0], goal['y'][1] - goal['y'][0]))]):
            m = Marker(ns='goal' if name == 'goal' else 'walls', id=i, type=Marker.CUBE, action=Marker.ADD)
            m.header.frame_id = self._frame_id
            m.pose.position.x, m.pose.position.y = float(cx), float(cy)
            m.pose.position.z = 0.01 if name == 'goal' else WALL_HEIGHT / 2
            m.scale.x, m.scale.y, m.scale.z = float(sx), float(sy), 0.02 if name == 'goal' else WALL_HEIGHT
            r, g, b = COLOURS['blue'] if name == 'goal' else COLOURS[LAYOUTS[self._layout][name]]
            m.color.r, m.color.g, m.color.b, m.color.a = r, g, b, 0.3 if name == 'goal' else 1.0
            m.text = name
            out.markers.append(m)
        return out


def main(args: list[str] | None = None) -> int:
    """Run ``room_sim`` until SIGINT/SIGTERM."""
    return run_node(lambda: RoomSimNode(), args)


if __name__ == '__main__':
    raise SystemExit(main())
