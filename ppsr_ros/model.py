"""The model file (README: Learning): one versioned ``.npz`` that loads without pickle.

Layout: plain numeric arrays plus ``meta``, a JSON document stored as a 0-d unicode array. The file
is read with ``numpy.load(..., allow_pickle=False)``; every array's dtype and shape is checked
against the metadata on load, and :meth:`PsrModel.check_fits` refuses a model for another world or
observation size with a message that says why.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ppsr_ros import __version__
from ppsr_ros.errors import DAMAGED_NPZ, ModelError, one_line
from ppsr_ros.features import KernelFeatures
from ppsr_ros.learning import BeliefFilter, SpectralPSR
from ppsr_ros.planning import REVISITS, Policy, Transitions

__all__ = ['FORMAT', 'FORMAT_VERSION', 'PsrModel', 'load_model']

FORMAT = 'ppsr_ros.model'
FORMAT_VERSION = 1
_BANDWIDTHS = (1e-100, 1e100)  # a kernel width whose square (and twice it) is a normal, finite float

#: array name -> (dtype kind, shape spec); shape letters are resolved from the metadata
_ARRAYS: dict[str, tuple[str, tuple[str, ...]]] = {
    'J': ('f', ('d', 'nT')),
    'beta_star': ('f', ('d',)),
    'beta_inf': ('f', ('d',)),
    'operators': ('f', ('A', 'nO', 'd', 'd')),
    'test_centres': ('f', ('nT', 'kD')),
    'test_codes': ('i', ('nT',)),
    'hist_centres': ('f', ('nH1', 'kR')),
    'hist_codes': ('i', ('nHc',)),
    'obs_centres': ('f', ('nO', 'D')),
    'history_embedding': ('f', ('d', 'nH')),
    'singular_values': ('f', ('nS',)),
}
#: the optional projection of the histories' observations (KernelFeatures.hist_projection): R values each
_PROJECTION_ARRAYS: dict[str, tuple[str, tuple[str, ...]]] = {'hist_projection': ('f', ('D', 'R'))}
#: the optional policy (README: Planning and acting): its experience and backed-up values
_POLICY_ARRAYS: dict[str, tuple[str, tuple[str, ...]]] = {
    'plan_states': ('f', ('nP', 'd')),
    'plan_actions': ('i', ('nP',)),
    'plan_rewards': ('f', ('nP',)),
    'plan_next': ('f', ('nP', 'd')),
    'plan_terminal': ('b', ('nP',)),
    'policy_backed_up': ('f', ('nP',)),
    'policy_scale': ('f', ('d',)),
}
#: the optional pose decoder (ppsr_ros.pose): states of the policy's state kind and their true labels
_POSE_ARRAYS: dict[str, tuple[str, tuple[str, ...]]] = {
    'pose_states': ('f', ('nQ', 'd')),
    'pose_labels': ('f', ('nQ', 's')),
}
_META_KEYS = ('format', 'format_version', 'code_version', 'created', 'world', 'obs_dim', 'n_actions', 'method',
              'dim', 'k', 'bandwidths', 'sources', 'settings', 'training')


@dataclass
class PsrModel:
    """A learned model: arrays and metadata (see the module docstring)."""

    meta: dict[str, Any]
    arrays: dict[str, NDArray[Any]] = field(default_factory=dict)

    # -- building ---------------------------------------------------------------------------------
    @classmethod
    def from_estimator(cls, est: SpectralPSR, *, world: str, sources: list[dict[str, Any]],
                       training: dict[str, Any], layout: str | None = None) -> PsrModel:
        """Wrap a fitted estimator with the metadata the file needs."""
        f = est.features_
        arrays = {
            'J': est.J_, 'beta_star': est.beta_star_, 'beta_inf': est.beta_inf_, 'operators': est.operators_,
            'test_centres': f.test_centres, 'test_codes': f.test_codes, 'hist_centres': f.hist_centres,
            'hist_codes': f.hist_codes, 'obs_centres': f.obs_centres,
            'history_embedding': est.history_embedding_, 'singular_values': est.singular_values_,
        }
        if f.hist_projection is not None:
            arrays['hist_projection'] = f.hist_projection
        settings = {k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(est).items()
                    if not k.endswith('_') and not k.startswith('_')}
        meta = {
            'format': FORMAT, 'format_version': FORMAT_VERSION, 'code_version': __version__,
            'created': time.strftime('%Y-%m-%dT%H:%M:%S%z'), 'world': world, 'layout': layout,
            'obs_dim': int(f.obs_centres.shape[1]), 'n_actions': int(f.n_actions), 'method': est.method,
            'dim': int(est.J_.shape[0]), 'm': getattr(est, 'm', None), 'k': int(est.k),
            'bandwidths': {'test': f.sigma_test, 'history': f.sigma_hist, 'observation': f.sigma_obs},
            'sources': sources, 'settings': settings, 'training': training,
        }
        return cls(meta, {k: np.ascontiguousarray(v) for k, v in arrays.items()})

    # -- use ----------------------------------------------------------------------------------------
    @property
    def model_id(self) -> str:
        """A short hash of the arrays and the method: names the model in ``Belief`` messages."""
        h = hashlib.sha256(str(self.meta.get('method')).encode())
        for name in sorted(self.arrays):
            h.update(name.encode())
            h.update(np.ascontiguousarray(self.arrays[name]).tobytes())
        return h.hexdigest()[:16]

    def make_filter(self) -> BeliefFilter:
        """A belief filter with this model's parameters."""
        a = self.arrays
        return BeliefFilter(a['operators'], a['beta_star'], a['beta_inf'], a['obs_centres'],
                            self.meta['bandwidths']['observation'])

    def features(self) -> KernelFeatures:
        """The model's feature maps (for embeddings and figures)."""
        a, bw = self.arrays, self.meta['bandwidths']
        return KernelFeatures(self.meta['n_actions'], a['test_centres'], a['test_codes'], a['hist_centres'],
                              a['hist_codes'], a['obs_centres'], bw['test'], bw['history'], bw['observation'],
                              hist_projection=a.get('hist_projection'))

    # -- policy ------------------------------------------------------------------------------------
    def attach_policy(self, experience: Transitions, policy: Policy, **info: Any) -> None:
        """Store the planner's experience and result (``info``: how the belief points were made)."""
        self.arrays.update({
            'plan_states': experience.states, 'plan_actions': experience.actions.astype(np.int64),
            'plan_rewards': experience.rewards, 'plan_next': experience.next_states,
            'plan_terminal': experience.terminal.astype(bool), 'policy_backed_up': policy.backed_up,
            'policy_scale': policy.scale})
        self.meta['policy'] = {**policy.meta(), **info}

    def attach_pose_decoder(self, states: NDArray[np.float64], labels: NDArray[np.float64]) -> None:
        """Store the pairs of the pose decoder (:mod:`ppsr_ros.pose`), for the policy's state kind."""
        self.arrays['pose_states'] = np.asarray(states, np.float64)
        self.arrays['pose_labels'] = np.asarray(labels, np.float64)
        self.meta['pose'] = {'state': self.state_kind, 'pairs': int(len(states))}

    def pose_decoder(self):  # noqa: ANN201
        """The :class:`ppsr_ros.pose.PoseDecoder` of this model, or None (fitted for another state kind, or none)."""
        from ppsr_ros.pose import PoseDecoder
        from ppsr_ros.worlds import get_world

        if 'pose_states' not in self.arrays or self.meta.get('pose', {}).get('state') != self.state_kind:
            return None
        return PoseDecoder(self.arrays['pose_states'], self.arrays['pose_labels'],
                           get_world(self.meta['world']).heading_index)

    @property
    def has_policy(self) -> bool:
        return 'policy' in self.meta

    def experience(self) -> Transitions:
        """The stored belief-point transitions.

        Raises:
            ModelError: when the model has no policy.
        """
        if not self.has_policy:
            raise ModelError('this model has no policy (trained with --no-plan?)')
        a = self.arrays
        return Transitions(a['plan_states'], a['plan_actions'], a['plan_rewards'], a['plan_next'], a['plan_terminal'])

    @property
    def state_kind(self) -> str:
        """The state the policy was planned on (:mod:`ppsr_ros.states`); ``recursive`` without a policy."""
        return str(self.meta.get('policy', {}).get('state', 'recursive'))

    def make_tracker(self):  # noqa: ANN201
        """A :class:`ppsr_ros.states.StateTracker` of the policy's state kind."""
        from ppsr_ros.states import StateTracker

        try:
            return StateTracker.from_model(self, self.state_kind)
        except ValueError as exc:
            raise ModelError(f'the policy\'s state {self.state_kind!r} cannot be tracked: {exc}') from exc

    def policy(self) -> Policy:
        """The stored greedy policy."""
        return Policy.from_parts(self.experience(), self.arrays['policy_backed_up'], self.arrays['policy_scale'],
                                 self.meta['policy'])

    def check_fits(self, *, world: str, obs_dim: int) -> None:
        """Refuse to filter a stream the model was not learned for.

        Raises:
            ModelError: naming what differs.
        """
        if self.meta['world'] != world:
            raise ModelError(f'model was learned for the {self.meta["world"]} world, not the {world} world')
        if self.meta['obs_dim'] != obs_dim:
            raise ModelError(f'model expects observations of {self.meta["obs_dim"]} values, got {obs_dim}')

    # -- files --------------------------------------------------------------------------------------
    def save(self, path: str | os.PathLike[str], *, overwrite: bool = False) -> Path:
        """Write the file atomically (a temporary name, then a rename).

        Raises:
            ModelError: when the path exists and ``overwrite`` is False.
        """
        path = Path(path)
        if path.suffix != '.npz':
            path = path.with_name(path.name + '.npz')
        if path.exists() and not overwrite:
            raise ModelError(f'{path}: exists; refusing to overwrite (use --force)')
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + '.tmp')
        meta = dict(self.meta, model_id=self.model_id)
        with open(tmp, 'wb') as f:
            np.savez_compressed(f, meta=np.array(json.dumps(meta)), **self.arrays)
        tmp.replace(path)
        return path


