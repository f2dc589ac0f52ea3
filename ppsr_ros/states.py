"""The state the planner sees: how a model turns an episode's actions and observations into it (no rclpy).

Three kinds, each recorded in a model's policy and used alike for its belief points, in the
offline evaluation and in ``belief_runtime``:

``recursive``
    The paper's filter, Eq. (15): the belief is updated step after step from the average initial
    state; the first observation of an episode is not used (no action led to it). It drifts: after
    a few steps it leaves the region of the planner's belief points (README: Planning and acting).
``window-filter``
    Eq. (15) restarted from the average initial state over only the last ``k`` steps, so the state
    is always a ``k``-step belief, where the planner's points are. Early in an episode the window is
    padded with the first observation under the no-op when the world has one (the room: the pose
    does not change, so this is what the robot would have seen); otherwise (the pen) it is shorter.
``window``
    The model's own history-to-state map ``J E[phi_T | h] = history_embedding . phi_H(h)`` applied
    to the last ``k`` observations (padded with the first one early on): non-recursive, the
    regression the P-PSR priors act on. Models whose history features depend on actions cannot
    use it (the padding has no actions). A model learned with ``history_components`` projects each
    observation once, as it comes, and keeps the projections (:class:`ppsr_ros.features.KernelFeatures`).

Every row is computed by the same row functions whatever the batch (:mod:`ppsr_ros._kernels`), so
one live episode and a row of the vectorised evaluation get the same states bit for bit.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ppsr_ros import _kernels
from ppsr_ros.learning import BeliefFilter

if TYPE_CHECKING:
    from ppsr_ros.model import PsrModel

__all__ = ['STATE_KINDS', 'StateTracker', 'window_states']

STATE_KINDS = ('recursive', 'window-filter', 'window')
_WINDOW_ROWS = 256  # rows of the window state computed at once (benchmarks/evaluation_time.py)
FloatArray = NDArray[np.float64]


def window_states(h: FloatArray, hct: FloatArray, hc2: FloatArray, h_scale: float, emb_t: FloatArray,
                  acc: FloatArray | None = None, done: int = 0) -> FloatArray:
    """The ``window`` state of each row of stacked observations ``h`` ``(n, k D)``: ``embedding . phi_H(h)``.

    ``hct`` is the history centres transposed over the bandwidth squared, ``hc2`` their squared norms
    and ``h_scale`` ``1 / (2 sigma^2)`` (the halves of the squared distance), ``emb_t`` the embedding
    transposed ``(n_H + 1, d)``. Each row is computed alone, in a fixed order (:mod:`ppsr_ros._kernels`).
    ``acc``: the sums ``h[:, :done] @ hct[:done]`` already formed (:func:`ppsr_ros._kernels.dots`); the
    rest is summed on from them, which gives the state bit for bit as summing at once.
    """
    hh = (h * h).sum(axis=1)  # each row's squared norm as numpy sums it (the live row: _kernels.window_one)
    if acc is None:
        return _kernels.window_rows(h, hct, hc2, hh, h_scale, emb_t)
    return _kernels.window_rows(h[:, done:], hct[done:], hc2, hh, h_scale, emb_t, acc)


class StateTracker:
    """The planner's state of ``n`` episodes (see the module docstring for the kinds).

    Args:
        filt: the model's belief filter (Eq. 15).
        kind: one of :data:`STATE_KINDS`.
        k: window length (the model's history length).
        pad_action: the world's no-op, used to pad the ``window-filter`` early on (None: no padding).
        hist_centres, sigma_hist, embedding: the history features and ``history_embedding`` (``window``).
        hist_projection: ``(D, r)``, the history observations' projection when the model has one (``window``).

    Raises:
        ValueError: on an unknown kind, or ``window`` without the history map.
    """

    def __init__(self, filt: BeliefFilter, kind: str, *, k: int, pad_action: int | None = None,
                 hist_centres: FloatArray | None = None, sigma_hist: float | None = None,
                 embedding: FloatArray | None = None, hist_projection: FloatArray | None = None) -> None:
        if kind not in STATE_KINDS:
            raise ValueError(f'unknown state kind {kind!r}; expected one of {STATE_KINDS}')
        if k < 1:
            raise ValueError(f'the window needs k >= 1, got {k}')
        self.filter = filt
        self.kind = kind
        self.k = int(k)
        self.pad_action = pad_action
        self.obs_dim = int(filt.obs_centres.shape[1])
        self._proj: FloatArray | None = None
        self._width = self.obs_dim  # values the window keeps of each observation
        if kind == 'window':
            if hist_centres is None or sigma_hist is None or embedding is None:
                raise ValueError('the window state needs the history centres, bandwidth and embedding')
            if hist_projection is not None:
                self._proj = np.ascontiguousarray(hist_projection, np.float64)
                if self._proj.ndim != 2 or self._proj.shape[0] != self.obs_dim:
                    raise ValueError(f'a history projection of shape {self._proj.shape} does not take '
                                     f'{self.obs_dim} observation values')
                self._width = self._proj.shape[1]
            c = np.asarray(hist_centres, np.float64)
            if c.shape[1] != self.k * self._width:
                raise ValueError(f'history centres of {c.shape[1]} values do not stack k = {k} observations '
                                 f'of {self._width}')
            s2 = float(sigma_hist) ** 2
            self._hct = np.ascontiguousarray(c.T / s2)
            self._hc2 = (c * c).sum(1) / (2.0 * s2)
            self._h_scale = 1.0 / (2.0 * s2)
            self._emb_t = np.ascontiguousarray(np.asarray(embedding, np.float64).T)  # (nH, d)
        self.n = 0

    @classmethod
    def from_model(cls, model: PsrModel, kind: str | None = None) -> StateTracker:
        """The tracker of a model's policy state kind (or of ``kind``).

        Raises:
            ValueError: when the model cannot give that kind (e.g. ``window`` with action-conditioned histories).
        """
        from ppsr_ros.worlds import get_world

        kind = kind or model.state_kind
        a = model.arrays
        if kind == 'window' and a['hist_codes'].size:
            raise ValueError('the window state needs history features without actions (history_actions = False)')
        return cls(model.make_filter(), kind, k=int(model.meta['k']), pad_action=get_world(model.meta['world']).noop,
                   hist_centres=a['hist_centres'], sigma_hist=float(model.meta['bandwidths']['history']),
                   embedding=a['history_embedding'], hist_projection=a.get('hist_projection'))

    @property
    def dim(self) -> int:
        return self.filter.dim

    # -- episodes ----------------------------------------------------------------------------------
    def start(self, obs: FloatArray) -> None:
        """Start ``n`` episodes from their first observations ``(n, D)`` (scaled as the learner sees them)."""
        obs = self._check(obs)
        n = len(obs)
        self.n = n
        if self.kind == 'recursive':
            self._belief = np.tile(self.filter.initial, (n, 1))
        elif self.kind == 'window-filter':
            e, tot = self.filter._responses(obs)
            self._e = np.repeat(e[:, None, :], self.k, axis=1)
            self._tot = np.repeat(tot[:, None], self.k, axis=1)
            self._act = np.full((n, self.k), 0 if self.pad_action is None else self.pad_action, np.intp)
            self._count = np.full(n, self.k if self.pad_action is not None else 0, np.int64)
        else:
            # each row's last k observations in a ring: slot _oldest[i] holds row i's oldest (the next to be
            # overwritten); a step writes one observation instead of shifting the window (10,000 rows of
            # 3 x 300 values: 27 ms a step shifted, 6 ms in the ring)
            self._obs = np.repeat(self._project(obs)[:, None, :], self.k, axis=1)
            self._oldest = np.zeros(n, np.intp)
            self._ahead = np.zeros(n, np.int8)  # 1: prepared for the next window, 2: for this one
            self._acc: FloatArray | None = None

    def prepare(self, rows: NDArray[np.intp] | None = None) -> None:
        """Sum, for the ``window`` state of the episodes ``rows``, what their next window holds already.

        The next window's older ``k - 1`` observations are known before its newest one comes; their
        share of the history kernel's sums (two thirds of the state's arithmetic at ``k = 3``) is formed
        here, and :meth:`states` after the next :meth:`step` sums on from it, bit for bit as at once.
        The live runtime calls it once its action is out, so that the next image waits only for its
        own share. It keeps ``n`` rows of history-centre sums. Other kinds and ``k = 1``: nothing to do.
        """
        if self.kind != 'window' or self.k == 1:
            return
        idx = np.arange(self.n) if rows is None else np.asarray(rows, np.intp)
        m = (self.k - 1) * self._width
        if self._acc is None:
            self._acc = np.zeros((self.n, self._hct.shape[1]))
        self._acc[idx] = _kernels.dots(self._windows(idx)[:, 1:].reshape(len(idx), m), self._hct[:m])
        self._ahead[idx] = 1

    def step(self, actions: NDArray[np.integer], obs: FloatArray, rows: NDArray[np.intp] | None = None) -> None:
        """Condition the episodes ``rows`` (all when omitted) on the action taken and what followed."""
        obs = self._check(obs)
        actions = np.asarray(actions, np.intp)
        if rows is None and self.n == 1 and self.kind == 'window' and len(obs) == 1 and actions.size == 1:
            self._step_one(0, obs)  # the live step: the one row's test first
            return
        idx = np.arange(self.n) if rows is None else np.asarray(rows, np.intp)
        actions = actions.reshape(-1)
        if len(obs) != len(idx) or len(actions) != len(idx):
            raise ValueError(f'{len(actions)} actions and {len(obs)} observations for {len(idx)} episodes')
        if self.kind == 'recursive':
            self._belief[idx], _ = self.filter.update_batch(self._belief[idx], actions, obs)
        elif self.kind == 'window-filter':
            if len(actions) and (actions.min() < 0 or actions.max() >= len(self.filter._ops_flat)):
                raise ValueError(f'action out of range 0..{len(self.filter._ops_flat) - 1}')
            e, tot = self.filter._responses(obs)
            self._e[idx] = np.concatenate([self._e[idx, 1:], e[:, None, :]], axis=1)
            self._tot[idx] = np.concatenate([self._tot[idx, 1:], tot[:, None]], axis=1)
            self._act[idx] = np.concatenate([self._act[idx, 1:], actions[:, None]], axis=1)
            self._count[idx] = np.minimum(self._count[idx] + 1, self.k)
        elif len(idx) == 1:
            self._step_one(int(idx[0]), obs)
        else:
            self._obs[idx, self._oldest[idx]] = self._project(obs)
            self._oldest[idx] = (self._oldest[idx] + 1) % self.k
            self._ahead[idx] = np.where(self._ahead[idx] == 1, 2, 0)

    def _step_one(self, i: int, obs: FloatArray) -> None:
        """The live step of a ``window`` row: its observation projected into the ring in one compiled call, the rest
        in Python scalars, the same writes as a batch's (6.5 against 17 us hot, in process; with the live
        row's test first in :meth:`step`, 9 against 11 us in a walk)."""
        oldest = int(self._oldest[i])
        project = self._proj is not None
        obs = obs if obs.flags.c_contiguous else np.ascontiguousarray(obs)
        _kernels.ring_write(self._obs[i], oldest, obs, self._proj if project else obs, project)
        self._oldest[i] = (oldest + 1) % self.k
        self._ahead[i] = 2 if self._ahead[i] == 1 else 0

    def states(self, rows: NDArray[np.intp] | None = None) -> FloatArray:
        """``(len(rows), d)`` states of the episodes ``rows`` (all when omitted)."""
        if rows is None and self.n == 1 and self.kind == 'window':
            return self._state_one(0)
        idx = np.arange(self.n) if rows is None else np.asarray(rows, np.intp)
        if self.kind == 'recursive':
            return self._belief[idx].copy()
        if self.kind == 'window-filter':
            f = self.filter
            b = np.tile(f.initial, (len(idx), 1))
            count = self._count[idx]
            for j in range(self.k):
                valid = j >= self.k - count
                nxt, bad = _kernels.filter_rows(np.ascontiguousarray(self._e[idx, j]),
                                                np.ascontiguousarray(self._tot[idx, j]), f._ops_flat,
                                                np.ascontiguousarray(self._act[idx, j]), b, f.beta_inf, f.initial,
                                                f._inf_norm)
                f.resets += int((bad & valid).sum())
                b = np.where(valid[:, None], nxt, b)
            return b
        done = (self.k - 1) * self._width
        if len(idx) == 1:
            return self._state_one(int(idx[0]))
        # in shares of at most _WINDOW_ROWS rows, of equal sizes (a share of a few rows is slow: the centres
        # are read as often as for a full one): each row's state is computed alone whatever the share, and a
        # share's (rows, history centres) temporaries stay in cache (10,000 rows at once: 160 MB each)
        out = np.empty((len(idx), self._emb_t.shape[1]))
        ready = self._ahead[idx] == 2  # prepared: only the newest observation's share is left to sum
        for part, prepared in ((np.flatnonzero(~ready), False), (np.flatnonzero(ready), True)):
            for at in np.array_split(part, -(-len(part) // _WINDOW_ROWS)) if len(part) else ():
                share = idx[at]
                acc = self._acc[share] if prepared else None
                out[at] = window_states(self._windows(share).reshape(len(share), -1), self._hct, self._hc2,
                                        self._h_scale, self._emb_t, acc, done)
        return out

    def _state_one(self, i: int) -> FloatArray:
        """The live step's ``window`` state of row ``i``: one compiled call from its ring, the same arithmetic as a
        batch's row (one warm row of the projected room model: 31 against 44 us, the window, its norm and the
        arrays around it in numpy)."""
        prepared = bool(self._ahead[i] == 2)
        return _kernels.window_one(self._obs[i], int(self._oldest[i]), self._hct, self._hc2, self._h_scale,
                                   self._emb_t, self._acc[i] if prepared else self._hc2, prepared)

    def _project(self, obs: FloatArray) -> FloatArray:
        """What the window keeps of each observation: itself, or its projection (row by row, in a fixed order)."""
        return obs if self._proj is None else _kernels.dots(obs, self._proj)

    def _windows(self, rows: NDArray[np.intp]) -> FloatArray:
        """``(len(rows), k, D)`` (``k, r`` projected): each row's last ``k`` observations, oldest first."""
        if len(rows) == 1:  # the live step's prepare: the ring by two slices, not a gather
            i = int(rows[0])
            oldest = int(self._oldest[i])
            return np.concatenate((self._obs[i, oldest:], self._obs[i, :oldest]))[None]
        return self._obs[rows[:, None], (self._oldest[rows, None] + np.arange(self.k)) % self.k]

    def _check(self, obs: FloatArray) -> FloatArray:
        obs = np.asarray(obs, np.float64)
        obs = obs.reshape(len(obs), -1) if obs.ndim > 1 else obs.reshape(1, -1)
        if obs.shape[1] != self.obs_dim:
            raise ValueError(f'observations of {obs.shape[1]} values; the model expects {self.obs_dim}')
        return obs
