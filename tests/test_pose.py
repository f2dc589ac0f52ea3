"""The pose decoder stored in a model (``ppsr_ros.pose``): what the state says about the true pose,
checked against the simulator's ground truth; damaged decoder arrays are refused when loading."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ppsr_ros.errors import ModelError
from ppsr_ros.evaluation import simulate_traces
from ppsr_ros.model import load_model
from ppsr_ros.pose import PoseDecoder


def _angle(a: np.ndarray) -> np.ndarray:
    return np.abs(np.angle(np.exp(1j * a)))


def test_the_decoded_pose_beats_the_best_constant_on_held_out_walks(small_room_model: Path) -> None:
    model = load_model(small_room_model)
    decoder = model.pose_decoder()
    assert decoder is not None and model.meta['pose']['state'] == model.state_kind
    walks = simulate_traces('room', 1500, 8, layout='paper', seed=4242)  # starts no training draw uses
    tracker = model.make_tracker()
    tracker.start(walks.observations[:, 0])
    for t in range(walks.actions.shape[1]):
        tracker.step(walks.actions[:, t], walks.observations[:, t + 1])
    mean, var = decoder.decode(tracker.states())
    true = walks.states[:, -1]
    err = np.hypot(*(mean[:, :2] - true[:, :2]).T)
    constant = np.hypot(*(decoder.labels[:, :2].mean(0) - true[:, :2]).T)  # the best constant in the mean
    assert err.mean() < 0.8 * constant.mean(), (err.mean(), constant.mean())
    heading = _angle(mean[:, 2] - true[:, 2])
    assert heading.mean() < 0.8 * (np.pi / 2), heading.mean()  # a constant heading errs pi/2 on average
    # the variance means something: where the neighbours agree, the estimate is nearer the truth
    spread = var[:, :2].sum(1)
    assert err[spread <= np.median(spread)].mean() < err[spread > np.median(spread)].mean()
    assert (var >= 0).all() and np.isfinite(var).all()


def test_decode_refuses_states_of_another_size() -> None:
    rng = np.random.default_rng(0)
    decoder = PoseDecoder(rng.normal(size=(50, 3)), rng.uniform(-3, 3, size=(50, 3)), heading=2)
    with pytest.raises(ValueError, match='states of 4 values'):
        decoder.decode(np.zeros(4))
    mean, var = decoder.decode(decoder.states[:2])
    assert mean.shape == var.shape == (2, 3) and (np.abs(mean[:, 2]) <= np.pi).all()


@pytest.mark.parametrize('damage', ['drop_labels', 'shape', 'nan', 'meta'])
def test_a_damaged_decoder_is_refused(tmp_path: Path, small_room_model: Path, damage: str) -> None:
    model = load_model(small_room_model)
    arrays = dict(model.arrays)
    meta = dict(model.meta)
    if damage == 'drop_labels':
        del arrays['pose_labels']
    elif damage == 'shape':
        arrays['pose_labels'] = arrays['pose_labels'][:, :2]
    elif damage == 'nan':
        arrays['pose_states'] = arrays['pose_states'].copy()
        arrays['pose_states'][3, 0] = np.nan
    else:
        meta['pose'] = 'window'
    path = tmp_path / 'damaged.npz'
    with open(path, 'wb') as f:
        np.savez_compressed(f, meta=np.array(json.dumps(meta)), **arrays)
    with pytest.raises(ModelError, match='pose'):
        load_model(path)
