"""``belief_runtime``: filter live observations with a learned model and act by its policy.

The node is the agent of a closed loop with a simulator (or a robot that follows the same stepping
contract, README: Nodes). It starts each episode with the ``reset`` service (a given start state, or the
simulator's own start policy), takes the episode's first observation (the one whose stamp the reset's
answer announces: a flood of other images cannot stand in for it), and then, step after step: publishes
``belief`` and ``action`` (episode, step + 1), waits for the one observation stamped with that action's
stamp, filters it, and decides again. An episode ends when the room's goal is in view (mean image colour
within 0.2 of blue), after ``max_steps`` actions, or when ``episodes`` is reached; with ``episodes`` = 0
it runs until stopped. Like the offline evaluation, the first action of an episode is chosen from the
state after the first observation, which is used as the model's state kind says (``ppsr_ros.states``:
the recursive filter does not use it, the window states are padded with it), by the same tracker as
offline, so the two paths choose the same actions.

Bad input is rejected, counted by kind, logged (throttled) and never turned
into an action: wrong encoding, size or step of an image; wrong array length or non-finite
pressures; an observation whose stamp is not the pending action's (stale, out of order, or
unsolicited: this also absorbs floods); a repeat of one already used. A belief the filter's guard
had to reset is reported (counted, logged, and the ``Belief`` carries ``value`` NaN for that step).

It never waits forever: a reset whose first observation does not come within ``reset_timeout`` is
sent again (a new episode), and an observation that does not come within ``observation_timeout`` of its
action (images are best effort, so one can be lost) is asked for again by publishing the same
action (the simulator answers a repeat of its latest action with the same observation, without
stepping), up to ``observation_retries`` times; then the episode ends as failed. Both are counted
and reported.

Filtering and the policy look-up run on a worker thread fed by a bounded queue; the executor thread
only validates and hands over (STYLE item 4). Once an action is out, the worker sums the part of the
next state that the observations it already has determine (``StateTracker.prepare``: two thirds of the
window state's arithmetic at k = 3), so the next image waits only for its own share; the state is the
same bit for bit.
"""

from __future__ import annotations

import collections
import json
import queue
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseWithCovarianceStamped
from ppsr_msgs.msg import Action, Belief
from ppsr_msgs.srv import Reset
from rclpy.exceptions import ParameterUninitializedException
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter

from ppsr_ros import _kernels
from ppsr_ros.diagnostics import Diagnostics
from ppsr_ros.errors import ModelError, PpsrError
from ppsr_ros.model import load_model
from ppsr_ros.node_util import (
    AUTOSTART,
    autostart,
    declare,
    import_type,
    interruptible,
    lifecycle_label,
    pose_message,
    run_node,
    stamp_ns,
)
from ppsr_ros.planning import Visits, revisit_label
from ppsr_ros.qos import RELIABLE, SENSOR
from ppsr_ros.worlds import BAD_OBSERVATION_KINDS, BadObservation, get_world

__all__ = ['RuntimeNode', 'main']

_THROTTLE_S = 2.0
_EARLY_KEPT = 16  # observations kept while the reset's answer is on its way
REJECT_KINDS = (*BAD_OBSERVATION_KINDS, 'stamp', 'duplicate', 'queue_full')


