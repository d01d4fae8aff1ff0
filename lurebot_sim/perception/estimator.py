"""State estimation on the tracker's poses: a constant-velocity Kalman filter per identity.

The tracker (:class:`~lurebot_sim.perception.pipeline.Perception`) hands over, every
camera frame, the robot's pose from the bottom camera and one (x, y, heading) per
top identity (0 = the lure, then the fish), each with how it was obtained:
measured on its own blob, measured on a blob it shares with another identity
(``merged``), or the tracker's own prediction (not measured). :class:`Estimator`
filters them: every identity, and the robot, is a constant-velocity target in
(x, y, heading) driven by white acceleration (the discrete white-noise
acceleration model, Bar-Shalom, Li & Kirubarajan 2001, *Estimation with
Applications to Tracking and Navigation*, §6.2, doi:10.1002/0471221279), and the
measurement noise follows the sample's confidence.

What it does with each way a frame can go wrong:

* **dropped frame / not measured**: predict only (the tracker's prediction is not a
  measurement; the filter's own is used instead).
* **merge** (two identities on one blob, the tracker's split): the measurement is
  used with the larger noise ``sigma_merged`` (the split places each part at its
  prediction, so its error is the prediction's, a few millimetres).
* **swap** (the tracker's identities crossed): each measurement is gated by its
  identity's innovation (Mahalanobis distance² above ``gate``: outside). When the
  measurements of two *fish* are each outside their own gate and inside the other's,
  they are *reassigned* (swapped back): both are consistent with the other target, so
  the evidence says the labels crossed, not the targets. The lure (identity 0) is
  never reassigned: the tracker re-anchors it on the robot's bottom-camera pose every
  frame, evidence the filter does not have, so when it jumps back from a fish to the
  lure a reassignment would lock the filter onto the fish. A measurement outside its gate
  that is not part of such a pair is *rejected* (predict only): it lies inside
  another identity's gate because it *is* that identity's blob, taken twice (a merge
  the tracker did not flag), or it is an outlier. After ``reacquire_frames``
  rejections in a row the identity is restarted on its measurement (the target
  really is there: the tracker re-acquired it).
* **late frame** (a frame time-stamped before the filter's time): the filter keeps
  its last ``history`` frames and the state before each; it rolls back to the state
  before the late frame's time, applies it, and replays the frames after it, so the
  result is the in-order estimate. A frame older than the whole history is dropped
  (counted ``late_too_old``).

**The lure's dynamics** (``sigma_coupled`` > 0). The lure is towed by the magnet under the
robot: its lateral stiffness (2.8 N/m on a 2 g lure, about 6 Hz, docs/physics.md) is far
faster than the camera, so at 30 frames/s a coupled lure sits at the magnet plus a lag that
friction and water set, and moves with the robot. The filter uses that as a second
measurement of the lure each frame it is coupled (its estimate within ``capture_radius`` of
the robot's): the robot's estimate plus the lure's offset from it, in the robot's frame
(learnt from the frames where the lure is measured on its own blob), and the robot's velocity
as the lure's. The robot's own camera measures it to a fraction of a millimetre, so a lure
under a fish (a merge) or unseen follows its magnet rather than its last velocity. Beyond the
capture radius the lure has slipped and is a free target again.

**The robot's commands** (``command_accel`` > 0). The controller's wheel-speed commands, handed to the
filter as they are sent (:meth:`Estimator.command`), reach the firmware ``command_delay`` later; its ramp
then moves each wheel's speed towards the command at no more than ``command_accel`` (the twin's firmware:
1.75 m/s² at 100 Hz, docs/physics.md). The filter predicts the robot the same way, in 10 ms ticks: its
wheel speeds (from the estimated velocity and turn rate, ``wheel_base`` apart) ramp towards the command in
effect, and the pose follows them (a known input of the motion model, Bar-Shalom et al. 2001, §5.2). The
covariance is propagated as for a constant-velocity target. So between frames, and over ``predict_ahead``
past the last one, the robot turns and speeds up as commanded instead of going straight on at its last
velocity.

Headings are wrapped with :func:`lurebot_sim.angles.wrap_angle`; a heading
measurement more than ``heading_gate`` off the prediction (the tracker's head/tail
flip) is not used (position is). Velocities are the filter's, not backward
differences. ``predict_ahead`` (s) hands over the estimate extrapolated that far
past the frame's time (0: the frame's time; the path tracker predicts over its own
``latency`` from its commands).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, replace

import numpy as np

from lurebot_sim.angles import wrap_angle
from lurebot_sim.physics.firmware import ramp
from lurebot_sim.tables import Table, value
from lurebot_sim.walls import DISC, Walls

_Q = "a white-acceleration spectral density; its square root is an acceleration change per √s"
_SIGMA = "a measurement standard deviation; the tank is 0.5 m across"


@dataclass(frozen=True)
class EstimatorConfig(Table):
    """The filter's noises (fitted on tracked twin episodes: docs/perception.md, "State estimation").

    ``q_*``: process noise (white acceleration) of the robot, the lure, the fish, in position
    (m²/s³) and heading (rad²/s³). ``sigma_*``: measurement noise of a pose measured on its
    own blob, of one on a merged blob, of the robot's LED pose (m), of a heading (rad). A target unmeasured
    for longer than ``coast`` (s) is held where it is (its velocity zeroed), not extrapolated further.

    ``q_lure_free`` > 0: a lure whose estimate lies beyond ``capture_radius`` of the robot's has slipped off its
    magnet; it is passive (it rests, or slows), so it is predicted with that smaller process noise, and its label
    and a fish's are swapped back whenever the crossed pairing fits both targets better (the tracker no longer
    anchors it on the robot there, and follows it by its motion alone).

    ``command_accel`` > 0: the robot is predicted from its wheel-speed commands (:meth:`Estimator.command`),
    each wheel ramping towards the command in effect (sent ``command_delay`` earlier) at that acceleration.

    ``sigma_coupled`` > 0 gives the filter the lure's dynamics (see :class:`Estimator`): while the lure's
    estimate lies within ``capture_radius`` of the robot's, the robot's pose plus the lure's offset from it
    (learnt at ``offset_gain`` per frame from the frames where the lure is measured alone) measures the lure's
    position with SD ``sigma_coupled``, and the robot's velocity the lure's with SD ``sigma_coupled_v``.
    """

    q_robot: float = value(0.125, 0.0, 1e3, "m²/s³", _Q, lo_open=True)
    q_lure: float = value(20.0, 0.0, 1e3, "m²/s³", _Q, lo_open=True)
    q_fish: float = value(5.0, 0.0, 1e3, "m²/s³", _Q, lo_open=True)
    q_heading: float = value(50.0, 0.0, 1e5, "rad²/s³", _Q, lo_open=True)
    sigma_pos: float = value(0.001, 0.0, 0.5, "m", _SIGMA, lo_open=True)
    sigma_merged: float = value(0.016, 0.0, 0.5, "m", _SIGMA, lo_open=True)
    sigma_robot: float = value(0.0007, 0.0, 0.5, "m", _SIGMA, lo_open=True)
    sigma_heading: float = value(0.1, 0.0, math.pi, "rad", "an angle's error lies in [0, π]", lo_open=True)
    gate: float = value(13.8, 0.0, 1e4, "", "a squared Mahalanobis distance (2 degrees of freedom: 13.8 is the "
                        "chi² 99.9 % point)", lo_open=True)
    heading_gate: float = value(1.0, 0.0, math.pi, "rad", "a heading innovation lies in [0, π]", lo_open=True)
    reacquire_frames: int = value(5, 1, 1000, "frames", "a restart needs at least one rejected frame")
    history: int = value(10, 1, 1000, "frames", "a late frame is applied only within the kept frames")
    coast: float = value(0.2, 0.0, 60.0, "s", "a minute unseen is a lost target", lo_open=True)
    predict_ahead: float = value(0.0, 0.0, 1.0, "s", "beyond a second a constant-velocity prediction of a fish "
                                 "is a guess")
    sigma_coupled: float = value(0.0, 0.0, 0.5, "m", "a spread of the lure about its magnet; 0: the lure is a "
                                 "free target")
    sigma_coupled_v: float = value(0.05, 0.0, 10.0, "m/s", "a spread of the lure's velocity about the robot's",
                                   lo_open=True)
    capture_radius: float = value(0.03, 0.0, 0.5, "m", "the magnet's reach; the twin's is 30 mm (docs/physics.md)",
                                  lo_open=True)
    offset_gain: float = value(0.1, 0.0, 1.0, "", "a learning rate per frame lies in [0, 1]")
    q_lure_free: float = value(0.0, 0.0, 1e3, "m²/s³", _Q + "; 0: the lure's own q_lure off its magnet too")
    command_accel: float = value(0.0, 0.0, 100.0, "m/s²", "a wheel's ramp towards its command; 0: the robot's "
                                 "commands are not used (ten g is beyond any wheel's grip)")
    command_delay: float = value(0.0, 0.0, 1.0, "s", "a command's way from the host to the firmware")


class _Target:
    """One constant-velocity target in (x, y, heading).

    The three axes are independent in this model (white acceleration on each, a diagonal
    measurement noise, a diagonal start), so the 6-state filter is three 2-state filters
    (position, rate) run in plain floats: ``s[a] = [position, rate]``, ``c[a] = [P_pp, P_pr, P_rr]``.
    :attr:`x` and :attr:`P` give the joint state (x, y, θ, vx, vy, ω) and its covariance.
    """

    __slots__ = ("s", "c", "t", "rejected", "q", "seen")

    def __init__(self, q: float, q_heading: float):
        self.q = (q, q, q_heading)
        self.s = [[math.nan, math.nan] for _ in range(3)]
        self.c = [[0.0, 0.0, 0.0] for _ in range(3)]
        self.t = self.seen = -math.inf
        self.rejected = 0

    @property
    def live(self) -> bool:
        return math.isfinite(self.s[0][0])

    @property
    def x(self) -> np.ndarray:
        return np.array([a[0] for a in self.s] + [a[1] for a in self.s])

    @property
    def P(self) -> np.ndarray:
        P = np.zeros((6, 6))
        for a, (pp, pr, rr) in enumerate(self.c):
            P[a, a], P[a, a + 3], P[a + 3, a], P[a + 3, a + 3] = pp, pr, pr, rr
        return P

    def copy(self) -> "_Target":
        c = type(self).__new__(type(self))
        c.q, c.t, c.rejected, c.seen = self.q, self.t, self.rejected, self.seen
        c.s, c.c = [list(a) for a in self.s], [list(a) for a in self.c]
        self._copy_into(c)
        return c

    def _copy_into(self, other: "_Target") -> None:
        """What a kind of target adds to its copy."""

    def start(self, t: float, z: np.ndarray, sigma: float, sigma_heading: float) -> None:
        v0 = 0.3  # m/s: a target's speed is unknown at its first sight (the fish's bursts reach ~0.3 m/s)
        heading = float(z[2]) if math.isfinite(z[2]) else 0.0
        self.s = [[float(z[0]), 0.0], [float(z[1]), 0.0], [heading, 0.0]]
        self.c = [[sigma**2, 0.0, v0**2], [sigma**2, 0.0, v0**2],
                  [sigma_heading**2 if math.isfinite(z[2]) else math.pi**2, 0.0, 10.0**2]]
        self.t = self.seen = t
        self.rejected = 0

    def _ahead(self, dt: float):
        s, c = [], []
        for (p, r), (pp, pr, rr), q in zip(self.s, self.c, self.q):
            s.append([p + r * dt, r])
            c.append([pp + 2.0 * dt * pr + dt * dt * rr + q * dt**3 / 3.0, pr + dt * rr + q * dt * dt / 2.0,
                      rr + q * dt])
        s[2][0] = wrap_angle(s[2][0])
        return s, c

    def predicted(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """State (x, y, θ, vx, vy, ω) and covariance at ``t`` (≥ the target's time), the target unchanged."""
        if t > self.t:
            keep = self.s, self.c
            self.s, self.c = self._ahead(t - self.t)
            out = self.x, self.P
            self.s, self.c = keep
            return out
        return self.x, self.P

    def predict(self, t: float, walls: Walls | None = None) -> None:
        if self.live and t > self.t:
            self.s, self.c = self._ahead(t - self.t)
            if walls is not None:
                self.keep_inside(walls)
        self.t = max(self.t, t)

    def keep_inside(self, walls: Walls) -> None:
        """A predicted position beyond a wall is put back on it and the velocity into the wall removed
        (the constraint applied to the estimate by projection: Simon 2010, doi:10.1049/iet-cta.2009.0032)."""
        x, y = self.s[0][0], self.s[1][0]
        cx, cy = walls.clamp_point(x, y)
        if (cx, cy) == (x, y):
            return
        nx, ny = x - cx, y - cy
        n = math.hypot(nx, ny)
        self.s[0][0], self.s[1][0] = cx, cy
        out = (self.s[0][1] * nx + self.s[1][1] * ny) / n
        if out > 0.0:
            self.s[0][1] -= out * nx / n
            self.s[1][1] -= out * ny / n

    def d2(self, z: np.ndarray, sigma: float) -> float:
        """Squared Mahalanobis distance of a position measurement (the target predicted to its time already)."""
        r = sigma * sigma
        return ((z[0] - self.s[0][0]) ** 2 / (self.c[0][0] + r) + (z[1] - self.s[1][0]) ** 2 / (self.c[1][0] + r))

    def update(self, z: np.ndarray, sigma: float, sigma_heading: float, heading_gate: float,
               seen: bool = True) -> None:
        """A pose measurement ``z``; ``seen``: by the camera (False: a pseudo-measurement, which neither resets
        the rejections nor counts as a sight)."""
        use_heading = math.isfinite(z[2]) and abs(wrap_angle(float(z[2]) - self.s[2][0])) <= heading_gate
        for a in range(3 if use_heading else 2):
            (p, rate), (pp, pr, rr) = self.s[a], self.c[a]
            nu = float(z[a]) - p
            if a == 2:
                nu = wrap_angle(nu)
            S = pp + (sigma if a < 2 else sigma_heading) ** 2
            kp, kr = pp / S, pr / S
            self.s[a] = [p + kp * nu, rate + kr * nu]
            self.c[a] = [pp - kp * kp * S, pr - kp * kr * S, rr - kr * kr * S]
        self.s[2][0] = wrap_angle(self.s[2][0])
        if seen:
            self.rejected = 0
            self.seen = self.t

    def update_rate(self, v, sigma: float) -> None:
        """A measurement ``v`` (vx, vy) of the velocity with SD ``sigma`` on each axis."""
        r = sigma * sigma
        for a in range(2):
            (p, rate), (pp, pr, rr) = self.s[a], self.c[a]
            nu = float(v[a]) - rate
            S = rr + r
            kp, kr = pr / S, rr / S
            self.s[a] = [p + kp * nu, rate + kr * nu]
            self.c[a] = [pp - kp * kp * S, pr - kp * kr * S, rr - kr * kr * S]

    def hold_if_lost(self, coast: float) -> None:
        """Unmeasured for longer than ``coast``: stop extrapolating (the rates zeroed)."""
        if self.live and self.t - self.seen > coast:
            for a in self.s:
                a[1] = 0.0


class _Robot(_Target):
    """The robot: a constant-velocity target that, once told its wheel-speed commands, is predicted by them.

    ``commands``: (time in effect, left, right) in the order sent, shared by the target's copies (a late frame's
    rollback replays the same commands); ``accel``: each wheel's ramp (m/s²); ``half_base``: half the wheel base.
    """

    __slots__ = ("commands", "accel", "half_base")
    TICK = 0.01  # s: the firmware's ramp runs at 100 Hz
    KEEP = 64  # commands kept (two seconds at 30 Hz, beyond any frame's rollback)

    def __init__(self, q: float, q_heading: float, accel: float = 0.0, wheel_base: float | None = None):
        super().__init__(q, q_heading)
        self.commands: list[tuple[float, float, float]] = []
        self.accel = accel
        self.half_base = None if wheel_base is None else 0.5 * wheel_base

    def _copy_into(self, other: "_Target") -> None:
        other.commands, other.accel, other.half_base = self.commands, self.accel, self.half_base

    def command(self, t: float, left: float, right: float) -> None:
        if self.commands and t < self.commands[-1][0]:
            raise ValueError(f"commands must come in time order; got t = {t} after {self.commands[-1][0]}")
        self.commands.append((float(t), float(left), float(right)))
        if len(self.commands) > self.KEEP:
            del self.commands[0]

    def _in_effect(self, t: float):
        k = bisect.bisect_right(self.commands, (t, math.inf, math.inf))
        return self.commands[k - 1] if k else None

    def _ahead(self, dt: float):
        s, c = super()._ahead(dt)  # the covariance, and the pose where no command is known yet
        if self.accel <= 0.0 or not self.commands or self._in_effect(self.t + dt) is None:
            return s, c
        x, y, th = self.s[0][0], self.s[1][0], self.s[2][0]
        hb = self.half_base
        v = self.s[0][1] * math.cos(th) + self.s[1][1] * math.sin(th)
        left, right = v - self.s[2][1] * hb, v + self.s[2][1] * hb
        t, end = self.t, self.t + dt
        while t < end - 1e-12:
            h = min(self.TICK, end - t)
            cmd = self._in_effect(t)
            if cmd is None:  # before the first command in effect: the wheels go on as they go
                l2, r2 = left, right
            else:
                step = self.accel * h
                l2, r2 = ramp(left, cmd[1], step), ramp(right, cmd[2], step)  # the firmware's own law
            w = (r2 - l2 + right - left) / (4.0 * hb)  # the tick's mean turn rate
            mid = th + 0.5 * h * w
            v = 0.25 * (left + right + l2 + r2)
            x, y, th = x + h * v * math.cos(mid), y + h * v * math.sin(mid), th + h * w
            left, right, t = l2, r2, t + h
        v, w = 0.5 * (left + right), (right - left) / (2.0 * hb)
        s[0] = [x, v * math.cos(th)]
        s[1] = [y, v * math.sin(th)]
        s[2] = [wrap_angle(th), w]
        return s, c


@dataclass
class _Frame:
    t: float
    poses: np.ndarray  # (N, 3)
    measured: np.ndarray  # (N,) bool
    merged: np.ndarray  # (N,) bool
    robot: np.ndarray  # (3,)
    robot_measured: bool


class Estimator:
    """Robot, lure and fish estimated from the tracker's frames, one :class:`EstimatorConfig`.

    ``step(tracked)`` takes a :class:`~lurebot_sim.perception.pipeline.TrackedPoses` and returns one
    with the filtered poses and velocities (flags and timing unchanged); ``update(...)`` does the
    same on bare arrays. Lure and fish are kept inside ``walls`` (the arena, a
    :class:`~lurebot_sim.walls.Walls`; None: anywhere): a prediction that leaves it (a fish coasting
    along the wall, unseen) is put back on the wall. :attr:`counts` tallies what it did (``reassigned``, ``rejected``,
    ``reacquired``, ``late_frames``, ``late_too_old``, ``merged_updates``, ``predicted_only``, ``coupled_updates``,
    ``free_lure_frames``, ``commands``: the robot's commands it predicted from).
    """

    def __init__(self, config: EstimatorConfig | None = None, n_targets: int = 2, walls: Walls | None = DISC,
                 wheel_base: float | None = None):
        if n_targets < 1:
            raise ValueError(f"n_targets must be >= 1 (the lure at least); got {n_targets}")
        self.config = config or EstimatorConfig()
        if self.config.command_accel > 0.0 and not (wheel_base is not None and wheel_base > 0.0):
            raise ValueError(f"command_accel = {self.config.command_accel} predicts the robot from its wheel "
                             f"commands: the estimator needs the robot's wheel_base (m); got {wheel_base!r}")
        self.wheel_base = wheel_base
        self.n = n_targets
        self.walls = walls
        self.reset()

    def reset(self) -> None:
        c = self.config
        self.robot = _Robot(c.q_robot, c.q_heading, c.command_accel, self.wheel_base)
        self.targets = [_Target(c.q_lure if i == 0 else c.q_fish, c.q_heading) for i in range(self.n)]
        self.t = -math.inf
        self._frames: list[_Frame] = []
        #: The lure's offset from the robot in the robot's frame (m), learnt while it is coupled.
        self.lure_offset = np.zeros(2)
        self._states: list[tuple] = []  # the state before each kept frame
        self.counts = {k: 0 for k in ("frames", "reassigned", "rejected", "reacquired", "late_frames",
                                      "late_too_old", "merged_updates", "predicted_only", "coupled_updates",
                                      "free_lure_frames", "commands")}

    # ---- the robot's commands -------------------------------------------------------------------------
    def command(self, t: float, left: float, right: float) -> None:
        """The wheel-speed commands (m/s) sent at ``t`` (the twin's clock); used with ``command_accel`` > 0."""
        if self.config.command_accel > 0.0:
            if not (math.isfinite(t) and math.isfinite(left) and math.isfinite(right)):
                raise ValueError(f"a command needs a finite time and wheel speeds; got t = {t}, {left}, {right}")
            self.robot.command(t + self.config.command_delay, left, right)
            self.counts["commands"] += 1

    # ---- frames in and out of order -------------------------------------------------------------------
    def update(self, t: float, poses, measured, merged, robot_pose, robot_measured: bool) -> None:
        """Apply one frame (in order, or late: rolled back and replayed)."""
        poses = np.asarray(poses, float).reshape(self.n, 3)
        frame = _Frame(float(t), poses.copy(), np.asarray(measured, bool).copy(), np.asarray(merged, bool).copy(),
                       np.asarray(robot_pose, float).reshape(3).copy(), bool(robot_measured))
        if not math.isfinite(frame.t):
            raise ValueError(f"a frame's time must be finite; got {t!r}")
        self.counts["frames"] += 1
        if frame.t >= self.t:
            self._keep(frame)
            self._apply(frame)
            return
        self.counts["late_frames"] += 1
        k = bisect.bisect_right([f.t for f in self._frames], frame.t)
        if k == 0:
            self.counts["late_too_old"] += 1
            return
        later = self._frames[k:]
        robot, targets, offset = self._states[k]
        self.robot, self.targets, self.lure_offset = robot.copy(), [x.copy() for x in targets], offset.copy()
        self.t = self._frames[k - 1].t
        del self._frames[k:], self._states[k:]
        for f in [frame, *later]:
            self._keep(f)
            self._apply(f)

    def _keep(self, frame: _Frame) -> None:
        self._frames.append(frame)
        self._states.append((self.robot.copy(), [x.copy() for x in self.targets], self.lure_offset.copy()))
        excess = len(self._frames) - self.config.history
        if excess > 0:
            del self._frames[:excess], self._states[:excess]

    def _apply(self, f: _Frame) -> None:
        c = self.config
        self.t = f.t
        # The robot: its own camera, its own target.
        self.robot.predict(f.t)
        self.robot.hold_if_lost(c.coast)
        if f.robot_measured and np.all(np.isfinite(f.robot[:2])):
            self._measure(self.robot, f.t, f.robot, c.sigma_robot)
        # The top identities: gate, reassign a crossed pair, update.
        free = c.q_lure_free > 0.0 and self.robot.live and self.targets[0].live and not self._coupled(self.targets[0])
        if c.q_lure_free > 0.0:  # a lure off its magnet is passive: it rests or slows
            q = c.q_lure_free if free else c.q_lure
            self.targets[0].q = (q, q, c.q_heading)
        for x in self.targets:
            x.predict(f.t, self.walls)
            x.hold_if_lost(c.coast)
        self.counts["free_lure_frames"] += int(free)
        z = f.poses
        usable = f.measured & np.all(np.isfinite(z[:, :2]), axis=1)
        sig = np.where(f.merged, c.sigma_merged, c.sigma_pos)
        n = self.n
        d2 = np.full((n, n), np.inf)  # d2[i, j]: measurement j against identity i
        for i, x in enumerate(self.targets):
            if x.live:
                for j in np.flatnonzero(usable):
                    d2[i, j] = x.d2(z[j], sig[j])
        assign = list(range(n))
        outside = [bool(usable[i] and self.targets[i].live and d2[i, i] > c.gate) for i in range(n)]
        if free:
            # Off its magnet the tracker follows the lure by its motion alone, and the lure is passive: the labels of
            # the lure and a fish it crossed are swapped back when the crossed pairing fits both targets better
            # (the two-target global nearest neighbour), even if the fish's target was already pulled towards the
            # lure's blob.
            for j in range(1, n):
                if (usable[0] and usable[j] and assign[0] == 0 and assign[j] == j and d2[0, j] <= c.gate
                        and d2[j, 0] <= c.gate and d2[0, j] + d2[j, 0] < d2[0, 0] + d2[j, j]):
                    assign[0], assign[j] = j, 0
                    outside[0] = outside[j] = False
                    self.counts["reassigned"] += 1
                    break
        # Fish among fish: the lure's identity on its magnet is the tracker's, anchored on the robot.
        for i in range(1, n):
            for j in range(i + 1, n):
                if (outside[i] and outside[j] and assign[i] == i and assign[j] == j
                        and d2[i, j] <= c.gate and d2[j, i] <= c.gate):
                    assign[i], assign[j] = j, i
                    outside[i] = outside[j] = False
                    self.counts["reassigned"] += 1
        for i, x in enumerate(self.targets):
            j = assign[i]
            if not usable[j]:
                self.counts["predicted_only"] += 1
                continue
            if outside[i]:
                x.rejected += 1
                self.counts["rejected"] += 1
                if x.rejected < c.reacquire_frames:
                    continue
                self.counts["reacquired"] += 1
                x.start(f.t, z[j], sig[j], c.sigma_heading)
                continue
            if f.merged[j]:
                self.counts["merged_updates"] += 1
            self._measure(x, f.t, z[j], sig[j])
            if i == 0 and j == 0 and not f.merged[0]:
                self._learn_offset(z[0])
        if c.sigma_coupled > 0.0:
            self._couple()

    def _offset_world(self) -> np.ndarray:
        th = self.robot.s[2][0]
        ct, st = math.cos(th), math.sin(th)
        ox, oy = self.lure_offset
        return np.array([ct * ox - st * oy, st * ox + ct * oy])

    def _coupled(self, lure: _Target) -> bool:
        return (self.robot.live and lure.live and math.hypot(lure.s[0][0] - self.robot.s[0][0],
                                                             lure.s[1][0] - self.robot.s[1][0])
                <= self.config.capture_radius)

    def _learn_offset(self, z: np.ndarray) -> None:
        """The lure measured on its own blob, within the magnet's reach: its offset from the robot, learnt."""
        c, r = self.config, self.robot
        if c.sigma_coupled <= 0.0 or not r.live:
            return
        dx, dy = float(z[0]) - r.s[0][0], float(z[1]) - r.s[1][0]
        if math.hypot(dx, dy) > c.capture_radius:
            return
        th = r.s[2][0]
        ct, st = math.cos(th), math.sin(th)
        local = np.array([ct * dx + st * dy, -st * dx + ct * dy])
        self.lure_offset += c.offset_gain * (local - self.lure_offset)

    def _couple(self) -> None:
        """The lure's dynamics: a coupled lure measured by its magnet (the robot plus the learnt offset)."""
        lure, r, c = self.targets[0], self.robot, self.config
        if not self._coupled(lure):
            return
        z = np.array([r.s[0][0], r.s[1][0], math.nan])
        z[:2] += self._offset_world()
        lure.update(z, c.sigma_coupled, c.sigma_heading, c.heading_gate, seen=False)
        lure.update_rate((r.s[0][1], r.s[1][1]), c.sigma_coupled_v)
        self.counts["coupled_updates"] += 1

    def _measure(self, x: _Target, t: float, z: np.ndarray, sigma: float) -> None:
        c = self.config
        if not x.live:
            x.start(t, z, sigma, c.sigma_heading)
        else:
            x.update(z, sigma, c.sigma_heading, c.heading_gate)

    # ---- estimates ----------------------------------------------------------------------------------------
    def estimate(self, t: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(robot (3,), poses (N, 3), velocities (N, 2)) at ``t`` (default: the last frame's time plus
        ``predict_ahead``), NaN for a target never seen."""
        t = self.t + self.config.predict_ahead if t is None else t
        robot = self.robot.predicted(t)[0][:3] if self.robot.live else np.full(3, np.nan)
        poses, vel = np.full((self.n, 3), np.nan), np.full((self.n, 2), np.nan)
        for i, x in enumerate(self.targets):
            if x.live:
                st = x.predicted(t)[0]
                poses[i], vel[i] = st[:3], st[3:5]
        return robot, poses, vel

    def step(self, tracked):
        """The tracker's :class:`TrackedPoses` of one frame in, the estimate of that frame out."""
        self.update(tracked.t, tracked.poses, tracked.measured, tracked.merged, tracked.robot_pose,
                    tracked.robot_measured)
        robot, poses, vel = self.estimate()
        return replace(tracked, robot_pose=robot, poses=poses, velocities=vel)

    __call__ = step


#: Names of ``[perception] estimator``: "" (the tracker's poses as they are) or the filter.
ESTIMATORS = ("", "kalman")


def make_estimator(kind: str, settings: dict | None = None, n_targets: int = 2,
                   walls: Walls | None = DISC, wheel_base: float | None = None) -> Estimator | None:
    """The estimator ``[perception] estimator`` names, with ``estimator_settings`` (keys of
    :class:`EstimatorConfig`); None for ``""``."""
    if kind not in ESTIMATORS:
        raise ValueError(f"estimator must be one of {ESTIMATORS}; got {kind!r}")
    if kind == "":
        if settings:
            raise ValueError(f"estimator_settings {settings!r} given without an estimator (estimator = '')")
        return None
    return Estimator(EstimatorConfig.from_table(settings or {}), n_targets=n_targets, walls=walls,
                     wheel_base=wheel_base)


def replay(frames, config: EstimatorConfig, n_targets: int = 2, walls: Walls | None = DISC) -> dict[str, np.ndarray]:
    """The estimates of a recorded sequence of :class:`TrackedPoses` (in order), as arrays over frames:
    ``robot`` (T, 3), ``poses`` (T, N, 3), ``velocities`` (T, N, 2)."""
    est = Estimator(config, n_targets, walls)
    out = [est.step(f) for f in frames]
    return {"robot": np.array([o.robot_pose for o in out]), "poses": np.array([o.poses for o in out]),
            "velocities": np.array([o.velocities for o in out])}