def load_model(path: str | os.PathLike[str]) -> PsrModel:
    """Load and validate a model file (no pickle).

    Raises:
        ModelError: one line saying what is wrong with which file.
    """
    path = Path(path)
    if not path.is_file():
        raise ModelError(f'{path}: no such model file')
    member = ''
    try:
        with np.load(path, allow_pickle=False) as data:
            if not hasattr(data, 'files'):
                raise ModelError(f'{path}: a single array, not a ppsr_ros model file (an .npz archive)')
            contents = {}
            for member in data.files:
                contents[member] = data[member]
    except ModelError:
        raise
    except DAMAGED_NPZ as exc:
        what = f'member {member!r}' if member else 'archive'
        kind = 'zlib' if isinstance(exc, zlib.error) else type(exc).__name__
        raise ModelError(f'{path}: damaged or not a ppsr_ros model file ({what}: {kind}: {one_line(exc, 120)})'
                         ) from exc
    if 'meta' not in contents:
        raise ModelError(f'{path}: not a ppsr_ros model file (no meta)')
    try:
        meta = json.loads(str(contents.pop('meta')), parse_constant=_no_constant)
    except (json.JSONDecodeError, ValueError, RecursionError) as exc:
        raise ModelError(f'{path}: unreadable metadata ({one_line(exc, 120)})') from exc
    if not isinstance(meta, dict) or meta.get('format') != FORMAT:
        fmt = meta.get('format') if isinstance(meta, dict) else meta
        raise ModelError(f'{path}: not a ppsr_ros model file (format {fmt!r})')
    if meta.get('format_version') != FORMAT_VERSION:
        raise ModelError(f'{path}: unknown model format version {meta.get("format_version")!r} '
                         f'(this code reads version {FORMAT_VERSION})')
    missing = [k for k in _META_KEYS if k not in meta] + [k for k in _ARRAYS if k not in contents]
    if missing:
        raise ModelError(f'{path}: missing {", ".join(missing)}')
    model = PsrModel(meta, contents)
    _validate_meta(path, meta)
    _validate_shapes(path, model)
    stored = meta.get('model_id')
    if stored is not None and stored != model.model_id:
        raise ModelError(f'{path}: contents do not match the stored model id (modified after it was written)')
    return model


