"""Counter-based random streams: the noise of robot ``i`` at its ``t``-th observation is a function of
``(seed, i, t)`` alone (no rclpy).

So a robot's episode is the same whichever other robots are simulated beside it, and whichever of
them have finished: the evaluation can split its starts across processes (``ppsr evaluate
--scheduler``) and get, start for start, the outcome of one process. The generator is SplitMix64
(Steele, Lea and Flood 2014) on the counter ``(seed, robot, draw, index)``, vectorised over robots
and indices in numpy; normals by Box-Muller from two 53-bit uniforms.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ['ObservationNoise', 'counter_integers', 'counter_normal', 'counter_uniform', 'counter_word', 'stream_key']

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_ROBOT = np.uint64(0xD1B54A32D192ED03)
_DRAW = np.uint64(0xAEF17502108EF2D9)


def _mix(z: NDArray[np.uint64]) -> NDArray[np.uint64]:
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


def stream_key(seed: int | None, salt: int) -> np.uint64:
    """The 64-bit key of a stream: from ``seed`` and ``salt``, or random when ``seed`` is None."""
    if seed is None:
        return np.uint64(np.random.default_rng().integers(0, 2**63))
    with np.errstate(over='ignore'):
        return _mix(np.array([(int(seed) * 0x9E3779B1 + salt) % 2**64], np.uint64))[0]


def _bits(key: np.uint64, robots: NDArray[np.integer], draws: NDArray[np.integer], m: int) -> NDArray[np.uint64]:
    """``(len(robots), m)`` 64-bit words, one per (robot, draw, index)."""
    with np.errstate(over='ignore'):
        r = np.asarray(robots, np.uint64)[:, None] * _ROBOT
        d = np.asarray(draws, np.uint64)[:, None] * _DRAW
        j = np.arange(m, dtype=np.uint64)[None, :] * _GOLDEN
        return _mix(_mix(key ^ r ^ d) + j)


def counter_normal(key: np.uint64, robots: NDArray[np.integer], draws: NDArray[np.integer], m: int
                   ) -> NDArray[np.float64]:
    """``(len(robots), m)`` standard normals: row ``i`` a function of ``(key, robots[i], draws[i])`` only."""
    words = _bits(key, robots, draws, 2 * m)
    scale = 1.0 / 2.0**53
    u1 = ((words[:, 0::2] >> np.uint64(11)).astype(np.float64) + 1.0) * scale  # (0, 1]
    u2 = (words[:, 1::2] >> np.uint64(11)).astype(np.float64) * scale          # [0, 1)
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)


def counter_integers(key: np.uint64, robots: NDArray[np.integer], draws: NDArray[np.integer], high: int
                     ) -> NDArray[np.int64]:
    """One integer in ``0..high-1`` per robot, a function of ``(key, robot, draw)`` only."""
    words = _bits(key, robots, draws, 1)[:, 0]
    return ((words >> np.uint64(11)).astype(np.float64) * (high / 2.0**53)).astype(np.int64)


def counter_uniform(key: np.uint64, robots: NDArray[np.integer], draws: NDArray[np.integer]) -> NDArray[np.float64]:
    """One uniform in ``[0, 1)`` (53 bits) per robot, a function of ``(key, robot, draw)`` only."""
    words = _bits(key, robots, draws, 1)[:, 0]
    return (words >> np.uint64(11)).astype(np.float64) * (1.0 / 2.0**53)


_MASK = (1 << 64) - 1


def _mix_int(z: int) -> int:
    z = ((z ^ (z >> 30)) * int(_M1)) & _MASK
    z = ((z ^ (z >> 27)) * int(_M2)) & _MASK
    return z ^ (z >> 31)


def counter_word(key: np.uint64, robot: int, draw: int) -> int:
    """The 53-bit word of ``(key, robot, draw)`` that :func:`counter_uniform` and :func:`counter_integers`
    turn into their draw, in Python integers: one row without numpy's per-call cost (the live runtime).
    ``word * 2**-53`` is the uniform, ``int(word * (high / 2**53))`` the integer, bit for bit."""
    z = int(key) ^ ((int(robot) * int(_ROBOT)) & _MASK) ^ ((int(draw) * int(_DRAW)) & _MASK)
    return _mix_int(_mix_int(z)) >> 11


class ObservationNoise:
    """Gaussian observation noise of ``n`` robots: robot ``i``'s ``t``-th draw a function of ``(seed, id, t)`` alone.

    The robots' ids are ``first_id + 0 .. n - 1`` (a share of the starts simulated elsewhere keeps its
    ids, so its noise); each robot's draw counter advances once per observation it is given.

    Raises:
        ValueError: on ``n < 1`` or a negative or non-finite ``noise``.
    """

    def __init__(self, n: int, *, seed: int | None, noise: float, first_id: int = 0) -> None:
        if n < 1:
            raise ValueError(f'n must be >= 1, got {n}')
        if noise < 0 or not np.isfinite(noise):
            raise ValueError(f'noise must be finite and >= 0, got {noise}')
        self.sd = float(noise)
        self.ids = first_id + np.arange(n, dtype=np.int64)
        self._key = stream_key(seed, 1)
        self._draws = np.zeros(n, dtype=np.int64)

    def add(self, clean: NDArray[np.float64], rows: NDArray[np.intp]) -> NDArray[np.float64]:
        """``clean`` (one observation per robot of ``rows``) plus ``sd`` times their next standard normals."""
        z = counter_normal(self._key, self.ids[rows], self._draws[rows], int(np.prod(clean.shape[1:])))
        self._draws[rows] += 1
        return clean + self.sd * z.reshape(clean.shape)
