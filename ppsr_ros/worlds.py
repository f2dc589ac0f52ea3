"""A world as one record: what learning, planning and evaluation need to know about a task (no rclpy).

Each record says how to build the vectorised environment, how its observations are scaled for the
learner, its label metric, its no-op (if any), the actions a greedy policy may take, its rewards
under each reward scheme, the goal test and the exact optimum. Modules ask the record instead of
branching on the world's name.

The environment (``make_env(n, *, layout, seed, noise, first_id)``) has ``poses``, ``collided``,
``reset``, ``observe``, ``step(actions, rows=...)`` and ``ids`` (``first_id + arange(n)``); robot
``i``'s sensor noise must be a function of the seed, its id and its draw alone
(:mod:`sim_nodes.streams`), so that the evaluation can run any share of its starts in another process.

Reward schemes (a planning option recorded in the model):

``paper``
    The paper's values. Room (V-D): +100 and terminal when the mean image colour is within 0.2 of
    blue, -1000 for a bump, -100 when facing another wall. Pen: +100 within 10 deg, -10 at the stop.
``scaled``
    Room: +100 goal, -10 bump, no facing-wall penalty (a -1000 bump averaged over k neighbours
    swamps the goal signal). Pen: as ``paper``.

In both, the goal wins over a bump on the same transition: a forward move that reaches the goal
while touching the wall is +100 and terminal (the paper's bookkeeping scored it -1000).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sim_nodes import pen as pen_world
from sim_nodes import room as room_world

__all__ = ['BAD_OBSERVATION_KINDS', 'REWARD_SCHEMES', 'WORLDS', 'BadObservation', 'World', 'get_world', 'register']

FloatArray = NDArray[np.float64]
REWARD_SCHEMES = ('paper', 'scaled')
#: ``f(observations, states, collided, raw=None) -> (rewards, goal)``
RewardFn = Callable[..., tuple[FloatArray, NDArray[np.bool_]]]


class BadObservation(ValueError):
    """An observation message the world cannot use; ``kind`` is one of :data:`BAD_OBSERVATION_KINDS`."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


#: what can be wrong with an observation message (the runtime counts rejections by these kinds)
BAD_OBSERVATION_KINDS = ('encoding', 'size', 'non_finite', 'length')


@dataclass(frozen=True)
class World:
    """The record of one world (see the module docstring)."""

    name: str
    make_env: Callable[..., Any]                     # (n, *, layout, seed, noise, first_id) -> env
    obs_scale: float                                 # raw observation / obs_scale = what the learner sees
    label_metric: str                                # for label_vectors
    n_actions: int
    state_dim: int
    noop: int | None                                 # an action that changes nothing, or None
    make_rewards: Callable[[str, str], RewardFn]     # (layout, scheme) -> reward function
    optimal: Callable[..., tuple[NDArray[np.int64], NDArray[np.int64]]]  # (starts, *, layout, max_steps) ->
    #   (fewest steps, -1: none; a lower bound the search proved, equal where exact)
    layouts: tuple[str, ...] = ('paper',)
    defaults: dict[str, Any] = field(default_factory=dict)  # model sizes: n_basis, n_obs_centres, history_components
    obs_topic: str = ''                              # the observation topic, relative to the namespace
    obs_type: str = ''                               # its message type (pkg/msg/Name)
    obs_dim: int = 0                                 # values per observation
    decode: Callable[[Any], FloatArray] | None = None  # message -> observation as the learner sees it;
    #   raises BadObservation saying what is wrong with the message
    node_module: str = ''                            # the simulator node (``python -m``) that ``ppsr record`` starts
    labels: Callable[[FloatArray], FloatArray] | None = None  # states -> label vectors (Euclidean = label metric)
    goal_in_view: Callable[[FloatArray], bool] | None = None  # one observation -> the goal is seen (the
    #   runtime stops there); None: the goal is judged on the true state only
    max_steps: int = 100                             # the evaluation's default step cap
    colour: Callable[[Any, int], dict[str, Any]] | None = None  # (traces, step) -> scatter colours of a figure
    probe_action: tuple[int, str] = (0, '')          # an action whose effect on the belief a figure draws
    heading_index: int | None = None                 # the state's angle on the circle (a heading), if any
    pose_axes: tuple[str, ...] = ()                  # what each state value is as a planar pose (x, y, yaw):
    #   the simulators' ``pose`` and the runtime's ``pose_estimate`` (geometry_msgs) put them there

    def observation(self, msg: Any) -> FloatArray:
        """The observation of one message (rosbags or rclpy: the same fields), checked.

        Raises:
            ValueError: saying what is wrong (size, encoding, non-finite values).
        """
        if self.decode is None:
            raise BadObservation('size', f'the {self.name} world has no observation messages')
        obs = self.decode(msg)
        if obs.shape != (self.obs_dim,):
            raise BadObservation('length', f'{obs.size} observation values, expected {self.obs_dim}')
        if not np.isfinite(obs).all():
            raise BadObservation('non_finite', 'non-finite observation values')
        return obs

    def label(self, state: Any) -> FloatArray:
        """A ground-truth state, checked: ``state_dim`` finite values.

        Raises:
            ValueError: saying what is wrong.
        """
        values = np.asarray(state, dtype=np.float64).reshape(-1)
        if values.shape != (self.state_dim,):
            raise ValueError(f'state of {values.size} values, expected {self.state_dim}')
        if not np.isfinite(values).all():
            raise ValueError('non-finite state values')
        return values

    @property
    def allowed(self) -> list[int]:
        """What a greedy policy may choose: every action but the no-op (it can fix the robot for good)."""
        return [a for a in range(self.n_actions) if a != self.noop]

    def rewards(self, layout: str = 'paper', scheme: str = 'paper') -> RewardFn:
        """The reward function of a layout and scheme.

        Raises:
            ValueError: on an unknown scheme or layout.
        """
        if scheme not in REWARD_SCHEMES:
            raise ValueError(f'unknown reward scheme {scheme!r}; expected one of {REWARD_SCHEMES}')
        if layout not in self.layouts:
            raise ValueError(f'unknown layout {layout!r} of the {self.name} world; expected one of {self.layouts}')
        return self.make_rewards(layout, scheme)