def _no_constant(name: str) -> float:
    raise ValueError(f'{name} is not a valid number here')


def _is_int(value: Any, low: int = 1, high: float = math.inf) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and low <= value <= high


def _is_number(value: Any) -> bool:
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:  # a JSON integer past float's range
        return False


def _validate_meta(path: Path, meta: dict[str, Any]) -> None:
    """Every meta field the code uses: its type and range, and the world's record agreeing with it."""
    from ppsr_ros.worlds import WORLDS

    for key in ('dim', 'k', 'obs_dim', 'n_actions'):
        if not _is_int(meta[key], 1, 1 << 20):
            raise ModelError(f'{path}: {key} is {meta[key]!r:.40}, expected a positive integer')
    if meta['method'] not in ('spectral', 'ppsr'):
        raise ModelError(f'{path}: method {meta["method"]!r:.40} is not spectral or ppsr')
    world = WORLDS.get(meta['world']) if isinstance(meta['world'], str) else None
    if world is None:
        raise ModelError(f'{path}: world {meta["world"]!r:.40} is not one of {", ".join(sorted(WORLDS))}')
    if meta.get('layout') is not None and meta['layout'] not in world.layouts:
        raise ModelError(f'{path}: layout {meta["layout"]!r:.40} is not one of the {world.name} world\'s '
                         f'({", ".join(world.layouts)})')
    for key, want in (('obs_dim', world.obs_dim), ('n_actions', world.n_actions)):
        if want and meta[key] != want:
            raise ModelError(f'{path}: {key} {meta[key]} does not fit the {world.name} world ({want})')
    bw = meta['bandwidths']
    if not isinstance(bw, dict) or any(not _is_number(bw.get(k)) or not _BANDWIDTHS[0] <= bw[k] <= _BANDWIDTHS[1]
                                       for k in ('test', 'history', 'observation')):
        raise ModelError(f'{path}: bandwidths {bw!r:.80} are not three numbers between {_BANDWIDTHS[0]:g} and '
                         f'{_BANDWIDTHS[1]:g} (test, history, observation)')
    if 'policy' not in meta:
        return
    policy = meta['policy']
    if not isinstance(policy, dict):
        raise ModelError(f'{path}: policy metadata is not a mapping')
    missing = [k for k in ('n_actions', 'neighbours', 'gamma', 'tolerance', 'iterations', 'converged', 'residual',
                           'allowed') if k not in policy]
    if missing:
        raise ModelError(f'{path}: policy metadata without {", ".join(missing)}')
    if policy['n_actions'] != meta['n_actions']:
        raise ModelError(f'{path}: the policy has {policy["n_actions"]!r:.20} actions, the model {meta["n_actions"]}')
    if not _is_int(policy['neighbours'], 1, 1 << 16):
        raise ModelError(f'{path}: policy neighbours {policy["neighbours"]!r:.40} is not an integer in 1..65536')
    if not _is_number(policy['gamma']) or not 0.0 < policy['gamma'] < 1.0:
        raise ModelError(f'{path}: policy gamma {policy["gamma"]!r:.40} is not in (0, 1)')
    if 'explore' in policy and (not _is_number(policy['explore']) or not 0.0 <= policy['explore'] < 1.0):
        raise ModelError(f'{path}: policy explore {policy["explore"]!r:.40} is not a probability in [0, 1)')
    if 'revisit' in policy and policy['revisit'] not in REVISITS:
        raise ModelError(f'{path}: policy revisit {policy["revisit"]!r:.40} is not one of {", ".join(REVISITS)}')
    for key in ('tolerance', 'residual', 'revisit_radius'):
        if key in policy and (not _is_number(policy[key]) or policy[key] < 0):
            raise ModelError(f'{path}: policy {key} {policy[key]!r:.40} is not a finite number >= 0')
    if not _is_int(policy['iterations'], 0) or not isinstance(policy['converged'], bool):
        raise ModelError(f'{path}: policy iterations/converged are not an integer and a boolean')
    allowed = policy['allowed']
    if (not isinstance(allowed, list) or not allowed or len(set(map(repr, allowed))) != len(allowed)
            or not all(_is_int(a, 0, meta['n_actions'] - 1) for a in allowed)):
        raise ModelError(f'{path}: policy allowed {allowed!r:.60} is not a non-empty list of distinct actions '
                         f'in 0..{meta["n_actions"] - 1}')


