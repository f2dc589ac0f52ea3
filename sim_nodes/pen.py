"""The pen-rotation world of the paper's section V-E, in pure numpy (no ROS).

Domain
    A pen held between the fingertips; its angle ``phi`` (radians) lies in ``[-pi/2, pi/2]``,
    0 = pointing straight forward.

Dynamics
    Six pushes against a table edge, in this order (index: rotation, where it acts)::

        0: -5 deg   everywhere            1: +5 deg   everywhere
        2: -15 deg  while |phi| <= 60 deg 3: +15 deg  while |phi| <= 60 deg
        4: -30 deg  while |phi| <= 20 deg 5: +30 deg  while |phi| <= 20 deg

    Outside its region a push slides off and does nothing. A rotation past +-90 deg stops at the
    limit and sets the bump flag. So at every angle at least one push acts (the small ones), and
    when the pen points straight forward all six do: random pushes move the pen away from the
    centre quickly and it lingers where fewer pushes act, the sampling bias of the paper.

Sensing
    ``FINGERS`` fingertips with ``TAXELS`` taxels each. Taxel ``k`` has a preferred orientation
    ``alpha_k`` of the pen's axis (evenly spaced on the doubled-angle circle) and reads
    ``0.1 + 0.8 * exp(KAPPA * (cos(2 psi - alpha_k) - 1))`` plus Gaussian noise, where ``psi`` is the
    pen angle saturated to +-90 deg beyond ``ALIAS``: the pen lies flat against the fingers there, and
    the two extreme regions, ``phi > ALIAS`` and ``phi < -ALIAS``, give identical readings.

Vectorised over N pens; the one-pen API is the same code with N = 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sim_nodes.streams import ObservationNoise

__all__ = ['ALIAS', 'FINGERS', 'GOAL', 'N_ACTIONS', 'PUSHES', 'TAXELS', 'PenEnv', 'PenWorld', 'rewards']

FINGERS = 3
TAXELS = 4
N_ACTIONS = 6
LIMIT = np.pi / 2
ALIAS = np.deg2rad(75.0)
KAPPA = 2.0
#: ``PUSHES[i] = (rotation, acts while |phi| <= reach)`` in radians
PUSHES: tuple[tuple[float, float], ...] = tuple(
    (float(np.deg2rad(sign * step)), float(np.deg2rad(reach)))
    for step, reach in ((5.0, 90.0), (15.0, 60.0), (30.0, 20.0))
    for sign in (-1.0, 1.0)
)
_ROTATION = np.array([p[0] for p in PUSHES])
_REACH = np.array([p[1] for p in PUSHES])
_ALPHA = np.linspace(0.0, 2.0 * np.pi, FINGERS * TAXELS, endpoint=False)

FloatArray = NDArray[np.float64]

#: the pen task: point the pen straight forward, within this angle
GOAL = np.deg2rad(10.0)


def rewards(angles: FloatArray, collided: NDArray[np.bool_]) -> tuple[FloatArray, NDArray[np.bool_]]:
    """The pen task: +100 (episode ends) within +-10 deg of straight forward, -10 for a push into the
    +-90 deg stop, 0 otherwise. The goal is judged on the true angle (the learning label): single
    noisy tactile readings do not decide it reliably, so unlike the room this reward is not a function
    of one observation."""
    goal = np.abs(np.asarray(angles).reshape(-1)) <= GOAL
    r = np.where(goal, 100.0, np.where(collided, -10.0, 0.0))
    return r, goal


@dataclass(frozen=True)
class PenWorld:
    """Dynamics and tactile sensing of the pen (stateless; vectorised over N angles)."""

    def acts(self, angles: FloatArray) -> NDArray[np.bool_]:
        """``(N, 6)``: whether each push changes each angle (before the +-90 deg stop)."""
        angles = np.asarray(angles, dtype=np.float64).reshape(-1)
        return np.abs(angles)[:, None] <= _REACH[None, :] + 1e-12

    def step(self, angles: FloatArray, actions: NDArray[np.integer]) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Apply one push to each pen; returns the new angles and the bump flags.

        Raises:
            ValueError: on an action index out of range.
        """
        angles = np.asarray(angles, dtype=np.float64).reshape(-1)
        actions = np.asarray(actions).reshape(-1)
        if actions.shape[0] != angles.shape[0]:
            raise ValueError(f'{actions.shape[0]} actions for {angles.shape[0]} pens')
        if actions.size and (actions.min() < 0 or actions.max() >= N_ACTIONS):
            raise ValueError(f'action index out of range 0..{N_ACTIONS - 1}: {actions}')
        active = np.abs(angles) <= _REACH[actions] + 1e-12
        target = angles + np.where(active, _ROTATION[actions], 0.0)
        new = np.clip(target, -LIMIT, LIMIT)
        return new, new != target

    def sample_angles(self, rng: np.random.Generator, n: int) -> FloatArray:
        """``n`` angles uniform in ``[-90 deg, 90 deg]``."""
        return rng.uniform(-LIMIT, LIMIT, size=n)

    def pressures(self, angles: FloatArray) -> FloatArray:
        """Noise-free ``(N, FINGERS * TAXELS)`` readings, row-major by finger."""
        angles = np.asarray(angles, dtype=np.float64).reshape(-1)
        psi = np.where(np.abs(angles) > ALIAS, LIMIT, angles)  # +-90 deg are the same axis
        return 0.1 + 0.8 * np.exp(KAPPA * (np.cos(2.0 * psi[:, None] - _ALPHA[None, :]) - 1.0))


