"""The pose decoded from a model's state, for looking at (``belief_runtime``'s ``pose_estimate``; no rclpy).

A k-nearest-neighbour regression from the state the policy acts on (its state kind, ``ppsr_ros.states``)
to the simulator's true state (the labels), fitted on training traces and stored in the model
(``pose_states``, ``pose_labels``). A decoded pose is the neighbours' mean (a circular mean for a
heading) with their spread as its variance: the same 10-NN regression whose R^2 ``results/evaluation``
reports as belief quality. It is what the state says about the pose, not something the planner uses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from ppsr_ros.traces import Traces

__all__ = ['DECODER_NEIGHBOURS', 'PoseDecoder', 'decoder_pairs']

DECODER_NEIGHBOURS = 10
#: training traces tracked for the decoder, at most (every step of each is a pair)
DECODER_TRACES = 2000
FloatArray = NDArray[np.float64]


def decoder_pairs(tracker, traces: Traces) -> tuple[FloatArray, FloatArray]:  # noqa: ANN001
    """``(states, labels)``: each trace tracked from its first observation, every step a pair."""
    tracker.start(traces.observations[:, 0])
    states, labels = [tracker.states()], [traces.states[:, 0]]
    for t in range(traces.actions.shape[1]):
        tracker.step(traces.actions[:, t], traces.observations[:, t + 1])
        states.append(tracker.states())
        labels.append(traces.states[:, t + 1])
    return np.concatenate(states), np.concatenate(labels).astype(np.float64)


@dataclass
class PoseDecoder:
    """k-NN from states to labels; ``heading`` is the label column that is an angle (or None)."""

    states: FloatArray   # (n, d)
    labels: FloatArray   # (n, s)
    heading: int | None
    neighbours: int = DECODER_NEIGHBOURS

    def __post_init__(self) -> None:
        self.scale = self.states.std(0) + 1e-12
        self._tree = cKDTree(self.states / self.scale)
        self._k = max(1, min(self.neighbours, len(self.states)))

    def decode(self, states: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``(mean, variance)`` of the labels of each state's neighbours, ``(N, s)`` each.

        Raises:
            ValueError: on states of another dimension than the model's.
        """
        x = np.atleast_2d(np.asarray(states, np.float64))
        if x.ndim != 2 or x.shape[1] != self.states.shape[1]:
            raise ValueError(f'states of {x.shape[1]} values for a decoder of {self.states.shape[1]}')
        _, idx = self._tree.query(x / self.scale, k=self._k)
        near = self.labels[np.asarray(idx).reshape(len(x), self._k)]  # (N, k, s)
        mean, var = near.mean(1), near.var(1)
        if self.heading is not None:
            h = near[:, :, self.heading]
            c, s = np.cos(h).mean(1), np.sin(h).mean(1)
            mean[:, self.heading] = np.arctan2(s, c)
            # circular variance as an angle's variance: -2 ln R (R the mean resultant length)
            var[:, self.heading] = -2.0 * np.log(np.clip(np.hypot(c, s), 1e-12, 1.0))
        return mean, var