class RuntimeNode(LifecycleNode):
    """The runtime, a managed (lifecycle) node.

    Parameters: ``model`` (model file, required), ``episodes`` (0 = run until stopped),
    ``max_steps`` (100), ``start_states`` (flat list, one state per episode in turn; empty = the
    simulator's start policy), ``stop_at_goal`` (true), ``reset_timeout`` (s, 5.0),
    ``wait_for_subscribers`` (start only once ``action`` has this many subscribers, e.g. the simulator
    and a recorder; 0 = at once), ``observation_timeout`` (s, 1.0) and ``observation_retries`` (3):
    how long an action's observation may take before the action is sent again, and how often;
    ``seed`` (0: the exploration draws of a policy that explores, episode ``i`` of the run at step ``t``
    as start ``i`` of an evaluation with this seed); ``lookup_threads`` (1: the threads the policy look-up's
    actions are searched on, 0 = all cores; the actions are the same whatever the count);
    ``autostart`` (true: configure and activate at once, as a plain node would start).

    Lifecycle: *configure* loads and checks the model, compiles the kernels and creates the topics and
    the reset client (a bad model fails the transition with its reason in the log); *activate* starts
    (or resumes) acting; *deactivate* pauses: no action is sent and no episode started, while the
    episode, its belief and the counts are kept (an action decided while paused is sent on the next
    activate, and a pending observation's timeout counts from then); *cleanup* stops the worker and
    releases the model and the topics; *shutdown* does the same and ends the process.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('belief_runtime', **kwargs)
        declare(self, 'model', '', 'the model file (.npz) to load (required)')
        declare(self, 'episodes', 0, 'episodes to run, then exit (0: until stopped)', low=0)
        declare(self, 'max_steps', 100, 'actions per episode at most', low=1)
        declare(self, 'start_states', Parameter.Type.DOUBLE_ARRAY,
                'flat list of start states, one per episode, cycled (unset: the simulator start policy)')
        declare(self, 'stop_at_goal', True, 'end an episode when the goal is in view (room)')
        declare(self, 'reset_timeout', 5.0,
                'seconds to wait for a reset and its first observation before resetting again', low=0.001)
        declare(self, 'wait_for_subscribers', 0, 'start once action has this many subscribers', low=0)
        declare(self, 'observation_timeout', 1.0,
                'seconds to wait for the observation of an action before asking again', low=0.001)
        declare(self, 'observation_retries', 3,
                'times an action is sent again before the episode ends as failed', low=0)
        declare(self, 'seed', 0, "seed of the exploration draws (a model whose policy explores): episode i of this "
                "run, step t draws as start i of an evaluation with this seed", low=0)
        declare(self, 'lookup_threads', 1, "threads a policy look-up's actions are searched on (0: all cores; the "
                'same actions whatever the count)', low=0)
        declare(self, 'autostart', True, AUTOSTART)
        self.path = str(self.get_parameter('model').value)
        self.seed = int(self.get_parameter('seed').value)
        if not self.path:
            raise PpsrError('parameter model (the model file) is required')
        self.episodes = int(self.get_parameter('episodes').value)
        self.lookup_threads = int(self.get_parameter('lookup_threads').value)
        self.max_steps = int(self.get_parameter('max_steps').value)
        self.stop_at_goal = bool(self.get_parameter('stop_at_goal').value)
        self.reset_timeout = float(self.get_parameter('reset_timeout').value)
        self.wait_for = int(self.get_parameter('wait_for_subscribers').value)
        self.obs_timeout = float(self.get_parameter('observation_timeout').value)
        self.obs_retries = int(self.get_parameter('observation_retries').value)
        if not (np.isfinite(self.obs_timeout) and self.obs_timeout > 0) or self.obs_retries < 0:
            raise PpsrError('observation_timeout must be a finite number > 0 and observation_retries >= 0')
        if self.max_steps < 1 or self.episodes < 0:
            raise PpsrError('max_steps must be >= 1 and episodes >= 0')
        try:
            self._start_values = np.asarray(self.get_parameter('start_states').value, dtype=np.float64)
        except ParameterUninitializedException:
            self._start_values = np.zeros(0)
        if not np.isfinite(self._start_values).all():
            raise PpsrError(f'parameter start_states must hold finite values, got {self._start_values.tolist()}')

        self.model: Any = None  # set by configure, released by cleanup
        self.filter: Any = None
        self.rejected = dict.fromkeys(REJECT_KINDS, 0)
        self.diverged = 0
        self.resent = 0           # actions published again because their observation did not come
        self.timed_out = 0        # episodes ended as failed after the last retry
        self.done_episodes = 0
        self.actions_sent = 0
        self.done = False
        self.failure = ''         # why the last transition failed
        self._active = False      # acting (lifecycle state active)
        # what configure created, each with the call that destroys it: cleanup (or a configure cut short, by a
        # failure or a SIGINT) destroys exactly what exists
        self._entities: list[tuple[Any, Callable[[Any], object]]] = []
        self._lock = threading.Lock()
        self._worker: threading.Thread | None = None
        self._reset_episode_state()
        self.threads_used = 0     # the look-up's threads, as the worker set them (0: no worker yet)
        self._visits = Visits()   # the states this episode has been in, for a policy with revisit 'next' (worker only)
        # (hand-off to the worker, filter + look-up, building and publishing the action, preparing the next
        # state once the action is out) in seconds, for the stop report
        self._timing: collections.deque[tuple[float, float, float, float]] = collections.deque(maxlen=10000)
        self.diagnostics = Diagnostics(self, self.report, warn=('rejected.', 'diverged', 'resent', 'filter_resets'),
                                       error=('timed_out',))
        self._autostart = bool(self.get_parameter('autostart').value)
        if self._autostart:
            autostart(self, self._release)

    def _reset_episode_state(self) -> None:
        self._state = 'waiting'           # waiting -> resetting -> stepping -> ... -> done
        self._settle_until: float | None = None
        self._episode = 0
        self._step = 0
        self._pending_stamp: int | None = None  # stamp of the action whose observation is awaited
        self._pending_msg: Action | None = None  # that action, to send again
        self._pending_since = 0.0
        self._retries_left = 0
        self._held: tuple[int, int, int, float, np.ndarray] | None = None  # decided while paused
        self._reset_sent_ns = 0
        self._first_obs: tuple[np.ndarray, bool] | None = None  # the episode's first observation, at goal
        self._first_stamp: int | None = None  # its stamp, as the reset's answer says
        # observations that came before the reset's answer, by stamp (one of them may be the first)
        self._early: collections.OrderedDict[int, tuple[np.ndarray, bool]] = collections.OrderedDict()
        self._last_action = 0  # the action whose observation the worker filters next
        self._reset_answered = False
        self._reset_at = 0.0

    # -- lifecycle ---------------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Load and check the model, compile the kernels, create the topics, the reset client and the worker."""
        try:
            with interruptible():  # a Ctrl-C cuts the load and the first compile short (they make no ROS entity)
                self._load()
        except PpsrError as exc:
            self.failure = str(exc)
            self.model = self.filter = None
            if not self._autostart:  # else the process exits with this reason as its one line
                self.get_logger().error(f'configure failed: {exc}')
            return TransitionCallbackReturn.FAILURE
        self._reset_episode_state()
        self._work: queue.Queue[tuple[int, int, np.ndarray, bool, float] | None] = queue.Queue(maxsize=8)
        self._worker = threading.Thread(target=self._work_loop, name='belief_runtime_worker', daemon=True)
        self._worker.start()
        self._own(self.create_subscription(import_type(self.record.obs_type), self.record.obs_topic,
                                           self._on_observation, SENSOR), self.destroy_subscription)
        self._own(self.create_timer(0.01, self._tick), self.destroy_timer)
        self._action_pub = self._own(self.create_lifecycle_publisher(Action, 'action', RELIABLE),
                                     self.destroy_lifecycle_publisher)
        self._belief_pub = self._own(self.create_lifecycle_publisher(Belief, 'belief', RELIABLE),
                                     self.destroy_lifecycle_publisher)
        self._pose_pub = self._own(self.create_lifecycle_publisher(PoseWithCovarianceStamped, 'pose_estimate',
                                                                   RELIABLE), self.destroy_lifecycle_publisher)
        self._reset = self._own(self.create_client(Reset, 'reset'), self.destroy_client)
        self.get_logger().info(f'model {self.path} ({self.model.meta["method"]}, d = {self.model.meta["dim"]}, '
                               f'id {self.model_id}) for the {self.world} world; state {self.model.state_kind}, '
                               f'explore {self.policy.explore:g}, '
                               f'revisit {revisit_label(self.policy.meta())}, '
                               f'look-up threads {self.lookup_threads or "all"}')
        return super().on_configure(state)

    def _load(self) -> None:
        try:
            self.model = load_model(self.path)
            self.policy = self.model.policy()
            self.policy.require_converged()
        except ModelError as exc:
            raise PpsrError(str(exc)) from exc
        self.world = str(self.model.meta['world'])
        self.record = get_world(self.world)
        self.obs_dim = int(self.model.meta['obs_dim'])
        self.model_id = self.model.model_id
        state_dim = self.record.state_dim
        if self._start_values.size % state_dim:
            raise PpsrError(f'parameter start_states must hold {state_dim} values per episode for the '
                            f'{self.world} world, got {self._start_values.tolist()}')
        self.starts = self._start_values.reshape(-1, state_dim)
        # compile the tracker's and the look-up's kernels (or load them from numba's cache) now, not on the
        # first observation
        try:
            warm = self.model.make_tracker()
        except ModelError as exc:
            raise PpsrError(str(exc)) from exc
        warm.start(np.zeros((1, self.obs_dim)))
        warm.prepare()
        warm.step(np.zeros(1, np.int64), np.zeros((1, self.obs_dim)))
        self.policy.act(warm.states())
        self.tracker = self.model.make_tracker()
        self.filter = self.tracker.filter
        self.goal_in_view = self.record.goal_in_view if self.stop_at_goal else None
        self.decoder = self.model.pose_decoder()  # None: the model has none for its state kind (pose_estimate silent)
        self._obs_frame = ''

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Start or resume acting: an action decided while paused is sent now."""
        result = super().on_activate(state)  # enables the lifecycle publishers
        with self._lock:
            self._active = True
            now = time.monotonic()
            self._pending_since = now  # a pending observation's timeout counts from now
            self._reset_at = now
            if self._held is not None:
                held, self._held = self._held, None
                self._emit(*held)
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Pause: no action and no reset from now on; the episode and its belief are kept."""
        with self._lock:
            self._active = False
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop the worker, release the model and destroy the topics."""
        self._release()
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Release what configure made (if it did), and end the process."""
        with self._lock:
            self._active = False
        self._release()
        self.done = True
        return super().on_shutdown(state)

    def _own(self, entity: Any, destroy: Callable[[Any], object]) -> Any:
        """``entity``, kept to be destroyed by ``destroy`` on release."""
        self._entities.append((entity, destroy))
        return entity

    def _release(self) -> None:
        """Undo configure, as far as it got (a SIGINT can cut it short anywhere, e.g. while the kernels compile)."""
        self.stop()
        with self._lock:
            for entity, destroy in reversed(self._entities):
                if hasattr(entity, 'cancel'):  # a timer
                    entity.cancel()
                destroy(entity)
            self._entities = []
            self.model = self.filter = self.policy = self.tracker = None
            self._reset_episode_state()

    # -- episodes --------------------------------------------------------------------------------
    def _tick(self) -> None:
        with self._lock:
            if not self._active:  # paused (inactive): no reset, no resend, no timeout
                return
            if self._state == 'waiting' and self._reset.service_is_ready() and self._subscribed():
                self._start_episode()
            elif self._state == 'resetting' and time.monotonic() - self._reset_at > self.reset_timeout:
                self.get_logger().warning('reset timed out; retrying', throttle_duration_sec=_THROTTLE_S)
                self._state = 'waiting'
            elif (self._state == 'stepping' and self._pending_stamp is not None and self._pending_msg is not None
                  and time.monotonic() - self._pending_since > self.obs_timeout):
                self._observation_late()

    def _observation_late(self) -> None:
        """The pending action's observation did not come in time: ask again, or end the episode as failed."""
        msg = self._pending_msg
        assert msg is not None
        if self._retries_left > 0:
            self._retries_left -= 1
            self.resent += 1
            self._pending_since = time.monotonic()
            self.get_logger().warning(f'no observation for episode {msg.episode} step {msg.step} within '
                                      f'{self.obs_timeout} s: action sent again ({self.resent} so far)',
                                      throttle_duration_sec=_THROTTLE_S)
            self._action_pub.publish(msg)
            return
        self.timed_out += 1
        self.get_logger().error(f'no observation for episode {msg.episode} step {msg.step} after '
                                f'{self.obs_retries} retries: episode ended as failed ({self.timed_out} so far)',
                                throttle_duration_sec=_THROTTLE_S)
        self._pending_stamp = None
        self._pending_msg = None
        self._finish_episode()

    def _subscribed(self) -> bool:
        """Whether ``action`` has ``wait_for_subscribers`` subscribers (then a short settle time)."""
        if self.wait_for <= 0:
            return True
        if self.count_subscribers('action') < self.wait_for:
            return False
        now = time.monotonic()
        if self._settle_until is None:
            self._settle_until = now + 0.5
        return now >= self._settle_until

    def _start_episode(self) -> None:
        request = Reset.Request()
        if len(self.starts):
            request.state = [float(v) for v in self.starts[self.done_episodes % len(self.starts)]]
        self._state = 'resetting'
        self._first_obs = None
        self._first_stamp = None
        self._early.clear()
        self._reset_answered = False
        self._pending_stamp = None
        self._pending_msg = None
        self._reset_at = time.monotonic()
        self._reset_sent_ns = self.get_clock().now().nanoseconds
        self._reset.call_async(request).add_done_callback(self._on_reset_done)

    def _on_reset_done(self, future: Any) -> None:
        try:
            response = future.result()
        except Exception as exc:  # noqa: BLE001 -- any failed call is retried
            response = None
            self.get_logger().error(f'reset failed: {exc}', throttle_duration_sec=_THROTTLE_S)
        with self._lock:
            if self._state != 'resetting':
                return
            if response is None or not response.success:
                self.get_logger().error(f'reset refused: {getattr(response, "message", "")}',
                                        throttle_duration_sec=_THROTTLE_S)
                self._state = 'waiting'
                return
            self._episode = int(response.episode)
            self._step = 0
            self._reset_answered = True
            self._first_stamp = stamp_ns(response.header.stamp)
            self._first_obs = self._early.pop(self._first_stamp, None)
            for _ in self._early:
                self._reject('stamp', 'not the first observation the reset announced')
            self._early.clear()
            if self._first_obs is not None:
                self._begin()

    def _begin(self) -> None:
        """The episode's first observation and the reset's answer are both in: act from beta_star."""
        self._state = 'stepping'
        self._enqueue(0, *self._first_obs)  # type: ignore[misc]

    def _finish_episode(self) -> None:
        self.done_episodes += 1
        if self.episodes and self.done_episodes >= self.episodes:
            self._state = 'done'
            self.done = True
        else:
            self._state = 'waiting'

    # -- input -------------------------------------------------------------------------------------
    def _reject(self, kind: str, why: str) -> None:
        self.rejected[kind] += 1
        self.get_logger().warning(f'rejected observation ({kind}): {why}; rejected so far {self.rejected}',
                                  throttle_duration_sec=_THROTTLE_S)

    def _take(self, msg: Any) -> None:
        try:
            obs = self.record.observation(msg)  # the world record's checks, as when training from a bag
        except BadObservation as exc:
            return self._reject(exc.kind, str(exc))
        self._obs_frame = msg.header.frame_id  # the frame the estimated pose is given in: the simulator's
        # the goal test on the image as it came, on this thread: cheap, and exact
        self._accept(stamp_ns(msg.header.stamp), obs, self.goal_in_view is not None and self.goal_in_view(obs))
        return None

    def _on_observation(self, msg: Any) -> None:
        self._take(msg)
        # a flood of messages can keep the executor from running the timer for seconds (the events queue
        # ahead of it): every message also checks the deadlines, so a lost observation is asked for again
        # on time however busy the topic is
        self._tick()

    def _accept(self, stamp: int, obs: np.ndarray, goal: bool) -> None:
        with self._lock:
            if self._state == 'resetting' and self._pending_stamp is None:
                if stamp < self._reset_sent_ns:
                    return self._reject('stamp', 'older than the reset request')
                if not self._reset_answered:  # keep it until the answer says which stamp is the first
                    if stamp in self._early:
                        return self._reject('duplicate', 'a second observation with the same stamp')
                    self._early[stamp] = (obs, goal)
                    if len(self._early) > _EARLY_KEPT:
                        self._early.popitem(last=False)
                        self._reject('stamp', f'more than {_EARLY_KEPT} observations before the reset\'s answer')
                    return None
                if stamp != self._first_stamp:
                    return self._reject('stamp', f'stamp {stamp} is not the announced first one {self._first_stamp}')
                self._first_obs = (obs, goal)
                self._begin()
                return None
            if self._state != 'stepping' or self._pending_stamp is None:
                return self._reject('stamp', f'unsolicited observation (state {self._state})')
            if stamp != self._pending_stamp:
                return self._reject('stamp', f'stamp {stamp} is not the pending action\'s {self._pending_stamp}')
            self._pending_stamp = None  # a repeat of this stamp is now rejected as unsolicited
            self._pending_msg = None
            self._enqueue(self._step, obs, goal)
        return None

    def _enqueue(self, step: int, obs: np.ndarray, goal: bool) -> None:
        try:
            self._work.put_nowait((self._episode, step, obs, goal, time.perf_counter()))
        except queue.Full:
            self._reject('queue_full', 'the worker is behind')

    # -- the worker: filter, decide, publish --------------------------------------------------------
    def _work_loop(self) -> None:
        # the look-up on this thread alone by default: with the simulator on the same cores, a second core woken
        # for each image's searches costs more than it saves (benchmarks/runtime_latency.py; README: Benchmarks)
        self.threads_used = _kernels.use_threads(self.lookup_threads)
        while True:
            item = self._work.get()
            if item is None:
                return
            self._decide(*item)

    def _decide(self, episode: int, step: int, obs: np.ndarray, goal: bool, queued: float) -> None:
        started = time.perf_counter()
        tracker = self.tracker
        resets = self.filter.resets
        if step == 0:
            tracker.start(obs[None, :])
            self._visits.forget()  # a new episode remembers nothing
        else:
            tracker.step(np.array([self._last_action]), obs[None, :])
        state = tracker.states()
        ok = self.filter.resets == resets
        if not ok:
            self.diverged += 1
            self.get_logger().warning(f'belief diverged in episode {episode} step {step}: reset to beta_star '
                                      f'({self.diverged} so far)', throttle_duration_sec=_THROTTLE_S)
        with self._lock:
            if episode != self._episode or self._state != 'stepping':
                return
            if goal or step >= self.max_steps:
                self._finish_episode()
                return
            action, value = self.policy.act(state, seed=self.seed, episodes=np.array([self.done_episodes]), step=step,
                                            visits=self._visits)
            decided = time.perf_counter()
            decision = (episode, step, int(action[0]), float(value[0]) if ok else float('nan'), state[0])
            published = self._emit(*decision) if self._active else None
            if published is None:  # paused: sent on the next activate
                self._held = decision
        # the action is out: sum what the next window already holds, so that its image waits only for its own share
        prepared = time.perf_counter()
        tracker.prepare()
        if published is not None:
            self._timing.append((started - queued, decided - started, published, time.perf_counter() - prepared))

    def _emit(self, episode: int, step: int, index: int, value: float, state: np.ndarray) -> float:
        """Publish the action for ``step + 1`` (then its belief) and wait for its observation; holds the lock.

        Returns the seconds spent building and publishing the action."""
        started = time.perf_counter()
        self._last_action = index
        now = self.get_clock().now()
        self._step = step + 1
        self._pending_stamp = now.nanoseconds
        msg = Action(episode=episode, step=step + 1, index=index)
        msg.header.stamp = now.to_msg()
        msg.header.frame_id = 'belief_runtime'
        self._pending_msg, self._pending_since, self._retries_left = msg, time.monotonic(), self.obs_retries
        self._action_pub.publish(msg)  # the action first: it is what the robot waits for
        published = time.perf_counter() - started
        self.actions_sent += 1
        belief = Belief(episode=episode, step=step, state=[float(v) for v in state], action=index,
                        value=value, model_id=self.model_id)
        belief.header.stamp = msg.header.stamp
        self._belief_pub.publish(belief)
        if self.decoder is not None and self._pose_pub.get_subscription_count():  # decoded only for a listener
            mean, var = self.decoder.decode(state)
            self._pose_pub.publish(pose_message(self.record.pose_axes, mean[0], msg.header.stamp, self._obs_frame,
                                                var[0]))
        return published

    def report(self) -> dict[str, Any]:
        """Counts for the log when the node stops, and for ``/diagnostics`` while it runs."""
        out: dict[str, Any] = {'lifecycle': lifecycle_label(self), 'episodes': self.done_episodes,
                               'actions': self.actions_sent, 'rejected': dict(self.rejected),
                               'diverged': self.diverged, 'resent': self.resent, 'timed_out': self.timed_out,
                               'revisits': self._visits.revisits, 'lookup_threads': self.threads_used}
        filt = self.filter
        if filt is not None:
            out['filter_resets'] = filt.resets
        timing = list(self._timing)  # one copy under the GIL: the worker thread appends (also read at 1 Hz)
        if timing:
            t = np.asarray(timing) * 1e6
            out['median_us'] = {'hand_off': round(float(np.median(t[:, 0])), 1),
                                'filter_lookup': round(float(np.median(t[:, 1])), 1),
                                'action_publish': round(float(np.median(t[:, 2])), 1),
                                'prepare_next': round(float(np.median(t[:, 3])), 1)}
        return out

    def stop(self) -> None:
        """Stop the worker thread (if configure started one)."""
        worker, self._worker = self._worker, None
        if worker is not None:
            self._work.put(None)
            worker.join(timeout=2.0)


def main(args: list[str] | None = None) -> int:
    """Run ``belief_runtime`` until its episodes are done (exit 0) or SIGINT/SIGTERM."""

    def on_exit(node: RuntimeNode) -> int:
        node.stop()
        print('belief_runtime stopped: ' + json.dumps(node.report()), flush=True)
        return 0

    return run_node(lambda: RuntimeNode(), args, finished=lambda n: n.done, on_exit=on_exit, events=True)


if __name__ == '__main__':
    raise SystemExit(main())