def _validate_shapes(path: Path, model: PsrModel) -> None:
    a, meta = model.arrays, model.meta
    try:
        d, n_t = int(meta['dim']), a['test_centres'].shape[0]
        dims = {
            'd': d, 'nT': n_t, 'A': meta['n_actions'], 'nO': a['obs_centres'].shape[0], 'D': meta['obs_dim'],
            'kD': meta['k'] * meta['obs_dim'], 'nH1': a['hist_centres'].shape[0], 'nH': a['hist_centres'].shape[0] + 1,
            'R': a['hist_projection'].shape[-1] if 'hist_projection' in a else meta['obs_dim'],
            'nHc': a['hist_codes'].shape[0], 'nS': a['singular_values'].shape[0],
        }
    except (ValueError, KeyError, TypeError, IndexError) as exc:
        raise ModelError(f'{path}: malformed arrays ({exc})') from exc
    dims['kR'] = meta['k'] * dims['R']
    if dims['nHc'] not in (0, dims['nH1']):
        raise ModelError(f'{path}: hist_codes has {dims["nHc"]} entries, expected 0 or {dims["nH1"]}')
    specs = dict(_ARRAYS)
    if 'hist_projection' in a:
        if not 0 < dims['R'] < dims['D']:
            raise ModelError(f'{path}: hist_projection has {dims["R"]} axes, expected 1..{dims["D"] - 1}')
        specs.update(_PROJECTION_ARRAYS)
    if 'policy' in meta:
        missing = [k for k in _POLICY_ARRAYS if k not in a]
        if missing:
            raise ModelError(f'{path}: missing {", ".join(missing)}')
        specs.update(_POLICY_ARRAYS)
        dims['nP'] = a['plan_actions'].shape[0] if a['plan_actions'].ndim == 1 else -1
    if 'policy' in meta:
        _validate_policy_meta(path, meta['policy'])
    if any(k in a for k in _POSE_ARRAYS) or 'pose' in meta:
        from ppsr_ros.worlds import get_world

        missing = [k for k in _POSE_ARRAYS if k not in a]
        pose = meta.get('pose')
        if missing or not isinstance(pose, dict) or not isinstance(pose.get('state'), str):
            raise ModelError(f'{path}: an incomplete pose decoder (arrays {", ".join(missing) or "present"}, '
                             f'meta pose {pose!r:.60})')
        specs.update(_POSE_ARRAYS)
        dims['nQ'] = a['pose_states'].shape[0] if a['pose_states'].ndim == 2 else -1
        dims['s'] = get_world(meta['world']).state_dim
    for name, (kind, spec) in specs.items():
        arr = a[name]
        want = tuple(dims[s] for s in spec)
        if arr.shape != want:
            raise ModelError(f'{path}: {name} has shape {arr.shape}, expected {want}')
        if arr.dtype.kind != kind and not (kind == 'i' and arr.size == 0):
            raise ModelError(f'{path}: {name} has dtype {arr.dtype}, expected kind {kind!r}')
        if kind == 'f' and not np.isfinite(arr).all():
            raise ModelError(f'{path}: {name} holds non-finite values')
    for name, high in (('test_codes', None), ('hist_codes', None), ('plan_actions', meta['n_actions'])):
        if name in specs and a[name].size and (a[name].min() < 0 or (high is not None and a[name].max() >= high)):
            raise ModelError(f'{path}: {name} holds values outside ' + (f'0..{high - 1}' if high else '>= 0'))
    if 'policy' in meta and meta['policy']['neighbours'] > max(dims['nP'], 1):
        raise ModelError(f'{path}: policy neighbours {meta["policy"]["neighbours"]} is more than its '
                         f'{dims["nP"]} belief-point transitions')


def _validate_policy_meta(path: Path, policy: Any) -> None:
    """The planning record: a known state kind, protocol and reward scheme."""
    from ppsr_ros.protocols import PROTOCOLS
    from ppsr_ros.states import STATE_KINDS
    from ppsr_ros.worlds import REWARD_SCHEMES

    if not isinstance(policy, dict):
        raise ModelError(f'{path}: policy metadata is not a mapping')
    for key, known in (('state', STATE_KINDS), ('protocol', PROTOCOLS), ('rewards', REWARD_SCHEMES)):
        if key in policy and policy[key] not in known:
            raise ModelError(f'{path}: policy {key} {policy[key]!r} is not one of {", ".join(known)}')
