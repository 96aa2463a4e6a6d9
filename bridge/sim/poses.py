"""Controllable motion: a scenario whose plan another thread changes while the simulator samples it.

``ControllableMotion`` wraps a base scenario and plays it until told otherwise; then it holds an
orientation still, turns smoothly to an orientation, tumbles through all orientations, makes N
full turns about a body axis, or returns to the base scenario. This is how the simulated person
(``bridge.sim.person``) moves the simulated device.

Every change takes effect at the current simulated time (``now_s``: the latest time sampled) and
keeps the truth continuous and smooth. At a change the motion in progress is brought to rest over
``PoseSettings.settle_s`` by a cubic Hermite profile that starts with the present body rate,
angular acceleration, velocity and acceleration, so attitude, rate and acceleration are all
continuous; the new motion is composed on top of that settling:

    q(u) = q0 * D(u) * M(u),    omega(u) = conj(M) omega_D M + omega_M,    p(u) = p0 + ...

with D the settling rotation (two fixed-axis rotations: along the initial rate and the initial
angular acceleration) and M the commanded motion (fixed-axis S-curve turns, or a ZYX Euler tumble).
Each piece is a closed form with its exact body rate, so integrating the angular velocity
reproduces the quaternion, as ``bridge.sim.motion``'s helpers guarantee for the base scenarios.

Time: the simulators sample device time, which restarts at 0 when the device reboots. The motion
runs on its own clock that continues across such reboots: a ``truth`` query earlier than the
previous one starts a new epoch that continues from where the motion was (a person's hand does
not jump back when the board resets). ``truth_at`` evaluates the plan without moving the clock.
With no command ever given, ``truth`` returns exactly the base scenario's truth.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from bridge import quaternion as qm
from bridge.sim.earth import GRAVITY_MPS2
from bridge.sim.motion import SCurve, TruthState
from bridge.sim.pose_parts import (
    Kinematics,
    Move,
    Settle,
    axis_turn,
    carry,
    compose,
    tumble_rotation,
)
from bridge.sim.scenarios import Scenario

Quat = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]

BODY_AXES: dict[str, Vec3] = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}
"""Body FRD axes by name: X roll (forward), Y pitch (right), Z yaw (down)."""

_HISTORY = 64
"""Plan segments kept for queries of the past (``truth_at``); older ones are forgotten."""
_DIFF_STEP_S = 1e-5
"""Step of the central difference that gives the angular acceleration at a change."""
_Plan = Callable[[Kinematics, Kinematics], tuple[Move, float, Quat | None]]
"""(state at the change, state once the previous motion settled) -> (commanded motion, its
duration from the change in s, the attitude aimed at)."""
_REST_TOLERANCE = 1e-9
"""Rate (rad/s), velocity (m/s) and acceleration (m/s^2) below which a base scenario is at rest."""


@dataclass(frozen=True)
class PoseSettings:
    """How fast a hand moves the device (human-like defaults; all rest-to-rest S-curves from
    ``bridge.sim.motion.SCurve``, whose peak acceleration is 1.5 cruise / ramp)."""

    settle_s: float = 0.5
    """Time to bring the motion in progress to rest at a change."""
    turn_rate_dps: float = 90.0
    """Cruise rate of a turn to an orientation or about an axis, deg/s."""
    turn_ramp_s: float = 0.6
    """Peak angular acceleration 1.5 * 90 / 0.6 = 225 deg/s^2."""
    carry_speed_mps: float = 0.4
    """Cruise speed when carrying the device back to where the base scenario starts, m/s."""
    carry_ramp_s: float = 0.8
    """Peak acceleration 1.5 * 0.4 / 0.8 = 0.75 m/s^2."""
    tumble_rates_dps: Vec3 = (80.0, 5.0, 75.0)
    """Steady roll, pitch and yaw (ZYX Euler) rates of a tumble, deg/s: the compass dance of a
    person who spins the device about its long axis while slowly swinging that axis round and
    over. Then any fixed direction (the field, gravity) seen from the device passes through all
    80 of ArduPilot's sphere sections within about a minute (at most 71 s from 64 random start
    attitudes, median 53 s; smooth random tumbles need minutes for the last few), at body
    rates up to 160 deg/s."""
    tumble_wiggle_dps: float = 0.0
    """Amplitude of a slow swing on each Euler rate (``phases`` pick where it starts), deg/s."""
    tumble_ramp_s: float = 1.5
    """Time a tumble takes to speed up from rest."""

    def __post_init__(self) -> None:
        for name in ("settle_s", "turn_rate_dps", "turn_ramp_s", "carry_speed_mps"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"PoseSettings.{name} must be > 0, got {value!r}")
        for name in ("carry_ramp_s", "tumble_ramp_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"PoseSettings.{name} must be > 0 s, got {value!r}")


DEFAULT_POSE_SETTINGS = PoseSettings()


@dataclass(frozen=True)
class MotionChange:
    """What a command did, in the motion's simulated time (s).

    ``changed_s``: when it took effect; ``moving_s``: when the commanded motion itself starts
    (after ``delay_s``); ``settled_s``: from when the device rests in the commanded pose (inf for
    a tumble; for ``resume_base`` the moment the base scenario takes over); ``target``: the
    attitude (w, x, y, z) aimed at, if any.
    """

    kind: str
    changed_s: float
    moving_s: float
    settled_s: float
    target: Quat | None = None


class _BaseSegment:
    """The base scenario from ``start_s`` on, at base time ``base_time_s`` then."""

    def __init__(self, base: Scenario, start_s: float, base_time_s: float, sign: float) -> None:
        self.base = base
        self.start_s = start_s
        self.base_time_s = base_time_s
        self.sign = sign

    def _base_truth(self, t_s: float) -> TruthState:
        return self.base.truth(max(0.0, t_s - self.start_s + self.base_time_s))

    def truth(self, t_s: float, time_s: float) -> TruthState:
        s = self._base_truth(t_s)
        if self.sign == 1.0 and self.start_s == self.base_time_s and t_s == time_s:
            return s  # the base itself: bit-identical
        q = s.quaternion if self.sign == 1.0 else -s.quaternion
        return dataclasses.replace(s, time_s=time_s, quaternion=q)

    def kinematics(self, t_s: float) -> Kinematics:
        s = self._base_truth(t_s)
        k = self.sign
        q = s.quaternion.tolist()
        return Kinematics(
            (k * q[0], k * q[1], k * q[2], k * q[3]),
            _vec(s.angular_velocity_rads),
            _vec(s.position_m),
            _vec(s.velocity_mps),
            _vec(s.acceleration_mps2),
        )


class _ControlSegment:
    """A commanded motion from ``start_s``: settling of the previous motion composed with
    ``move``, both in local time u = t - start_s."""

    def __init__(self, start_s: float, start: Kinematics, settle: Settle, move: Move) -> None:
        self.start_s = start_s
        self.start = start
        self.settle = settle
        self.move = move

    def kinematics(self, t_s: float) -> Kinematics:
        return compose(self.start, self.settle, self.move, t_s - self.start_s)

    def truth(self, t_s: float, time_s: float) -> TruthState:
        return _truth(self.kinematics(t_s), time_s)


_Segment = _BaseSegment | _ControlSegment


class ControllableMotion:
    """A ``Scenario`` (``truth(t_s)``) whose plan may be changed from any thread.

    Commands (``hold``, ``turn_to``, ``turn_about``, ``tumble``, ``resume_base``) act at
    ``now_s`` and return a ``MotionChange``; ``delay_s`` postpones the commanded motion itself
    (the previous motion still settles at once: a person stops, then reacts).
    """

    def __init__(
        self,
        base: Scenario,
        settings: PoseSettings = DEFAULT_POSE_SETTINGS,
        name: str | None = None,
    ) -> None:
        self.base = base
        self.settings = settings
        self.name = name or base.name
        self.description = f"{base.description}; under the simulated operator's control"
        self._lock = threading.Lock()
        self._segments: list[_Segment] = [_BaseSegment(base, 0.0, 0.0, 1.0)]
        self._starts: list[float] = [0.0]
        self._now_s = 0.0
        self._epoch_offset_s = 0.0
        self._last_device_s = 0.0
        self._sampled = False
        self.changes = 0

    # ----------------------------------------------------------------------- the scenario side

    @property
    def now_s(self) -> float:
        """The motion's clock: the latest time sampled (continues across device reboots)."""
        with self._lock:
            return self._now_s

    def truth(self, t_s: float) -> TruthState:
        """The truth at device time ``t_s``; advances the motion's clock (see the module doc)."""
        if not (t_s >= 0.0 and math.isfinite(t_s)):
            raise ValueError(f"scenario time must be finite and >= 0 s, got {t_s!r}")
        with self._lock:
            if self._sampled and t_s < self._last_device_s:
                # The device restarted its clock: continue the motion from where it was.
                self._epoch_offset_s = self._now_s - t_s
            self._sampled = True
            self._last_device_s = t_s
            phys = t_s + self._epoch_offset_s
            self._now_s = max(self._now_s, phys)
            segment = self._segment_at(phys)
        return segment.truth(phys, t_s)

    def truth_at(self, t_s: float) -> TruthState:
        """The truth at the motion's time ``t_s`` without moving its clock (for checks)."""
        with self._lock:
            segment = self._segment_at(t_s)
        return segment.truth(t_s, t_s)

    def _segment_at(self, t_s: float) -> _Segment:
        return self._segments[max(0, bisect.bisect_right(self._starts, t_s) - 1)]

    def _kinematics_at(self, t_s: float) -> Kinematics:
        return self._segment_at(t_s).kinematics(t_s)

    # ----------------------------------------------------------------------- commands

    def hold(self) -> MotionChange:
        """Come to rest where the device is and stay there."""
        return self._command("hold", lambda start, end: (Move(), 0.0, None), delay_s=0.0)

    def turn_to(self, target: Sequence[float], delay_s: float = 0.0) -> MotionChange:
        """Turn to attitude ``target`` (w, x, y, z, body FRD -> NED) by the shortest rotation
        along an S-curve, after ``delay_s``, and hold it."""
        goal = qm.normalize(target)

        def plan(start: Kinematics, settled: Kinematics) -> tuple[Move, float, Quat | None]:
            rotation = qm.log(qm.multiply(qm.conjugate(settled.q), goal))
            move, duration = self._rotation_move(rotation, delay_s)
            return move, duration, goal

        return self._command("turn", plan, delay_s)

    def turn_about(
        self, axis: str | Sequence[float], turns: float, delay_s: float = 0.0
    ) -> MotionChange:
        """``turns`` full turns (negative: the other way) about a body axis ("X", "Y", "Z" or a
        vector), after ``delay_s``, ending where it started, and hold."""
        vector = BODY_AXES[axis.upper()] if isinstance(axis, str) else _vec(axis)
        n = math.sqrt(sum(c * c for c in vector))
        if not (n > 0 and math.isfinite(n) and math.isfinite(turns) and turns != 0):
            raise ValueError(f"need a non-zero axis and turn count, got {axis!r}, {turns!r}")
        angle = 2.0 * math.pi * turns
        rotation = (vector[0] / n * angle, vector[1] / n * angle, vector[2] / n * angle)

        def plan(start: Kinematics, settled: Kinematics) -> tuple[Move, float, Quat | None]:
            move, duration = self._rotation_move(rotation, delay_s)
            return move, duration, settled.q

        return self._command("turns", plan, delay_s)

    def tumble(self, delay_s: float = 0.0, phases: Vec3 = (0.0, 0.0, 0.0)) -> MotionChange:
        """Turn through all orientations until the next command (see ``PoseSettings``);
        ``phases`` (rad) vary the swing of each Euler rate, so tumbles need not repeat."""
        s = self.settings
        rates = tuple(math.radians(r) for r in s.tumble_rates_dps)
        wiggle = math.radians(s.tumble_wiggle_dps)

        def plan(start: Kinematics, settled: Kinematics) -> tuple[Move, float, Quat | None]:
            rotation = tumble_rotation(rates, wiggle, phases, s.tumble_ramp_s, delay_s)
            return Move(rotation=rotation), math.inf, None

        return self._command("tumble", plan, delay_s)

    def resume_base(self, delay_s: float = 0.0, base_time_s: float = 0.0) -> MotionChange:
        """Carry the device back to the base scenario's pose at ``base_time_s`` (where it must
        be at rest, as every built-in scenario is at time 0) and play the base from there."""
        rest = self.base.truth(base_time_s)
        moving = max(
            float(abs(rest.angular_velocity_rads).max()),
            float(abs(rest.velocity_mps).max()),
            float(abs(rest.acceleration_mps2).max()),
        )
        if moving > _REST_TOLERANCE:
            raise ValueError(
                f"the base scenario {self.base.name!r} moves at its time {base_time_s} s; "
                "it can only be resumed where it rests"
            )
        goal = qm.normalize(rest.quaternion)
        goal_p = _vec(rest.position_m)
        s = self.settings

        def plan(start: Kinematics, settled: Kinematics) -> tuple[Move, float, Quat | None]:
            rotation = qm.log(qm.multiply(qm.conjugate(settled.q), goal))
            move, duration = self._rotation_move(rotation, delay_s)
            offset = (goal_p[0] - settled.p[0], goal_p[1] - settled.p[1], goal_p[2] - settled.p[2])
            distance = math.sqrt(sum(c * c for c in offset))
            if distance > 1e-12:
                profile = SCurve(distance, s.carry_speed_mps, s.carry_ramp_s)
                move = Move(move.rotation, carry(offset, profile, delay_s))
                duration = max(duration, delay_s + profile.duration_s)
            return move, duration, goal

        with self._lock:
            change, end = self._apply("base", plan, delay_s)
            last = self._segments[-1]
            end_q = last.kinematics(end).q
            sign = 1.0 if sum(a * b for a, b in zip(end_q, goal, strict=True)) >= 0 else -1.0
            self._segments.append(_BaseSegment(self.base, end, base_time_s, sign))
            self._starts.append(end)
            return change

    # ----------------------------------------------------------------------- plan building

    def _rotation_move(self, rotation: Vec3, delay_s: float) -> tuple[Move, float]:
        angle = math.sqrt(sum(c * c for c in rotation))
        if angle < 1e-12:
            return Move(), delay_s
        s = self.settings
        profile = SCurve(angle, math.radians(s.turn_rate_dps), s.turn_ramp_s)
        axis = (rotation[0] / angle, rotation[1] / angle, rotation[2] / angle)
        return Move(rotation=axis_turn(axis, profile, delay_s)), delay_s + profile.duration_s

    def _command(self, kind: str, plan: _Plan, delay_s: float) -> MotionChange:
        with self._lock:
            return self._apply(kind, plan, delay_s)[0]

    def _apply(self, kind: str, plan: _Plan, delay_s: float) -> tuple[MotionChange, float]:
        """Replace the plan from now on (lock held); returns the change and when it settles."""
        if not (math.isfinite(delay_s) and delay_s >= 0):
            raise ValueError(f"delay_s must be >= 0 s, got {delay_s!r}")
        t0 = self._now_s
        start = self._kinematics_at(t0)
        settle = Settle(
            start.w, self._angular_acceleration(t0), start.v, start.a, self.settings.settle_s
        )
        settled = compose(start, settle, Move(), self.settings.settle_s)
        move, duration, target = plan(start, settled)
        keep = bisect.bisect_left(self._starts, t0)  # segments starting later are superseded
        del self._segments[keep:], self._starts[keep:]
        self._segments.append(_ControlSegment(t0, start, settle, move))
        self._starts.append(t0)
        if len(self._segments) > _HISTORY:
            del self._segments[: -_HISTORY + 1], self._starts[: -_HISTORY + 1]
        self.changes += 1
        # At rest once both the settling and the commanded motion are over.
        settled_s = t0 + max(duration, self.settings.settle_s)
        return MotionChange(kind, t0, t0 + delay_s, settled_s, target), settled_s

    def _angular_acceleration(self, t0: float) -> Vec3:
        h = _DIFF_STEP_S
        ahead = self._kinematics_at(t0 + h).w
        if t0 >= h:
            behind, span = self._kinematics_at(t0 - h).w, 2.0 * h
        else:
            behind, span = self._kinematics_at(t0).w, h
        return (
            (ahead[0] - behind[0]) / span,
            (ahead[1] - behind[1]) / span,
            (ahead[2] - behind[2]) / span,
        )


def _truth(k: Kinematics, time_s: float) -> TruthState:
    an, ae, ad = k.a
    force = qm.rotate_inverse(k.q, (an, ae, ad - GRAVITY_MPS2))
    return TruthState(
        time_s=time_s,
        quaternion=np.array(k.q),
        angular_velocity_rads=np.array(k.w),
        specific_force_mps2=np.array(force),
        position_m=np.array(k.p),
        velocity_mps=np.array(k.v),
        acceleration_mps2=np.array(k.a),
    )


def _vec(v: object) -> Vec3:
    x, y, z = (float(c) for c in v)  # type: ignore[attr-defined]
    return x, y, z