class PenEnv:
    """N pens stepped together.

    Args:
        n: number of pens.
        seed: seed of the start-angle and noise streams.
        noise: standard deviation of the Gaussian taxel noise.
        first_id: id of the first pen (its noise stream; see :class:`sim_nodes.room.RoomEnv`).
    """

    def __init__(self, n: int = 1, *, seed: int | None = 0, noise: float = 0.02, first_id: int = 0) -> None:
        self._noise = ObservationNoise(n, seed=seed, noise=noise, first_id=first_id)
        self.world = PenWorld()
        self.n = n
        self.noise = self._noise.sd
        self.ids = self._noise.ids
        self._rng = np.random.default_rng(seed)
        self.angles = self.world.sample_angles(self._rng, n)
        self.collided = np.zeros(n, dtype=bool)

    @property
    def poses(self) -> FloatArray:
        """``(n, 1)`` states, the same shape convention as the room's ``(n, 3)`` poses."""
        return self.angles[:, None]

    def reset(self, angles: FloatArray | None = None, *, mask: NDArray[np.bool_] | None = None) -> FloatArray:
        """Start new episodes: random angles from the seed stream, or the given ones.

        Raises:
            ValueError: when a given angle is outside ``[-90 deg, 90 deg]`` or not finite.
        """
        idx = np.arange(self.n) if mask is None else np.flatnonzero(mask)
        if angles is None:
            new = self.world.sample_angles(self._rng, len(idx))
        else:
            new = np.asarray(angles, dtype=np.float64).reshape(-1)
            if new.shape[0] != len(idx):
                raise ValueError(f'{new.shape[0]} angles for {len(idx)} pens')
            if not np.all(np.isfinite(new)) or np.any(np.abs(new) > LIMIT + 1e-12):
                raise ValueError(f'start angle outside [-pi/2, pi/2]: {new}')
        self.angles[idx] = new
        self.collided[idx] = False
        return self.observe()

    def step(self, actions: NDArray[np.integer], *, rows: NDArray[np.intp] | None = None) -> FloatArray:
        """Advance every pen by its push; returns the new readings (only ``rows``' when given)."""
        idx = np.arange(self.n) if rows is None else np.asarray(rows)
        self.angles[idx], self.collided[idx] = self.world.step(self.angles[idx], actions)
        return self._observe(idx)

    def observe(self) -> FloatArray:
        """Readings of the current angles, with the configured noise."""
        return self._observe(np.arange(self.n))

    def _observe(self, idx: NDArray[np.intp]) -> FloatArray:
        clean = self.world.pressures(self.angles[idx])
        if self.noise == 0.0:
            return clean
        return self._noise.add(clean, idx)
