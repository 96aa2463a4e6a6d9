"""The simulated operator: a MAVLink client of the bridge that plays the person at the device.

Like a person watching a ground station, it listens where the bridge sends (``udpin`` on
``OperatorSettings.port``; the bridge needs an output ``udpout:127.0.0.1:PORT``), reads the
calibration traffic and moves the simulated device through a ``SimulatedPerson``:

- COMMAND_LONG MAV_CMD_ACCELCAL_VEHICLE_POS (42429) naming a position, or the STATUSTEXT prompt
  "Place vehicle ... and press any key.": turn the device there after a reaction time and put it
  down; ACCELCAL_VEHICLE_POS SUCCESS / FAILED ends the calibration;
- MAG_CAL_PROGRESS, or the compass prompt: tumble through all orientations until MAG_CAL_REPORT,
  the end of the calibration, or ``compass_quiet_s`` without progress;
- "Turn the vehicle N full turns about its X axis and put it back.": the turns, then hold;
- "Hold the vehicle still ...", or HEARTBEAT system_status turning CALIBRATING: keep still;
- a calibration that ends (STATUSTEXT "Calibration successful / FAILED / cancelled", the last
  position, MAG_CAL_REPORT, the heartbeat leaving CALIBRATING): keep still, and after
  ``resume_after_s`` of simulated time with no calibration, put the device back and let the base
  scenario carry on. A failure that asks for a level surface puts the device down level.

With ``confirm`` set it also presses the key once the device has been still for
``confirm_after_s``: "qgc" answers with COMMAND_ACK command 0 result 1 (QGroundControl),
"mavproxy" with COMMAND_ACK command = position, result 1 (MAVProxy's ``accelcal``),
"missionplanner" with COMMAND_LONG 42429 naming the position (Mission Planner); a gyro-scale
turn is confirmed with COMMAND_ACK command 0 result 1 in every style. A position the bridge
still asks for ``reconfirm_s`` after a confirmation is confirmed again. A compass result waiting
for acceptance (MAG_CAL_REPORT autosaved 0) is accepted with MAV_CMD_DO_ACCEPT_MAG_CAL.

Every message of the kinds above is dispatched (``recv_match(type=...)`` would throw the others
away); the bridge's telemetry is skipped by its header, unparsed. The operator looks every
``poll_s`` (a person's reactions take tenths of a second) rather than waking for each datagram,
so ``stop()`` also returns promptly. Times of the person's actions are the
motion's simulated time; only the ground-station HEARTBEAT (``heartbeat_s``) runs on the wall
clock, as it is what tells a bridge output of the udpin kind where to send.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from bridge.mavlink import mavutil
from bridge.mavlink.connection import EndpointError, read_pending
from bridge.records import AccelPosition
from bridge.sim.operator_prompts import Prompt, TextAssembler, parse_prompt
from bridge.sim.person import SimulatedPerson
from bridge.sim.poses import MotionChange

log = logging.getLogger(__name__)

CONFIRM_STYLES = ("qgc", "mavproxy", "missionplanner")
DIALECT = "ardupilotmega"
DEFAULT_OPERATOR_PORT = 14560
"""Where the operator listens by default (the bridge's default output is 14550, for a GCS)."""
_VEHICLE_POS = mavlink2.MAV_CMD_ACCELCAL_VEHICLE_POS
_WANTED = frozenset(
    {
        mavlink2.MAVLINK_MSG_ID_HEARTBEAT,
        mavlink2.MAVLINK_MSG_ID_STATUSTEXT,
        mavlink2.MAVLINK_MSG_ID_COMMAND_LONG,
        mavlink2.MAVLINK_MSG_ID_MAG_CAL_PROGRESS,
        mavlink2.MAVLINK_MSG_ID_MAG_CAL_REPORT,
    }
)
"""What ``_dispatch`` acts on; the bridge's telemetry is skipped unparsed."""
_DRAIN_MAX = 512
"""Datagrams read in one turn at most."""
_POSITION_END = (mavlink2.ACCELCAL_VEHICLE_POS_SUCCESS, mavlink2.ACCELCAL_VEHICLE_POS_FAILED)


@dataclass(frozen=True)
class OperatorSettings:
    """The simulated operator; times are simulated seconds unless marked wall-clock."""

    port: int = DEFAULT_OPERATOR_PORT
    """UDP port to listen on (0: any free port; see ``SimOperator.port``)."""
    host: str = "127.0.0.1"
    confirm: str | None = None
    """Press the key like a ground station: None (a person or client confirms), or one of
    ``CONFIRM_STYLES``."""
    confirm_after_s: float = 1.5
    """Still time before pressing the key."""
    reconfirm_s: float = 5.0
    """A position still asked for this long after a confirmation is confirmed again (longer
    than a position takes to measure, so a repeat during the measurement is not answered)."""
    resume_after_s: float = 10.0
    """Still time after a calibration before the device goes back to the base scenario."""
    compass_quiet_s: float = 3.0
    """A tumble stops when MAG_CAL_PROGRESS came and then stopped for this long."""
    source_system: int = 255
    source_component: int = mavlink2.MAV_COMP_ID_MISSIONPLANNER
    heartbeat_s: float = 1.0
    """Wall-clock interval of the ground-station HEARTBEAT; 0 sends none."""
    poll_s: float = 0.05
    """Wall-clock bound on one wait for traffic (how promptly time-driven steps and ``stop``
    happen)."""

    def __post_init__(self) -> None:
        if self.confirm is not None and self.confirm not in CONFIRM_STYLES:
            raise ValueError(
                f"confirm style {self.confirm!r} unknown; expected None or one of {CONFIRM_STYLES}"
            )
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port must be 0..65535, got {self.port}")
        for name in ("confirm_after_s", "reconfirm_s", "resume_after_s", "compass_quiet_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"OperatorSettings.{name} must be >= 0 s, got {value!r}")
        if not (self.poll_s > 0 and self.heartbeat_s >= 0):
            raise ValueError("poll_s must be > 0 s and heartbeat_s >= 0 s")


DEFAULT_OPERATOR = OperatorSettings()


@dataclass
class OperatorStats:
    """Counts since ``start()`` (``SimOperator.stats()`` hands out a copy)."""

    messages: int = 0
    bad_packets: int = 0
    texts: int = 0
    texts_understood: int = 0
    texts_ignored: int = 0
    bad_positions: int = 0
    """42429 commands with a position that is none of the six (nor SUCCESS / FAILED)."""
    broken_texts: int = 0
    confirmations: int = 0
    accepts: int = 0
    heartbeats_sent: int = 0


@dataclass(frozen=True)
class OperatorEvent:
    """One thing the operator did: ``what`` ("place", "turns", "tumble", "still", "put back",
    "confirm", "accept"), ``detail``, simulated time ``time_s``, and the motion change made."""

    time_s: float
    what: str
    detail: str = ""
    change: MotionChange | None = None


@dataclass
class _Task:
    """The request being carried out: ``key`` identifies it (("position", 2), ("turns", "X",
    1), ("tumble",), ("still",)); ``ready_s`` when the device rests in place."""

    key: tuple[Any, ...]
    ready_s: float
    confirmed_s: float | None = None
    reconfirm_due_s: float | None = None


class SimOperator:
    """``start()`` it, point a bridge output at ``port``, ``stop()`` it (or use ``with``)."""

    def __init__(
        self, person: SimulatedPerson, settings: OperatorSettings = DEFAULT_OPERATOR
    ) -> None:
        self.person = person
        self.settings = settings
        self._conn: Any = None
        self._port = 0
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._lock = threading.Condition()
        self._events: list[OperatorEvent] = []
        self._counters = OperatorStats()
        self._texts = TextAssembler()
        self._bridge: tuple[int, int] = (1, 1)
        self._calibrating = False
        self._status: dict[tuple[int, int], bool] = {}
        """CALIBRATING or not, per heartbeat source (the bridge may beat from two components)."""
        self._task: _Task | None = None
        self._tumbling = False
        self._last_progress_s: float | None = None
        """MAG_CAL_PROGRESS seen during this tumble (None: none yet)."""
        self._idle_since_s: float | None = None
        self._last_heartbeat_wall = -math.inf

    # ----------------------------------------------------------------------- control

    @property
    def port(self) -> int:
        """The UDP port listened on (the actual one when ``settings.port`` is 0)."""
        return self._port

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> None:
        """Open the UDP port (``bridge.mavlink.connection.EndpointError`` saying why when it
        cannot) and start reading."""
        if self._thread is not None:
            raise RuntimeError("the simulated operator is already running")
        s = self.settings
        try:
            if s.port:
                # pymavlink binds with SO_REUSEADDR, which would share a busy port silently.
                probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                try:
                    probe.bind((s.host, s.port))
                finally:
                    probe.close()
            # ArduPilot's dialect (a superset of common): MAG_CAL_PROGRESS and the ACCELCAL and
            # MAG_CAL commands are defined there.
            self._conn = mavutil.mavlink_connection(
                f"udpin:{s.host}:{s.port}",
                source_system=s.source_system,
                source_component=s.source_component,
                dialect=DIALECT,
            )
        except OSError as exc:
            raise EndpointError(
                f"the simulated operator cannot listen on udp {s.host}:{s.port}: "
                f"{exc.strerror or exc} (is another operator or ground station using it?)"
            ) from None
        self._port = int(self._conn.port.getsockname()[1])
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="sim-operator", daemon=True)
        self._thread.start()
        log.info("simulated operator listening on udp %s:%d", s.host, self._port)

    def stop(self) -> None:
        """Stop reading and close the port; idempotent."""
        thread, self._thread = self._thread, None
        if thread is not None:
            self._stop.set()
            thread.join(timeout=max(2.0, 4 * self.settings.poll_s))
            if thread.is_alive():
                log.error("simulated operator thread did not stop")
        conn, self._conn = self._conn, None
        if conn is not None:
            conn.close()

    def __enter__(self) -> SimOperator:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def stats(self) -> OperatorStats:
        with self._lock:
            return dataclasses.replace(self._counters)

    def events(self) -> list[OperatorEvent]:
        with self._lock:
            return list(self._events)

    def wait_for(self, predicate: Callable[[list[OperatorEvent]], bool], timeout_s: float) -> bool:
        """Wait (wall clock, at most ``timeout_s``) until ``predicate(events)`` holds."""
        deadline = time.monotonic() + timeout_s
        with self._lock:
            while not predicate(self._events):
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._lock.wait(left)
            return True

    # ----------------------------------------------------------------------- the thread

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                result = read_pending(self._conn, _DRAIN_MAX, _WANTED)
                with self._lock:
                    self._counters.bad_packets += result.bad_packets
                    for msg in result.messages:
                        self._dispatch(msg)
                    self._housekeeping()
                if len(result.messages) + result.bad_packets + result.skipped < _DRAIN_MAX:
                    # Drained: a person reacts in tenths of a second, so the next look can
                    # wait ``poll_s`` (the socket holds what comes meanwhile) instead of
                    # waking for each of the bridge's telemetry datagrams.
                    self._stop.wait(self.settings.poll_s)
        except Exception:
            log.exception("simulated operator failed")
            raise

    def _now(self) -> float:
        return self.person.motion.now_s

    def _record(self, what: str, detail: str = "", change: MotionChange | None = None) -> None:
        event = OperatorEvent(self._now(), what, detail, change)
        self._events.append(event)
        self._lock.notify_all()
        log.debug("simulated operator: %s %s", what, detail)

    def _dispatch(self, msg: Any) -> None:
        self._counters.messages += 1
        kind = msg.get_type()
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "HEARTBEAT":
            if msg.type != mavlink2.MAV_TYPE_GCS:
                self._bridge = source
                self._status[source] = msg.system_status == mavlink2.MAV_STATE_CALIBRATING
                self._heartbeat(any(self._status.values()))
        elif kind == "STATUSTEXT":
            for text in self._texts.add(source, msg.text, msg.id, msg.chunk_seq):
                self._text(text)
            self._counters.broken_texts = self._texts.broken
        elif kind == "COMMAND_LONG" and msg.command == _VEHICLE_POS:
            self._bridge = source
            self._position(int(msg.param1))
        elif kind == "MAG_CAL_PROGRESS":
            self._last_progress_s = self._now()
            if not self._tumbling:
                self._start_tumble("MAG_CAL_PROGRESS")
        elif kind == "MAG_CAL_REPORT":
            if self._tumbling or self._calibrating:
                self._finish("MAG_CAL_REPORT")
            if (
                self.settings.confirm is not None
                and msg.cal_status == mavlink2.MAG_CAL_SUCCESS
                and not msg.autosaved
            ):
                self._send_accept()

    def _heartbeat(self, calibrating: bool) -> None:
        was, self._calibrating = self._calibrating, calibrating
        if calibrating and not was and self._task is None and not self._tumbling:
            self._hold("the bridge is calibrating")
        elif was and not calibrating:
            self._finish("the bridge stopped calibrating")

    def _text(self, text: str) -> None:
        self._counters.texts += 1
        prompt = parse_prompt(text)
        if prompt is None:
            self._counters.texts_ignored += 1
            return
        self._counters.texts_understood += 1
        if prompt.kind == "position":
            assert prompt.position is not None
            self._position(int(prompt.position))
        elif prompt.kind == "turns":
            self._turns(prompt)
        elif prompt.kind == "tumble":
            if not self._tumbling:
                self._start_tumble(text)
        elif prompt.kind == "still":
            if prompt.level:
                self._place(AccelPosition.LEVEL, "still", text)
            elif self._task is None or self._task.key != ("still",):
                self._hold(text)
        else:
            self._finish(text, level=prompt.level)

    # ----------------------------------------------------------------------- requests

    def _position(self, value: int) -> None:
        if value in _POSITION_END:
            self._finish(f"ACCELCAL_VEHICLE_POS {value}")
            return
        try:
            position = AccelPosition(value)
        except ValueError:
            position = None
        if position is None or position in (AccelPosition.SUCCESS, AccelPosition.FAILED):
            self._counters.bad_positions += 1
            return
        key = ("position", int(position))
        task = self._task
        if task is not None and task.key == key:
            self._repeat(task)
            return
        self._place(position, "position", f"{position.name}")

    def _place(self, position: AccelPosition, kind: str, detail: str) -> None:
        self._stop_tumble()
        change = self.person.place(position)
        self._task = _Task(
            (kind, int(position)) if kind == "position" else ("still",), change.settled_s
        )
        self._idle_since_s = None
        self._record("place", detail, change)

    def _turns(self, prompt: Prompt) -> None:
        key = ("turns", prompt.axis, prompt.turns)
        task = self._task
        if task is not None and task.key == key:
            self._repeat(task)
            return
        self._stop_tumble()
        change = self.person.turn_about(prompt.axis, prompt.turns)
        self._task = _Task(key, change.settled_s)
        self._idle_since_s = None
        self._record("turns", f"{prompt.turns} about {prompt.axis}", change)

    def _repeat(self, task: _Task) -> None:
        """The bridge asks again for what was done: confirm again, once it has had time."""
        if task.confirmed_s is not None and task.reconfirm_due_s is None:
            task.reconfirm_due_s = task.confirmed_s + self.settings.reconfirm_s

    def _hold(self, why: str) -> None:
        self._stop_tumble()
        change = self.person.hold_still()
        self._task = _Task(("still",), change.settled_s)
        self._idle_since_s = None
        self._record("still", why, change)

    def _start_tumble(self, why: str) -> None:
        change = self.person.tumble()
        self._tumbling = True
        self._last_progress_s = self._now() if why == "MAG_CAL_PROGRESS" else None
        self._task = None
        self._idle_since_s = None
        self._record("tumble", why, change)

    def _stop_tumble(self) -> None:
        self._tumbling = False

    def _finish(self, why: str, level: bool = False) -> None:
        """A calibration ended: keep still (level if asked), then put back after a while. The
        end is told several ways at once (text, last position, heartbeat); the first one acts."""
        if level:
            self._place(AccelPosition.LEVEL, "still", why)
        elif self._tumbling or (self._task is not None and self._task.key[0] != "still"):
            self._hold(why)
        elif self._task is None:
            return  # ended already, or nothing was asked of the person
        self._task = None
        if self.person.holding:
            self._idle_since_s = self._now()

    # ----------------------------------------------------------------------- time-driven steps

    def _housekeeping(self) -> None:
        s = self.settings
        now = self._now()
        wall = time.monotonic()
        if s.heartbeat_s > 0 and wall - self._last_heartbeat_wall >= s.heartbeat_s:
            self._last_heartbeat_wall = wall
            self._conn.mav.heartbeat_send(
                mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0
            )
            self._counters.heartbeats_sent += 1
        task = self._task
        if task is not None and s.confirm is not None and task.key[0] in ("position", "turns"):
            first = task.confirmed_s is None and now >= task.ready_s + s.confirm_after_s
            again = task.reconfirm_due_s is not None and now >= task.reconfirm_due_s
            if first or again:
                self._send_confirm(task)
        quiet_since = self._last_progress_s
        if self._tumbling and quiet_since is not None and now - quiet_since > s.compass_quiet_s:
            self._finish("no compass progress")
        if (
            self._idle_since_s is not None
            and not self._calibrating
            and now >= self._idle_since_s + s.resume_after_s
        ):
            self._idle_since_s = None
            change = self.person.put_back()
            self._record("put back", "", change)

    def _send_confirm(self, task: _Task) -> None:
        system, component = self._bridge
        style = self.settings.confirm
        if task.key[0] == "position" and style == "missionplanner":
            self._conn.mav.command_long_send(
                system, component, _VEHICLE_POS, 0, float(task.key[1]), 0, 0, 0, 0, 0, 0
            )
        else:
            command = task.key[1] if task.key[0] == "position" and style == "mavproxy" else 0
            self._conn.mav.command_ack_send(command, 1, 0, 0, system, component)
        task.confirmed_s = self._now()
        task.reconfirm_due_s = None
        self._counters.confirmations += 1
        self._record("confirm", f"{style} {task.key}")

    def _send_accept(self) -> None:
        system, component = self._bridge
        self._conn.mav.command_long_send(
            system, component, mavlink2.MAV_CMD_DO_ACCEPT_MAG_CAL, 0, 0, 0, 0, 0, 0, 0, 0
        )
        self._counters.accepts += 1
        self._record("accept", "MAV_CMD_DO_ACCEPT_MAG_CAL")
