"""The world runner: the one thing that advances a :class:`sitl.world.World`, for every driver of it.

``vehicles.sim.SimVehicle``, the Tello UDP emulator and the scripted MAVLink autopilot all fly the SITL
vehicle through a :class:`WorldRunner`; none of them calls ``World.step`` itself.

    runner = WorldRunner(World(scenario))          # lockstep: time moves only when the owner asks
    runner.start()                                 # ... or paced: a thread steps it at wall-clock speed
    aid = runner.takeoff()                         # commands return an action id at once
    status = await runner.wait_action(aid, 10.0)   # ActionStatus.DONE when the motion has ended
    runner.velocity(0.3, 0.0, 0.0, 0.0, timeout_s=0.5)
    s = runner.state()                             # a consistent VehicleState snapshot
    runner.add_frame_listener(cb); runner.streaming = True   # cb(RenderedFrame) on delivery
    runner.add_state_listener(cb, 0.01)            # cb(VehicleState) every 10 ms of sim time
    runner.close()

**Modes.**

* *Lockstep* (the default, ``SimVehicle``): nothing moves unless the owner calls :meth:`step`,
  :meth:`run_until` (async; yields to the event loop every ``yield_every_s`` of sim time) or
  :meth:`run_until_sync`.  With ``realtime=True`` :meth:`run_until` never gets ahead of the wall clock
  (it sleeps), and :meth:`wall_target_s` tells an owner how far to step to catch up.  The same seed gives
  the same flight bit for bit.
* *Paced* (:meth:`start`, the emulators): a daemon thread steps the world so that sim time follows the
  wall clock (``speed`` x wall time since :meth:`start`): it steps while sim time + one control period
  is not ahead of the wall target, flat out when behind (catching up), and sleeps otherwise; it is never
  ahead.  ``VehicleState.lag_s`` says how far behind it is (rendering on a loaded machine).  While paced,
  the owner must not step (:meth:`step` and :meth:`run_until` raise :class:`RunnerError`).  If a step
  raises, the thread stops, and every later call raises :class:`RunnerStopped` from that error.

**Threads.**  Every public method may be called from any thread (an asyncio loop included): commands go
into a queue that is applied between two control periods (at once in lockstep mode, from the caller's
thread); :meth:`state` returns an immutable snapshot published after every control period (paced) or built
on demand (lockstep).  Frame listeners and action futures are called/completed in the stepping thread:
a listener must be quick and thread-safe (``loop.call_soon_threadsafe``, or :class:`LatestFrame`, a
newest-kept slot with blocking and ``async`` getters).  Only the stepping thread renders: a GL context is
current in one thread, so :meth:`start` releases the owner's and the paced thread releases its own when
it stops; do not call ``World.render_frame`` from another thread while paced.

**Commands** (SI units, body FRD / level frame, radians): :meth:`takeoff`, :meth:`land`, :meth:`move`
(relative, by odometry), :meth:`turn`, :meth:`velocity` (a setpoint with a dead-man: no new setpoint for
``timeout_s`` of sim time and the autopilot holds), :meth:`hold`, :meth:`estop`.  Each returns an action id.
``takeoff``/``land``/``move``/``turn`` are *motions*: their :class:`ActionStatus` is ``RUNNING`` until the
autopilot reports them done (``DONE``); the others are ``DONE`` once applied.  Any newer command interrupts
a running motion (``INTERRUPTED``), as a Tello ``stop`` or a new MAVLink setpoint does.  Arguments are not
range-checked against a protocol (that is the emulator's job) but must be finite (:class:`CommandError`).
The runner does not enforce ``scenario.time_limit_s``; :meth:`run_until` reports it.

**State** (:class:`VehicleState`): true pose, the vehicle's own odometry, measured height, specific force
(what an accelerometer reads), battery (100 % to 0 % in :data:`BATTERY_S` of flight), autopilot mode,
motors, the current action, and the truth counters used for scoring.
"""

from __future__ import annotations

import asyncio
import collections
import concurrent.futures
import enum
import math
import threading
import time
from dataclasses import dataclass
from typing import Callable