WORLDS: dict[str, World] = {}


def register(world: World) -> World:
    """Add a world record (tests register small ones)."""
    WORLDS[world.name] = world
    return world


def get_world(name: str) -> World:
    """The record of a world.

    Raises:
        ValueError: for a world nobody registered.
    """
    try:
        return WORLDS[name]
    except KeyError:
        raise ValueError(f'unknown world {name!r}; known: {sorted(WORLDS)}') from None


# -- the room -------------------------------------------------------------------------------------
_ROOM_PENALTIES = {'paper': (-1000.0, -100.0), 'scaled': (-10.0, 0.0)}


def _room_rewards(layout: str, scheme: str) -> RewardFn:
    w = room_world.RoomWorld(layout)
    bump, facing = _ROOM_PENALTIES[scheme]

    def rewards(obs: FloatArray, states: FloatArray, collided: NDArray[np.bool_],
                raw: NDArray[np.uint8] | None = None) -> tuple[FloatArray, NDArray[np.bool_]]:
        images = raw if raw is not None else np.rint(np.asarray(obs).reshape(-1, 10, 10, 3) * 255.0)
        images = np.asarray(images, np.uint8).reshape(-1, 10, 10, 3)
        mean = room_world.mean_colour(images)
        goal = room_world.goal_mask(images, mean=mean)
        r = np.where(w.facing_other_wall(images, mean=mean), facing, 0.0)
        r = np.where(collided, bump, r)
        return np.where(goal, 100.0, r), goal

    return rewards


def _room_env(n: int, *, layout: str = 'paper', seed: int = 0, noise: float | None = None,
              first_id: int = 0) -> room_world.RoomEnv:
    return room_world.RoomEnv(n, layout=layout, seed=seed, first_id=first_id,
                              **({} if noise is None else {'noise': noise}))


