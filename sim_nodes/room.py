"""The room-navigation world of the paper's section V-B, in numpy and one numba loop (no ROS).

Domain
    A 45 x 45 room, walls 4 units high, a square obstacle in the middle. Coordinates are
    ``x, y`` in ``[0, 45]``, heading ``theta`` in radians, counter-clockwise from ``+x``,
    wrapped to ``[-pi, pi)``.

    ``paper`` layout (the swapped one exchanges blue <-> magenta and green <-> yellow)::

                      north wall (y = 45): blue
             +------------------------------------------+
             |                                          |
      west   |             +----------+                 |  east
      (x=0)  |             | obstacle |                 |  (x=45)
      green  |             |  (cyan)  |                 |  red
             |             +----------+                 |
             |                                          |
             +------------------------------------------+
               south (y = 0): yellow for x < 22.5, magenta for x >= 22.5

Dynamics
    Six actions in the paper's product order, ``index = 3 * forward + turn``: forward in
    ``{0, 1}`` unit, turn in ``{0: -15 deg, 1: 0 deg, 2: +15 deg}``. The robot turns first and then
    moves along its new heading. It is a square of half-width ``MARGIN``; a move that would bring it
    into a wall stops it at the contact point (no penetration) and sets the bump flag ``collided``.

Sensing
    A forward pinhole camera at height 2 with a 45 deg field of view both ways renders a 10 x 10 RGB
    image. Each column casts one ray through its pixel centre; the first wall hit gives the colour and
    the depth along the optical axis. Each pixel's colour is the wall colour weighted by the fraction
    of the pixel's vertical extent the wall covers, the rest being ceiling (upper half) or floor
    (lower half). This box filter makes the image a continuous function of the distance, so that
    motion towards or away from a wall changes the boundary rows gradually instead of not at all
    (a 1-unit step towards a wall 20-30 units away often changed no pixel when each pixel
    was sampled at its centre).

Everything is vectorised over N robots; the one-robot API is the same code with N = 1, so the two
agree exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np
from numpy.typing import NDArray

from sim_nodes.streams import ObservationNoise

__all__ = [
    'ACTIONS',
    'COLOURS',
    'GOAL_BOUNDS',
    'IMAGE_SHAPE',
    'LAYOUTS',
    'MARGIN',
    'ROOM_SIZE',
    'RoomEnv',
    'RoomWorld',
    'goal_mask',
    'is_goal',
    'is_goal_scaled',
    'mean_colour',
    'rewards',
    'wrap_angle',
]

ROOM_SIZE = 45.0
WALL_HEIGHT = 4.0
CAMERA_HEIGHT = 2.0
FOV = np.deg2rad(45.0)
IMAGE_SIZE = 10
IMAGE_SHAPE = (IMAGE_SIZE, IMAGE_SIZE, 3)
MARGIN = 0.5
OBSTACLE = (17.5, 27.5, 17.5, 27.5)  # x_min, x_max, y_min, y_max
TURN = np.deg2rad(15.0)
N_ACTIONS = 6
#: ``ACTIONS[i] = (forward_units, turn_radians)``
ACTIONS: tuple[tuple[float, float], ...] = tuple(
    (float(f), float(t * TURN)) for f in (0, 1) for t in (-1, 0, 1)
)

COLOURS: dict[str, tuple[float, float, float]] = {
    'red': (1.0, 0.0, 0.0),
    'green': (0.0, 1.0, 0.0),
    'blue': (0.0, 0.0, 1.0),
    'yellow': (1.0, 1.0, 0.0),
    'magenta': (1.0, 0.0, 1.0),
    'cyan': (0.0, 1.0, 1.0),
}
FLOOR = (0.35, 0.35, 0.35)
CEILING = (0.65, 0.65, 0.65)

# Wall segments by name: north, east, south-west half, south-east half, west, obstacle.
LAYOUTS: dict[str, dict[str, str]] = {
    'paper': {
        'north': 'blue', 'east': 'red', 'south_w': 'yellow', 'south_e': 'magenta',
        'west': 'green', 'obstacle': 'cyan',
    },
    'swapped': {
        'north': 'magenta', 'east': 'red', 'south_w': 'green', 'south_e': 'blue',
        'west': 'yellow', 'obstacle': 'cyan',
    },
}
_SEGMENTS = ('north', 'east', 'south_w', 'south_e', 'west', 'obstacle')

#: goal: mean image colour within this RGB distance of blue (paper V-D)
GOAL_DISTANCE = 0.2
#: where goal poses can be, per layout: a position box and a heading arc (centre, half-width) that
#: hold every goal pose. Of 4,000,000 poses sampled near the goal wall, the paper layout's goal
#: poses have y >= 38.72 and headings within 73.6 deg of north (the nearest is at 6.28 from the wall,
#: facing it: the wall must fill ~76 % of the image); the swapped layout's x >= 20.26, y <= 6.28, within
#: 72.8 deg of south. The box keeps a margin of 0.2 units and the arc 2 deg. An admissible bound of the
#: exact optimum (ppsr_ros.optimal) rests on it; tests/test_optimal.py checks it on sampled goal poses.
GOAL_BOUNDS: dict[str, dict[str, tuple[float, float] | float]] = {
    'paper': {'x': (0.0, 45.0), 'y': (38.5, 45.0), 'heading': np.pi / 2, 'half_width': np.deg2rad(76.0)},
    'swapped': {'x': (20.0, 45.0), 'y': (0.0, 6.5), 'heading': -np.pi / 2, 'half_width': np.deg2rad(75.0)},
}

FloatArray = NDArray[np.float64]


def wrap_angle(theta: NDArray[np.float64] | float) -> NDArray[np.float64]:
    """Wrap angles to ``[-pi, pi)``."""
    return (np.asarray(theta, dtype=np.float64) + np.pi) % (2.0 * np.pi) - np.pi


def mean_colour(images: NDArray[np.uint8]) -> NDArray[np.float64]:
    """``(..., 3)`` mean RGB of each image, in ``[0, 1]`` (exact integer sums, then one division).

    Args:
        images: ``(..., 10, 10, 3)`` uint8 images.

    Raises:
        ValueError: for images of another dtype.
    """
    images = np.asarray(images)
    if images.dtype != np.uint8:  # the worlds render uint8; another type is refused, not summed as it comes
        raise ValueError(f'mean_colour takes uint8 images, got {images.dtype}')
    lead = images.shape[:-3]
    flat = np.ascontiguousarray(images.reshape(-1, int(np.prod(images.shape[-3:]))))
    sums = np.empty((len(flat), 3), np.int64)
    _channel_sums(flat, sums)
    return (sums.astype(np.float64) / (flat.shape[1] // 3 * 255.0)).reshape(*lead, 3)


@nb.njit(cache=True, nogil=True)
def _channel_sums(flat, out):  # noqa: ANN001, ANN202
    """Each row's exact integer sum of each channel (pixels interleaved RGB).

    A compiled loop, ten times faster than numpy's integer reduction over a strided axis; the float32
    matrix product it replaces was as fast but started OpenBLAS threads, whose spinning after each
    call took a core from the compiled kernels' threads (the evaluation's state: 15 % slower).
    """
    for r in range(flat.shape[0]):
        red = green = blue = 0
        for p in range(0, flat.shape[1], 3):
            red += flat[r, p]
            green += flat[r, p + 1]
            blue += flat[r, p + 2]
        out[r, 0] = red
        out[r, 1] = green
        out[r, 2] = blue


def _near(mean: NDArray[np.float64], colour: tuple[float, float, float]) -> NDArray[np.bool_]:
    d = mean - np.array(colour)
    return np.sqrt((d * d).sum(axis=-1)) <= GOAL_DISTANCE


def goal_mask(images: NDArray[np.uint8], *, mean: NDArray[np.float64] | None = None) -> NDArray[np.bool_]:
    """True where the mean colour of an image is within 0.2 (RGB, in [0, 1]) of blue.

    Args:
        images: ``(..., 10, 10, 3)`` uint8 images.
        mean: the images' :func:`mean_colour`, when the caller has it already.
    """
    return _near(mean_colour(images) if mean is None else mean, COLOURS['blue'])


def is_goal(image: NDArray[np.uint8]) -> bool:
    """``goal_mask`` of one ``(10, 10, 3)`` (or flat) uint8 image, with the same exact result.

    The runtime checks every live image; this skips the batch machinery (~3 us against ~15 us).
    The channel sums are exact integers here too, divided once by the same number (:func:`_near_sums`).
    """
    flat = np.asarray(image).reshape(-1, 3)
    sums = flat.sum(axis=0, dtype=np.int64)
    return bool(_near_sums(sums[0], sums[1], sums[2], flat.shape[0], _BLUE, GOAL_DISTANCE))


def is_goal_scaled(obs: NDArray[np.float64]) -> bool:
    """:func:`is_goal` of one image given as its bytes over 255 (flat float64, as the runtime's decoder and the
    learner see it), with the same exact result: each value rounded back to its byte, the channel sums exact
    integers, then the same test (:func:`_near_sums`), in one compiled call (about 2 against 11 us through
    ``np.rint``, the cast and :func:`is_goal`; the runtime tests every live image).
    """
    obs = np.ascontiguousarray(obs, dtype=np.float64).reshape(-1)
    if obs.size % 3:
        raise ValueError(f'{obs.size} values are not whole RGB pixels')
    return bool(_goal_scaled(obs, _BLUE, GOAL_DISTANCE))


_BLUE = np.array(COLOURS['blue'])


@nb.njit(cache=True, nogil=True)
def _near_sums(s0, s1, s2, pixels, colour, limit):  # noqa: ANN001, ANN202
    """One image's test from its exact channel sums: :func:`_near` of their mean, in its order (each difference
    squared and summed in channel order, the root against ``limit``)."""
    scale = pixels * 255.0
    d0, d1, d2 = s0 / scale - colour[0], s1 / scale - colour[1], s2 / scale - colour[2]
    return np.sqrt(0.0 + d0 * d0 + d1 * d1 + d2 * d2) <= limit


@nb.njit(cache=True, nogil=True)
def _goal_scaled(obs, colour, limit):  # noqa: ANN001, ANN202
    n = obs.shape[0] // 3
    s0, s1, s2 = 0, 0, 0
    for i in range(n):  # a byte: what np.rint and the cast to uint8 give (bytes over 255 round back exactly)
        s0 += np.int64(np.rint(obs[3 * i] * 255.0)) & 0xFF
        s1 += np.int64(np.rint(obs[3 * i + 1] * 255.0)) & 0xFF
        s2 += np.int64(np.rint(obs[3 * i + 2] * 255.0)) & 0xFF
    return _near_sums(s0, s1, s2, n, colour, limit)


def rewards(world: RoomWorld, images: NDArray[np.uint8], collided: NDArray[np.bool_]
            ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """The navigation task of paper V-D, from what the robot observes.

    +100 (and the episode ends) when the image's mean colour is within 0.2 of blue, -1000 when the
    step bumped into a wall, -100 when directly facing another wall (mean colour within 0.2 of its
    colour), 0 otherwise.

    Returns:
        ``(rewards, goal)``.
    """
    mean = mean_colour(images)
    goal = _near(mean, COLOURS['blue'])
    r = np.where(goal, 100.0, 0.0)
    r = np.where(~goal & world.facing_other_wall(images, mean=mean), -100.0, r)
    r = np.where(collided, -1000.0, r)
    return r, goal


@dataclass(frozen=True)
class RoomWorld:
    """Geometry, dynamics and camera of one room layout (stateless; vectorised over N poses).

    Args:
        layout: ``'paper'`` or ``'swapped'``.
    """

    layout: str = 'paper'

    def __post_init__(self) -> None:
        if self.layout not in LAYOUTS:
            raise ValueError(f'unknown room layout {self.layout!r}; expected one of {sorted(LAYOUTS)}')

    # -- model: colours -------------------------------------------------------------------------
    @property
    def segment_colours(self) -> NDArray[np.float64]:
        """``(6, 3)`` RGB of the segments north, east, south_w, south_e, west, obstacle."""
        names = LAYOUTS[self.layout]
        return np.array([COLOURS[names[s]] for s in _SEGMENTS], dtype=np.float64)

    def wall_colour(self, segment: str) -> tuple[float, float, float]:
        """RGB colour of a named wall segment."""
        return COLOURS[LAYOUTS[self.layout][segment]]

    # -- model: dynamics ------------------------------------------------------------------------
    def step(self, poses: FloatArray, actions: NDArray[np.integer]) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Apply one action to each pose.

        Args:
            poses: ``(N, 3)`` array of ``x, y, theta``.
            actions: ``(N,)`` action indices in ``0..5``.

        Returns:
            The new ``(N, 3)`` poses and the ``(N,)`` bump flags.

        Raises:
            ValueError: on an action index out of range.
        """
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        actions = np.asarray(actions).reshape(-1)
        if actions.shape[0] != poses.shape[0]:
            raise ValueError(f'{actions.shape[0]} actions for {poses.shape[0]} poses')
        if actions.size and (actions.min() < 0 or actions.max() >= N_ACTIONS):
            raise ValueError(f'action index out of range 0..{N_ACTIONS - 1}: {actions}')
        forward = (actions // 3).astype(np.float64)
        turn = (actions % 3 - 1).astype(np.float64) * TURN
        theta = wrap_angle(poses[:, 2] + turn)
        dx, dy = np.cos(theta) * forward, np.sin(theta) * forward
        t = _free_fraction(poses[:, 0], poses[:, 1], dx, dy)
        collided = (forward > 0) & (t < 1.0)
        new = np.empty_like(poses)
        new[:, 0] = poses[:, 0] + t * dx
        new[:, 1] = poses[:, 1] + t * dy
        new[:, 2] = theta
        return new, collided

    def is_free(self, xy: FloatArray) -> NDArray[np.bool_]:
        """True where a robot centred at ``xy`` (``(N, 2)``) touches no wall."""
        x, y = xy[:, 0], xy[:, 1]
        inside = (x >= MARGIN) & (x <= ROOM_SIZE - MARGIN) & (y >= MARGIN) & (y <= ROOM_SIZE - MARGIN)
        x0, x1, y0, y1 = OBSTACLE
        in_obstacle = (x > x0 - MARGIN) & (x < x1 + MARGIN) & (y > y0 - MARGIN) & (y < y1 + MARGIN)
        return inside & ~in_obstacle

    def sample_poses(self, rng: np.random.Generator, n: int) -> FloatArray:
        """``n`` poses uniform over the free space, headings uniform in ``[-pi, pi)``."""
        out = np.empty((n, 3))
        filled = 0
        while filled < n:
            k = 2 * (n - filled) + 8
            xy = rng.uniform(MARGIN, ROOM_SIZE - MARGIN, size=(k, 2))
            xy = xy[self.is_free(xy)][: n - filled]
            out[filled:filled + len(xy), :2] = xy
            filled += len(xy)
        out[:, 2] = rng.uniform(-np.pi, np.pi, size=n)
        return out

    # -- model: sensing -------------------------------------------------------------------------
    def render(self, poses: FloatArray) -> NDArray[np.uint8]:
        """Render the camera image of each pose.

        Args:
            poses: ``(N, 3)`` array of ``x, y, theta``.

        Returns:
            ``(N, 10, 10, 3)`` uint8 RGB images, row 0 at the top, column 0 at the left.
        """
        image = self.render_float(poses)
        image *= 255.0
        return np.rint(image, out=image).astype(np.uint8)

    def render_float(self, poses: FloatArray) -> FloatArray:
        """As :meth:`render`, colours as floats in ``[0, 1]``."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        n = poses.shape[0]
        half = np.tan(FOV / 2.0)
        # normalised image coordinates of column centres (left = +1) and row edges (top = +1)
        u = 1.0 - (2.0 * np.arange(IMAGE_SIZE) + 1.0) / IMAGE_SIZE
        offsets = np.arctan(u * half)  # (10,) ray angle relative to heading, left positive
        angles = poses[:, 2:3] + offsets[None, :]  # (N, 10)
        dist, segment = _cast(poses[:, 0:1], poses[:, 1:2], np.cos(angles), np.sin(angles))
        depth = dist * np.cos(offsets)[None, :]  # along the optical axis
        # the wall spans [-CAMERA_HEIGHT, WALL_HEIGHT - CAMERA_HEIGHT] / depth in tangent units
        top = (WALL_HEIGHT - CAMERA_HEIGHT) / (depth * half)  # (N, 10) normalised image y
        bottom = -CAMERA_HEIGHT / (depth * half)
        edges = 1.0 - 2.0 * np.arange(IMAGE_SIZE + 1) / IMAGE_SIZE  # (11,) from +1 down to -1
        row_hi, row_lo = edges[:-1], edges[1:]  # (10,)
        overlap = (
            np.minimum(row_hi[None, :, None], top[:, None, :])
            - np.maximum(row_lo[None, :, None], bottom[:, None, :])
        )
        coverage = np.clip(overlap / (2.0 / IMAGE_SIZE), 0.0, 1.0)  # (N, rows, cols)
        wall_rgb = self.segment_colours[segment]  # (N, cols, 3)
        background = np.where(
            (np.arange(IMAGE_SIZE) < IMAGE_SIZE // 2)[:, None], np.array(CEILING)[None, :], np.array(FLOOR)[None, :]
        )  # (rows, 3)
        # cov * wall + (1 - cov) * background, the same arithmetic with contiguous operands and one
        # temporary (broadcasting the size-1 channel axis of cov is what made this slow)
        cov = np.repeat(coverage[..., None], 3, axis=3)
        image = cov * wall_rgb[:, None, :, :]
        np.subtract(1.0, cov, out=cov)
        cov *= background[None, :, None, :]
        image += cov
        return image.reshape(n, IMAGE_SIZE, IMAGE_SIZE, 3)

    def facing_other_wall(self, images: NDArray[np.uint8], *, mean: NDArray[np.float64] | None = None
                          ) -> NDArray[np.bool_]:
        """True where the image's mean colour is within 0.2 of a wall colour other than blue.

        ``mean``: the images' :func:`mean_colour`, when the caller has it already.
        """
        mean = mean_colour(images) if mean is None else mean
        names = set(LAYOUTS[self.layout].values()) - {'blue'}
        return np.logical_or.reduce([_near(mean, COLOURS[c]) for c in sorted(names)])


def _free_fraction(x: FloatArray, y: FloatArray, dx: FloatArray, dy: FloatArray) -> FloatArray:
    """Largest ``t`` in ``[0, 1]`` such that the robot stays clear of every wall along ``t * (dx, dy)``."""
    t = np.ones_like(x)
    lo, hi = MARGIN, ROOM_SIZE - MARGIN
    with np.errstate(divide='ignore', invalid='ignore'):
        for pos, d in ((x, dx), (y, dy)):
            t = np.where(d > 0, np.minimum(t, (hi - pos) / d), t)
            t = np.where(d < 0, np.minimum(t, (lo - pos) / d), t)
        # obstacle, grown by the margin: slab entry time of the segment
        x0, x1, y0, y1 = OBSTACLE
        tx0, tx1 = (x0 - MARGIN - x) / dx, (x1 + MARGIN - x) / dx
        ty0, ty1 = (y0 - MARGIN - y) / dy, (y1 + MARGIN - y) / dy
        inside_x = (x > x0 - MARGIN) & (x < x1 + MARGIN)
        inside_y = (y > y0 - MARGIN) & (y < y1 + MARGIN)
        tx_near = np.where(dx == 0, np.where(inside_x, -np.inf, np.inf), np.minimum(tx0, tx1))
        tx_far = np.where(dx == 0, np.where(inside_x, np.inf, -np.inf), np.maximum(tx0, tx1))
        ty_near = np.where(dy == 0, np.where(inside_y, -np.inf, np.inf), np.minimum(ty0, ty1))
        ty_far = np.where(dy == 0, np.where(inside_y, np.inf, -np.inf), np.maximum(ty0, ty1))
    t_enter = np.maximum(tx_near, ty_near)
    t_exit = np.minimum(tx_far, ty_far)
    hits = (t_enter <= t_exit) & (t_enter >= 0.0) & (t_enter < t)
    t = np.where(hits, t_enter, t)
    return np.clip(t, 0.0, 1.0)


def _cast(x: FloatArray, y: FloatArray, cx: FloatArray, cy: FloatArray) -> tuple[FloatArray, NDArray[np.intp]]:
    """Distance to the first wall along each ray and the index of the segment hit.

    Rays start inside the room (outside the obstacle); every ray hits an outer wall.
    """
    with np.errstate(divide='ignore', invalid='ignore'):
        tx = np.where(cx > 0, (ROOM_SIZE - x) / cx, np.where(cx < 0, -x / cx, np.inf))
        ty = np.where(cy > 0, (ROOM_SIZE - y) / cy, np.where(cy < 0, -y / cy, np.inf))
        x0, x1, y0, y1 = OBSTACLE
        ax0, ax1 = (x0 - x) / cx, (x1 - x) / cx
        ay0, ay1 = (y0 - y) / cy, (y1 - y) / cy
        near = np.maximum(np.minimum(ax0, ax1), np.minimum(ay0, ay1))
        far = np.minimum(np.maximum(ax0, ax1), np.maximum(ay0, ay1))
    hit_x = tx <= ty
    dist = np.where(hit_x, tx, ty)
    hx = x + dist * cx
    segment = np.where(
        hit_x,
        np.where(cx > 0, 1, 4),  # east / west
        np.where(cy > 0, 0, np.where(hx < ROOM_SIZE / 2, 2, 3)),  # north / south halves
    )
    obstacle = np.isfinite(near) & (near <= far) & (near > 0) & (near < dist)
    dist = np.where(obstacle, near, dist)
    segment = np.where(obstacle, 5, segment)
    return dist, segment.astype(np.intp)


class RoomEnv:
    """N rooms stepped together; the environment of the data generator, the evaluation and the node.

    Args:
        n: number of robots.
        layout: ``'paper'`` or ``'swapped'``.
        seed: seed of the start-pose and noise streams.
        noise: standard deviation of additive Gaussian pixel noise, in uint8 units (0 = none).
        first_id: id of the first robot: robot ``i``'s noise depends on the seed, its id and how many
            images it has seen, not on the others (:mod:`sim_nodes.streams`); a share of a larger
            evaluation takes the ids of its starts there.
    """

    def __init__(self, n: int = 1, *, layout: str = 'paper', seed: int | None = 0, noise: float = 0.0,
                 first_id: int = 0) -> None:
        self._noise = ObservationNoise(n, seed=seed, noise=noise, first_id=first_id)
        self.world = RoomWorld(layout)
        self.n = n
        self.noise = self._noise.sd
        self.ids = self._noise.ids
        self._rng = np.random.default_rng(seed)
        self.poses = self.world.sample_poses(self._rng, n)
        self.collided = np.zeros(n, dtype=bool)

    def reset(self, poses: FloatArray | None = None, *, mask: NDArray[np.bool_] | None = None) -> NDArray[np.uint8]:
        """Start new episodes: random free poses from the seed stream, or the given ones.

        Args:
            poses: ``(n, 3)`` poses (or ``(k, 3)`` for the ``k`` robots selected by ``mask``).
            mask: which robots to reset; all when omitted.

        Returns:
            The images of all robots.

        Raises:
            ValueError: when a given pose is not in the free space or not finite.
        """
        idx = np.arange(self.n) if mask is None else np.flatnonzero(mask)
        if poses is None:
            new = self.world.sample_poses(self._rng, len(idx))
        else:
            new = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
            if new.shape[0] != len(idx):
                raise ValueError(f'{new.shape[0]} poses for {len(idx)} robots')
            if not np.all(np.isfinite(new)):
                raise ValueError('start pose is not finite')
            if not np.all(self.world.is_free(new[:, :2])):
                raise ValueError(f'start pose not in free space: {new[~self.world.is_free(new[:, :2])][0]}')
            new = new.copy()
            new[:, 2] = wrap_angle(new[:, 2])
        self.poses[idx] = new
        self.collided[idx] = False
        return self.observe()

    def step(self, actions: NDArray[np.integer], *, rows: NDArray[np.intp] | None = None) -> NDArray[np.uint8]:
        """Advance every robot by its action; returns the new images.

        With ``rows``, only those robots move (``actions`` has one entry per row) and only their
        images are returned: the evaluation stops paying for finished episodes.
        """
        idx = np.arange(self.n) if rows is None else np.asarray(rows)
        self.poses[idx], self.collided[idx] = self.world.step(self.poses[idx], actions)
        return self._observe(idx)

    def observe(self) -> NDArray[np.uint8]:
        """Images of the current poses (with pixel noise when configured)."""
        return self._observe(np.arange(self.n))

    def _observe(self, idx: NDArray[np.intp]) -> NDArray[np.uint8]:
        poses = self.poses[idx]
        if self.noise == 0.0:
            return self.world.render(poses)
        image = self._noise.add(self.world.render_float(poses) * 255.0, idx)
        return np.clip(np.rint(image), 0, 255).astype(np.uint8)