from companion.errors import PassageError
from sitl.dynamics import Mode
from sitl.camera import LatestFrame, RenderedFrame
from sitl.world import TruePose, World

__all__ = [
    "BATTERY_S",
    "ActionStatus",
    "CommandError",
    "LatestFrame",
    "RunResult",
    "RunnerError",
    "RunnerStopped",
    "VehicleState",
    "WorldRunner",
]

#: Tello-like battery: 100 % to 0 % in 13 minutes of flight.
BATTERY_S = 13 * 60.0
_MOTIONS = frozenset({"takeoff", "land", "move", "turn"})
_KEEP_ACTIONS = 64


class RunnerError(PassageError):
    """The world runner cannot do what was asked (e.g. stepping a runner that paces itself)."""


class RunnerStopped(RunnerError):
    """The runner is closed, or its stepping thread stopped on an error (the ``__cause__``)."""


class CommandError(RunnerError, ValueError):
    """A command argument is not a finite number (or not a valid value); nothing was sent."""


class ActionStatus(enum.Enum):
    RUNNING = "running"          # queued or in progress
    DONE = "done"                # the autopilot finished it (immediate commands: once applied)
    INTERRUPTED = "interrupted"  # a newer command replaced it before it finished
    UNKNOWN = "unknown"          # the id is too old (or was never issued)


class RunResult(enum.Enum):
    """Why :meth:`WorldRunner.run_until` returned."""

    DONE = "done"                # the predicate became true
    TIMEOUT = "timeout"          # ``max_time_s`` of sim time passed first
    TIME_LIMIT = "time_limit"    # the scenario's ``time_limit_s`` is reached
    INTERRUPTED = "interrupted"  # ``interrupted()`` became true
    CLOSED = "closed"            # the runner was closed


@dataclass(frozen=True)
class VehicleState:
    """One consistent snapshot of the simulated vehicle, taken between two control periods."""

    time_s: float
    pose: TruePose                                        # truth: world NED, body FRD
    odometry_position_m: tuple[float, float, float]       # the vehicle's own estimate (odometry frame)
    odometry_yaw_rad: float
    odometry_velocity_m_s: tuple[float, float, float]     # level frame (forward, right, down)
    height_m: float | None                                # downward range (body centre), noisy; None if none
    specific_force_body_m_s2: tuple[float, float, float]  # accelerometer (FRD): (0, 0, -9.81) at rest
    battery_pct: float
    flight_time_s: float
    mode: Mode
    motors_on: bool
    flying: bool                                          # motors on and not OFF/ESTOP
    action_id: int                                        # the last applied command
    action_status: ActionStatus
    deadman_trips: int
    collisions: int
    min_clearance_m: float
    lag_s: float                                          # paced mode: wall target minus sim time


@dataclass
class _Action:
    id: int
    kind: str
    future: concurrent.futures.Future
    status: ActionStatus = ActionStatus.RUNNING


class _StateListener:
    """One :meth:`WorldRunner.add_state_listener` registration: the callback, its period, when it is due."""

    __slots__ = ("callback", "period_s", "due_s")

    def __init__(self, callback: Callable[[VehicleState], None], period_s: float) -> None:
        self.callback, self.period_s, self.due_s = callback, period_s, -math.inf


def _finite(what: str, **values: float) -> None:
    for name, v in values.items():
        if not isinstance(v, (int, float)) or not math.isfinite(v):
            raise CommandError(f"{what}: {name} must be a finite number, got {v!r}")


