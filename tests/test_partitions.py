"""Training from partitions (one bag each) equals training in memory; on a Dask cluster too, a killed
worker included (README: Training on a cluster)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO

from ppsr_ros.errors import BagError
from ppsr_ros.learning import PriorPSR, SpectralPSR
from ppsr_ros.model import load_model
from ppsr_ros.partitions import BagPartitions, SerialRunner, TracesSource
from ppsr_ros.traces import load_episodes, make_traces, subsample

BAGS = [str(REPO / 'bags' / 'room_paper'), str(REPO / 'bags' / 'room_swapped')]
SMALL = dict(dim=4, n_basis=200, n_obs_centres=40, random_state=3)
FITTED = ('J_', 'beta_star_', 'beta_inf_', 'operators_', 'history_embedding_', 'singular_values_')


def _in_memory(paths: list[str], n: int, seed: int):  # noqa: ANN202
    episodes, _ = load_episodes(paths, 'room', min_steps=7)
    return subsample(make_traces(episodes, 7), n, seed)


def _relative(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / max(np.abs(a).max(), 1e-300))


@pytest.mark.slow
@pytest.mark.parametrize('components', [0, 12])
def test_partitions_in_this_process_are_the_in_memory_model_bit_for_bit(components: int) -> None:
    # P-PSR: the spectral path and the priors' rows too (the worker-kill test below fits a spectral one); with
    # and without a projection of the history observations
    def make() -> PriorPSR:
        return PriorPSR(**SMALL, max_iter=25, history_components=components)

    memory = make().fit(_in_memory(BAGS, 1200, 5))
    with BagPartitions(BAGS, world='room', k=3, runner=SerialRunner(), traces=1200, seed=5) as source:
        assert source.n_traces == 1200 and source.load_report.episodes == 500
        parts = make().fit_source(source)
    for name in FITTED:
        assert np.array_equal(getattr(memory, name), getattr(parts, name)), name
    assert np.array_equal(memory.features_.test_centres, parts.features_.test_centres)
    assert np.array_equal(memory.features_.hist_centres, parts.features_.hist_centres)
    if components:
        assert np.array_equal(memory.features_.hist_projection, parts.features_.hist_projection)
        assert parts.features_.hist_centres.shape[1] == 3 * components
    assert memory.features_.sigma_obs == parts.features_.sigma_obs
    # the same traces with one bag left out: another model (a partition that is lost cannot go unnoticed)
    with BagPartitions(BAGS[:1], world='room', k=3, runner=SerialRunner(), traces=1200, seed=5) as source:
        fewer = make().fit_source(source)
    assert not np.allclose(memory.operators_, fewer.operators_)


def test_partition_rows_and_samples_are_those_of_the_traces_read_together() -> None:
    traces = _in_memory(BAGS, 900, 2)
    with BagPartitions(BAGS, world='room', k=3, runner=SerialRunner(), traces=900, seed=2) as source:
        idx = np.array([899, 0, 450, 451, 3, 898])  # out of order, across the bag boundary
        want = {'a': ('hist_obs', idx), 'b': ('label', idx), 'c': ('mid_act', idx[:2])}
        got, expected = source.rows(3, want), TracesSource(traces).rows(3, want)
        for name in want:
            assert np.array_equal(got[name], expected[name]), name
        keys = source.row_keys(3, 6, False)
        assert all(len(v) == 900 for v in keys.values())
        sample, direct = source.sample(100, 9), subsample(traces, 100, 9)
        assert np.array_equal(sample.observations, direct.observations)
        assert np.array_equal(sample.episode, direct.episode)
        with pytest.raises(ValueError, match='k = 3, not 2'):
            source.rows(2, want)


def test_a_damaged_partition_is_named(tmp_path: Path) -> None:
    import shutil

    bad = tmp_path / 'bad'
    shutil.copytree(BAGS[1], bad)
    mcap = next(bad.glob('*.mcap'))
    mcap.write_bytes(mcap.read_bytes()[:5000])
    with pytest.raises(BagError, match='bad'):
        BagPartitions([BAGS[0], str(bad)], world='room', k=3, runner=SerialRunner())


# -- on a Dask cluster ------------------------------------------------------------------------------------
def _arrays_close(a: Path, b: Path, tolerance: float = 1e-10) -> dict[str, float]:
    ma, mb = load_model(a), load_model(b)
    assert sorted(ma.arrays) == sorted(mb.arrays)
    worst = {}
    for name, x in ma.arrays.items():
        y = mb.arrays[name]
        assert x.shape == y.shape and x.dtype == y.dtype, name
        if x.size:
            worst[name] = _relative(x.astype(np.float64), y.astype(np.float64))
    # the pose decoder's states are tracked through 7 steps of training traces with the model: a 1e-11
    # difference of J grows there (1.8e-10 seen); the decoder is for looking at, so 1e-8 is close enough
    derived = {'pose_states': 1e-8}
    assert all(v <= derived.get(k, tolerance) for k, v in worst.items()), worst
    return worst


def _train(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, '-m', 'ppsr_ros.cli', 'train', *BAGS, '--method', 'ppsr', '--dim', '4',
                           '--basis', '200', '--obs-centres', '40', '--traces', '1200', '--iters', '25', '--seed', '3',
                           '--protocol', 'paper', '--plan-traces', '500', '--quiet', *args],
                          capture_output=True, text=True, timeout=420)


@pytest.mark.slow
def test_ppsr_train_on_a_local_cluster_equals_the_single_process_model(tmp_path: Path) -> None:
    pytest.importorskip('distributed')
    single = _train('--out', str(tmp_path / 'single'))
    assert single.returncode == 0, single.stderr
    cluster = _train('--out', str(tmp_path / 'cluster'), '--scheduler', 'local:2')
    assert cluster.returncode == 0, cluster.stderr
    assert 'on local:2' in cluster.stdout
    _arrays_close(tmp_path / 'single.npz', tmp_path / 'cluster.npz')
    assert load_model(tmp_path / 'cluster.npz').meta['training']['scheduler'] == 'local:2'
    refused = _train('--out', str(tmp_path / 'x'), '--scheduler', 'local:0')
    assert refused.returncode == 2 and refused.stderr.count('\n') == 1 and 'local workers' in refused.stderr


@pytest.mark.slow
def test_a_worker_killed_during_training_gives_the_same_model(tmp_path: Path) -> None:
    pytest.importorskip('distributed')
    from ppsr_ros.cluster import DaskRunner

    def fit(runner) -> SpectralPSR:  # noqa: ANN001
        with BagPartitions(BAGS, world='room', k=3, runner=runner, traces=1200, seed=5) as source:
            return SpectralPSR(**SMALL).fit_source(source)

    reference = fit(SerialRunner())
    with DaskRunner('local:2') as runner:
        pids = runner.client.run(os.getpid)
        done: dict[str, object] = {}
        worker = threading.Thread(target=lambda: done.update(model=fit(runner)), daemon=True)
        worker.start()
        # the condition: a task of this training is running on a worker; that worker is then killed
        deadline = time.monotonic() + 120
        busy: list[str] = []
        while not busy and time.monotonic() < deadline and worker.is_alive():
            busy = [addr for addr, tasks in runner.client.processing().items() if tasks]
            time.sleep(0.01)
        assert busy and worker.is_alive(), 'training ended before a worker could be killed'
        os.kill(pids[busy[0]], signal.SIGKILL)
        worker.join(timeout=300)
        assert not worker.is_alive()
    model = done['model']
    for name in FITTED:
        assert _relative(getattr(reference, name), getattr(model, name)) <= 1e-10, name


# -- the evaluation in shares ---------------------------------------------------------------------------------
@pytest.mark.parametrize('world, noise', [('room', 6.0), ('pen', None)])
def test_an_episode_is_the_same_in_any_share_of_the_starts(world: str, noise: float | None) -> None:
    from ppsr_ros.evaluation import evaluate_agent
    from ppsr_ros.worlds import get_world

    starts = get_world(world).make_env(120, layout='paper', seed=4).poses.copy()
    common = dict(world=world, layout='paper', seed=4, max_steps=25, noise=noise, record_actions=True)
    whole, actions = evaluate_agent('random', episodes=120, starts=starts, **common)
    steps, taken = [], []
    for lo, hi in ((0, 7), (7, 64), (64, 120)):
        s, a = evaluate_agent('random', episodes=hi - lo, starts=starts[lo:hi], first_id=lo, **common)
        steps.append(s.steps)
        taken.append(a)
    assert np.array_equal(np.concatenate(taken), actions)
    assert np.array_equal(np.concatenate(steps), whole.steps)
    # and the ids matter: the same starts under other ids are other episodes
    _, shifted = evaluate_agent('random', episodes=57, starts=starts[7:64], first_id=0, **common)
    assert not np.array_equal(shifted, actions[7:64])


@pytest.mark.slow
def test_ppsr_evaluate_on_a_local_cluster_has_the_single_process_outcomes(small_room_model: Path) -> None:
    pytest.importorskip('distributed')
    from ppsr_ros.cluster import DaskRunner
    from ppsr_ros.evaluation import run_evaluation

    models = [('m', load_model(small_room_model))]
    # seed 0: the evaluate command's test (test_planning) then finds this model's best oracle in the session cache
    common = dict(episodes=300, seed=0, max_steps=40, optimum_starts=10, keep_steps=True)
    single = run_evaluation(models, **common)
    with DaskRunner('local:2') as runner:
        shared = run_evaluation(models, runner=runner, shares=5, **common)
    assert [r['name'] for r in single['agents']] == [r['name'] for r in shared['agents']]
    for a, b in zip(single['agents'], shared['agents'], strict=True):
        assert a['steps'] == b['steps'], a['name']


def test_counter_streams_are_standard_normal_and_independent() -> None:
    from scipy import stats

    from sim_nodes.streams import counter_integers, counter_normal, stream_key

    key = stream_key(7, 1)
    z = counter_normal(key, np.arange(4000), np.zeros(4000, np.int64), 50)
    assert stats.kstest(z.ravel(), 'norm').pvalue > 1e-3
    later = counter_normal(key, np.arange(4000), np.ones(4000, np.int64), 50)
    other = counter_normal(stream_key(8, 1), np.arange(4000), np.zeros(4000, np.int64), 50)
    for a, b in ((z, later), (z, other), (z[:, :-1], z[:, 1:])):  # draw, seed and neighbouring pixels
        assert abs(np.corrcoef(a.ravel(), b.ravel())[0, 1]) < 0.01
    # a row is a function of (key, robot, draw) only
    assert np.array_equal(counter_normal(key, np.array([17, 3]), np.array([0, 0]), 50), z[[17, 3]])
    ints = counter_integers(key, np.arange(60000), np.zeros(60000, np.int64), 6)
    assert ints.min() == 0 and ints.max() == 5
    assert stats.chisquare(np.bincount(ints, minlength=6)).pvalue > 1e-3