def _room_optimal(starts: FloatArray, *, layout: str = 'paper', max_steps: int = 200
                  ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    from ppsr_ros.optimal import room_optimum

    return room_optimum(starts, layout=layout, max_steps=max_steps)


def _decode_image(msg: Any) -> FloatArray:
    h, w = room_world.IMAGE_SIZE, room_world.IMAGE_SIZE
    if msg.encoding != 'rgb8':
        raise BadObservation('encoding', f'image encoding {msg.encoding!r:.20}, expected rgb8')
    if msg.height != h or msg.width != w or msg.step != 3 * w:
        raise BadObservation('size', f'image is {msg.width}x{msg.height} {msg.encoding} with rows of {msg.step} '
                             f'bytes, expected {w}x{h} rgb8 with rows of {3 * w}')
    data = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    if data.size != 3 * w * h:
        raise BadObservation('size', f'image of {data.size} bytes, expected {3 * w * h}')
    return data.astype(np.float64) / 255.0


def _room_labels(states: FloatArray) -> FloatArray:
    """``(x / 10, y / 10, cos theta, sin theta)``: position in units of 10, heading on the circle (chord
    distance, so -179 deg and 179 deg are close)."""
    return np.stack([states[:, 0] / 10.0, states[:, 1] / 10.0, np.cos(states[:, 2]), np.sin(states[:, 2])], 1)


def _room_goal_in_view(obs: FloatArray) -> bool:
    return room_world.is_goal_scaled(obs)


def _room_colour(traces: Any, step: int) -> dict[str, Any]:
    """The mean colour of the image at ``step``."""
    return {'c': np.clip(traces.observations[:, step].reshape(len(traces), -1, 3).mean(1), 0, 1)}


# -- the pen --------------------------------------------------------------------------------------
def _pen_rewards(layout: str, scheme: str) -> RewardFn:
    def rewards(obs: FloatArray, states: FloatArray, collided: NDArray[np.bool_],
                raw: FloatArray | None = None) -> tuple[FloatArray, NDArray[np.bool_]]:
        return pen_world.rewards(np.asarray(states)[:, 0], collided)

    return rewards


def _pen_env(n: int, *, layout: str = 'paper', seed: int = 0, noise: float | None = None,
             first_id: int = 0) -> pen_world.PenEnv:
    return pen_world.PenEnv(n, seed=seed, first_id=first_id, **({} if noise is None else {'noise': noise}))


def _pen_optimal(starts: FloatArray, *, layout: str = 'paper', max_steps: int = 200
                 ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    from ppsr_ros.optimal import pen_optimal_steps

    steps = pen_optimal_steps(np.asarray(starts).reshape(-1), max_steps=max_steps)
    return steps, steps  # exact


def _decode_pressures(msg: Any) -> FloatArray:
    if msg.fingers != pen_world.FINGERS or msg.taxels_per_finger != pen_world.TAXELS:
        raise BadObservation('length', f'{msg.fingers} fingers x {msg.taxels_per_finger} taxels, '
                             f'expected {pen_world.FINGERS} x {pen_world.TAXELS}')
    return np.asarray(msg.pressures, dtype=np.float64).reshape(-1)


def _pen_labels(states: FloatArray) -> FloatArray:
    """``angle / 30 deg`` (the pen stops at +-90 deg; it does not wrap)."""
    return states[:, :1] / np.deg2rad(30.0)


def _pen_colour(traces: Any, step: int) -> dict[str, Any]:
    """The true angle at ``step``."""
    return {'c': np.rad2deg(traces.states[:, step, 0]), 'cmap': 'viridis'}


# the room's history map projects each image on its 56 leading principal axes: the fewest that keep 99 % of the
# variance of the recorded images (both layouts' 1000-episode bags; 37 keep 98 %, 126 keep 99.9 %). Chosen by that
# rule before any closed loop ran; the closed loop then found no loss against all 300 values on either layout and
# 2.2 x faster evaluation (results/evaluation/screen_no_memory/NOTES.md). The pen's 12 values are left as they are.
_ROOM_HISTORY_COMPONENTS = 56
register(World('room', _room_env, 255.0, 'room', room_world.N_ACTIONS, 3, 1, _room_rewards, _room_optimal,
               layouts=tuple(room_world.LAYOUTS),
               defaults={'n_basis': 2000, 'n_obs_centres': 500, 'history_components': _ROOM_HISTORY_COMPONENTS},
               obs_topic='camera/image_raw', obs_type='sensor_msgs/msg/Image',
               obs_dim=3 * room_world.IMAGE_SIZE ** 2, decode=_decode_image, node_module='sim_nodes.room_node',
               labels=_room_labels, goal_in_view=_room_goal_in_view, max_steps=100, colour=_room_colour,
               probe_action=(2, 'turn +15 deg'), heading_index=2, pose_axes=('x', 'y', 'yaw')))
register(World('pen', _pen_env, 1.0, 'pen', pen_world.N_ACTIONS, 1, None, _pen_rewards, _pen_optimal,
               defaults={'n_basis': 342, 'n_obs_centres': 12}, obs_topic='tactile/pressures',
               obs_type='ppsr_msgs/msg/TactilePressures', obs_dim=pen_world.FINGERS * pen_world.TAXELS,
               decode=_decode_pressures, node_module='sim_nodes.pen_node', labels=_pen_labels, max_steps=30,
               colour=_pen_colour, probe_action=(1, 'push +5 deg'), pose_axes=('yaw',)))