class WorldRunner:
    """Advances one :class:`World` in lockstep or paced to the wall clock (see the module docstring).

    ``realtime``: lockstep :meth:`run_until` never runs ahead of the wall clock.  ``speed`` scales the wall
    clock for the paced thread (2.0 = twice real time).  ``max_catch_up_s``: when the paced thread falls
    further behind than this (a stalled machine), it drops the excess instead of racing to recover it.
    """

    def __init__(self, world: World, *, realtime: bool = False, yield_every_s: float = 0.02,
                 speed: float = 1.0, max_catch_up_s: float = 1.0) -> None:
        if not (math.isfinite(speed) and speed > 0):
            raise CommandError(f"speed must be a positive number, got {speed!r}")
        self.world = world
        self.realtime = bool(realtime)
        self.yield_every_s = float(yield_every_s)
        self.speed = float(speed)
        self.max_catch_up_s = float(max_catch_up_s)
        self._lock = threading.RLock()
        self._inbox: collections.deque[tuple[int, str, Callable[[], None]]] = collections.deque()
        self._next_id = 0
        self._actions: collections.OrderedDict[int, _Action] = collections.OrderedDict()
        self._current: _Action | None = None
        self._ended: list[_Action] = []
        self._listeners: list[Callable[[RenderedFrame], None]] = []
        self._state_listeners: list[_StateListener] = []
        self._anchor: tuple[float, float] | None = None   # (wall, sim) at the start of pacing
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._error: BaseException | None = None
        self._closed = False
        self._state: VehicleState | None = None
        self._lag_s = 0.0
        self._v_prev = tuple(world.data.qvel[:3].tolist())
        self._accel_world = (0.0, 0.0, 0.0)

    # -- life cycle -----------------------------------------------------------------------------------
    @property
    def paced(self) -> bool:
        """True while the background thread steps the world."""
        return self._thread is not None

    @property
    def closed(self) -> bool:
        return self._closed

    def anchor(self) -> None:
        """Tie sim time to the wall clock now (done on the first use otherwise)."""
        if self._anchor is None:
            self._anchor = (time.monotonic(), self.world.time_s)

    def wall_target_s(self) -> float:
        """The sim time that corresponds to now on the wall clock (since :meth:`anchor`)."""
        self.anchor()
        wall0, sim0 = self._anchor  # type: ignore[misc]
        return sim0 + self.speed * (time.monotonic() - wall0)

    def start(self) -> None:
        """Start the paced thread (sim time follows the wall clock from now on)."""
        self._check()
        if self._thread is not None:
            return
        self.world.release_renderer()  # the GL context is current in this thread; the new one renders
        self._anchor = (time.monotonic(), self.world.time_s)
        self._state = self._snapshot()
        self._thread = threading.Thread(target=self._pace, name="sitl-runner", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the paced thread (the world stays as it is; lockstep stepping works again)."""
        t = self._thread
        if t is None:
            return
        self._stop.set()
        if t is not threading.current_thread():
            t.join(timeout=10.0)
        self._thread = None
        self._stop.clear()
        self._anchor = None

    def close(self) -> None:
        """Stop the thread, resolve pending actions as interrupted and close the world.  Safe twice."""
        if self._closed:
            return
        self.stop()
        self._closed = True
        with self._lock:
            for a in self._actions.values():
                self._finish(a, ActionStatus.INTERRUPTED)
            self.world.close()
        self._flush()

    def __enter__(self) -> "WorldRunner":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _check(self) -> None:
        if self._error is not None:
            raise RunnerStopped(f"the world runner stopped on an error: {self._error!r}; create a new "
                                f"world") from self._error
        if self._closed:
            raise RunnerStopped("the world runner is closed; create a new one")

    # -- actions ----------------------------------------------------------------------------------------
    def _finish(self, action: _Action, status: ActionStatus) -> None:
        """Mark an action ended (lock held); its future resolves in :meth:`_flush`, after the state that
        shows the end is published, so a waiter never wakes up to an older snapshot."""
        if action.status is ActionStatus.RUNNING:
            action.status = status
            self._ended.append(action)

    def _flush(self) -> None:
        ended, self._ended = self._ended, []
        for a in ended:
            if not a.future.done():
                a.future.set_result(a.status)

    # -- commands ---------------------------------------------------------------------------------------
    def _submit(self, kind: str, apply: Callable[[], None]) -> int:
        self._check()
        with self._lock:
            self._next_id += 1
            aid = self._next_id
            action = _Action(aid, kind, concurrent.futures.Future())
            self._actions[aid] = action
            while len(self._actions) > _KEEP_ACTIONS:
                self._actions.popitem(last=False)
            self._inbox.append((aid, kind, apply))
            if self._thread is None:
                self._apply_inbox()
                self._flush()
        return aid

    def _apply_inbox(self) -> None:
        """Apply queued commands in order (stepping thread or lockstep owner, lock held)."""
        w = self.world
        while self._inbox:
            aid, kind, apply = self._inbox.popleft()
            action = self._actions.get(aid)
            if self._current is not None:
                self._finish(self._current, ActionStatus.INTERRUPTED)
            apply()
            if action is None:
                continue
            self._current = action
            if kind not in _MOTIONS or w.autopilot.done:
                self._finish(action, ActionStatus.DONE)
        self._state = None

    def takeoff(self, height_m: float | None = None) -> int:
        """Take off to ``height_m`` above the surface below (default: the scenario's start height)."""
        if height_m is not None:
            _finite("takeoff", height_m=height_m)
        return self._submit("takeoff", lambda: self.world.takeoff(height_m))

    def land(self) -> int:
        return self._submit("land", self.world.land)

    def move(self, forward_m: float, right_m: float, down_m: float, speed_m_s: float) -> int:
        """Move by (forward, right, down) in the current level frame, by odometry, at ``speed_m_s``."""
        _finite("move", forward_m=forward_m, right_m=right_m, down_m=down_m, speed_m_s=speed_m_s)
        if speed_m_s <= 0:
            raise CommandError(f"move: speed_m_s must be positive, got {speed_m_s!r}")
        return self._submit("move", lambda: self.world.move(forward_m, right_m, down_m, speed_m_s))

    def turn(self, yaw_rad: float, rate_rad_s: float) -> int:
        """Turn by ``yaw_rad`` (positive clockwise from above; any size) at ``|rate_rad_s|``."""
        _finite("turn", yaw_rad=yaw_rad, rate_rad_s=rate_rad_s)
        if rate_rad_s == 0:
            raise CommandError("turn: rate_rad_s must not be zero")
        return self._submit("turn", lambda: self.world.turn(yaw_rad, abs(rate_rad_s)))

    def velocity(self, forward_m_s: float, right_m_s: float, down_m_s: float, yaw_rate_rad_s: float,
                 timeout_s: float = 0.5) -> int:
        """Velocity setpoint (level frame) with a dead-man: holds after ``timeout_s`` of sim time."""
        _finite("velocity", forward_m_s=forward_m_s, right_m_s=right_m_s, down_m_s=down_m_s,
                yaw_rate_rad_s=yaw_rate_rad_s, timeout_s=timeout_s)
        return self._submit("velocity", lambda: self.world.command_velocity(
            forward_m_s, right_m_s, down_m_s, yaw_rate_rad_s, timeout_s=timeout_s))

    def hold(self) -> int:
        return self._submit("hold", self.world.hold)

    def estop(self) -> int:
        """Cut the motors now."""
        return self._submit("estop", self.world.estop)

    def action_status(self, action_id: int) -> ActionStatus:
        a = self._actions.get(action_id)
        return ActionStatus.UNKNOWN if a is None else a.status

    def action_future(self, action_id: int) -> concurrent.futures.Future:
        """A future that resolves to the action's final :class:`ActionStatus` (in the stepping thread)."""
        a = self._actions.get(action_id)
        if a is None:
            f: concurrent.futures.Future = concurrent.futures.Future()
            f.set_result(ActionStatus.UNKNOWN)
            return f
        return a.future

    async def wait_action(self, action_id: int, timeout_s: float) -> ActionStatus:
        """Paced mode: wait (wall clock) until the action ends; ``RUNNING`` if ``timeout_s`` passed first."""
        if self._thread is None:
            raise RunnerError("wait_action needs the paced thread (start()); in lockstep mode step with "
                              "run_until(lambda: runner.action_status(aid) is not ActionStatus.RUNNING)")
        fut = asyncio.wrap_future(self.action_future(action_id))
        try:
            return await asyncio.wait_for(asyncio.shield(fut), timeout_s)
        except asyncio.TimeoutError:
            self._check()
            return self.action_status(action_id)

    # -- frames -----------------------------------------------------------------------------------------
    @property
    def streaming(self) -> bool:
        """Whether the camera renders (exposures happen either way; see ``World.streaming``)."""
        return self.world.streaming

    @streaming.setter
    def streaming(self, on: bool) -> None:
        self.world.streaming = bool(on)

    def add_frame_listener(self, callback: Callable[[RenderedFrame], None]) -> Callable[[], None]:
        """Call ``callback(frame)`` for every delivered frame (in the stepping thread); returns a remover."""
        with self._lock:
            self._listeners = self._listeners + [callback]

        def remove() -> None:
            with self._lock:
                self._listeners = [c for c in self._listeners if c is not callback]
        return remove

    def add_state_listener(self, callback: Callable[[VehicleState], None], period_s: float) -> Callable[[], None]:
        """Call ``callback(state)`` after the control period that ends ``period_s`` of sim time or more after
        its last call (in the stepping thread; the first at the next period); returns a remover."""
        if not (math.isfinite(period_s) and period_s > 0):
            raise CommandError(f"period_s must be a positive number, got {period_s!r}")
        sl = _StateListener(callback, float(period_s))
        with self._lock:
            self._state_listeners = self._state_listeners + [sl]

        def remove() -> None:
            with self._lock:
                self._state_listeners = [x for x in self._state_listeners if x is not sl]
        return remove

    # -- state ------------------------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        return self.world.time_s

    @property
    def flying(self) -> bool:
        ap = self.world.autopilot
        return ap.motors_on and ap.mode not in (Mode.OFF, Mode.ESTOP)

    def state(self) -> VehicleState:
        """The latest snapshot (paced: published after every control period; lockstep: now).  Works after
        :meth:`close` too (the last state)."""
        if self._error is not None:
            self._check()
        s = self._state
        if s is None:
            with self._lock:
                s = self._state = self._snapshot()
        return s

    def _snapshot(self) -> VehicleState:
        w = self.world
        p = w.pose()
        odo, ap, tr = w.odometry, w.autopilot, w.truth
        ax, ay, az = self._accel_world
        R = p.R
        fw = (ax, ay, az - 9.81)  # specific force in the world frame, to the body frame
        sf = tuple(float(R[0, i] * fw[0] + R[1, i] * fw[1] + R[2, i] * fw[2]) for i in range(3))
        cur = self._current
        return VehicleState(
            time_s=w.time_s, pose=p,
            odometry_position_m=(odo.position[0], odo.position[1], odo.position[2]),
            odometry_yaw_rad=odo.yaw,
            odometry_velocity_m_s=(odo.velocity_body[0], odo.velocity_body[1], odo.velocity_body[2]),
            height_m=w.height_measured_m if math.isfinite(w.height_measured_m) else None,
            specific_force_body_m_s2=sf,  # type: ignore[arg-type]
            battery_pct=max(0.0, 100.0 * (1.0 - w.flight_time_s / BATTERY_S)),
            flight_time_s=w.flight_time_s, mode=ap.mode, motors_on=ap.motors_on, flying=self.flying,
            action_id=0 if cur is None else cur.id,
            action_status=ActionStatus.DONE if cur is None else cur.status,
            deadman_trips=ap.deadman_trips, collisions=len(tr.collisions), min_clearance_m=tr.min_clearance_m,
            lag_s=self._lag_s)

    # -- stepping ---------------------------------------------------------------------------------------
    def _step_locked(self) -> None:
        """One control period with everything around it: commands in, frames and action ends out."""
        w = self.world
        if self._inbox:
            self._apply_inbox()
        w.step()
        v = tuple(w.data.qvel[:3].tolist())
        dt = w.control_dt
        self._accel_world = ((v[0] - self._v_prev[0]) / dt, (v[1] - self._v_prev[1]) / dt,
                             (v[2] - self._v_prev[2]) / dt)
        self._v_prev = v
        cur = self._current
        if cur is not None and cur.status is ActionStatus.RUNNING and w.autopilot.done:
            self._finish(cur, ActionStatus.DONE)
        if w.pending and w.pending[0].delivery_s <= w.time_s + 1e-9:
            for f in w.pop_delivered():
                for cb in self._listeners:
                    cb(f)
        self._state = None
        for sl in self._state_listeners:
            if w.time_s >= sl.due_s - 1e-9:
                sl.due_s = w.time_s + sl.period_s
                if self._state is None:
                    self._state = self._snapshot()
                sl.callback(self._state)

    def step(self) -> None:
        """Lockstep: one control period."""
        self._check_lockstep()
        with self._lock:
            self._step_locked()
            self._flush()

    def _check_lockstep(self) -> None:
        self._check()
        if self._thread is not None:
            raise RunnerError("the runner is paced by its own thread: do not step it (stop() first)")

    def run_until_sync(self, done: Callable[[], bool], max_time_s: float) -> bool:
        """Lockstep, blocking: step until ``done()`` (checked before every step); False after ``max_time_s``."""
        self._check_lockstep()
        t_end = self.world.time_s + max_time_s
        with self._lock:
            while not done():
                if self.world.time_s >= t_end - 1e-9:
                    return False
                self._step_locked()
                self._flush()
        return True

    async def run_until(self, done: Callable[[], bool], max_time_s: float, *,
                        time_limit_s: float = math.inf,
                        interrupted: Callable[[], bool] | None = None) -> RunResult:
        """Lockstep, async: step until ``done()`` (checked before every step) and say why it stopped.

        Yields to the event loop every ``yield_every_s`` of sim time (with ``realtime``: sleeps while ahead
        of the wall clock), so other tasks run and can cancel it; ``interrupted()`` and closing are checked
        at those points, ``time_limit_s`` (absolute sim time) and ``max_time_s`` before every step.
        """
        self._check_lockstep()
        w = self.world
        t_end = w.time_s + max_time_s
        chunk = self.yield_every_s
        next_yield = w.time_s + chunk
        self.anchor()
        while True:
            if done():
                return RunResult.DONE
            if interrupted is not None and interrupted():
                return RunResult.INTERRUPTED
            if w.time_s >= t_end - 1e-9:
                return RunResult.TIMEOUT
            if w.time_s >= time_limit_s:
                return RunResult.TIME_LIMIT
            if self._closed:
                return RunResult.CLOSED
            with self._lock:
                while True:
                    self._step_locked()
                    self._flush()
                    t = w.time_s
                    if t >= next_yield or done() or t >= t_end - 1e-9 or t >= time_limit_s:
                        break
            if w.time_s >= next_yield:
                next_yield += chunk
                if self.realtime:  # never ahead of the wall clock; catch up when behind
                    await asyncio.sleep(max(0.0, (w.time_s - self.wall_target_s()) / self.speed))
                else:
                    await asyncio.sleep(0)

    def _pace(self) -> None:
        """The paced thread: step while not ahead of the wall clock, sleep otherwise."""
        w = self.world
        dt = w.control_dt
        try:
            while not self._stop.is_set():
                target = self.wall_target_s()
                behind = target - w.time_s
                if behind > self.max_catch_up_s:  # stalled: drop the excess rather than race
                    wall0, sim0 = self._anchor  # type: ignore[misc]
                    self._anchor = (wall0, sim0 - (behind - self.max_catch_up_s))
                    target = self.wall_target_s()
                n = 0
                while w.time_s + dt <= target + 1e-9 and n < 50 and not self._stop.is_set():
                    with self._lock:
                        self._step_locked()
                        self._lag_s = max(0.0, target - w.time_s)
                        self._state = self._snapshot()
                    self._flush()
                    n += 1
                if n == 0:
                    with self._lock:
                        if self._inbox:
                            self._apply_inbox()
                            self._state = self._snapshot()
                    self._flush()
                    self._stop.wait(max(0.0005, (w.time_s + dt - target) / self.speed))
        except BaseException as e:  # noqa: BLE001 - reported to every later caller
            self._error = e
            with self._lock:
                for a in self._actions.values():
                    self._finish(a, ActionStatus.INTERRUPTED)
            self._flush()
        finally:
            self.world.release_renderer()  # in the thread its GL context is current in
