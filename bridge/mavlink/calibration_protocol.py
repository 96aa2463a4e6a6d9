"""The calibration protocol, spoken as ArduPilot speaks it to QGroundControl, MAVProxy and
Mission Planner. It keeps protocol state only (who started what on which connection, the ACK
still owed, the confirmations, the 1 s and 10 Hz timers on the endpoint clock); every decision
about samples is the calibration session's, which the pipeline drives with the requests this
returns and reports back with ``update``.

Starting (COMMAND_ACK results as ArduPilot gives them):

- MAV_CMD_PREFLIGHT_CALIBRATION (241): param1 = 1 gyro; param5 = 1 six-position accelerometer,
  2 level, 4 simple accelerometer; param2 = 1 compass (PX4's ground stations' way; ArduPilot's
  use 42424). ArduPilot runs gyro, level and simple accelerometer inside the command and ACKs
  when they are done: here they get IN_PROGRESS at once (so a client that resends unanswered
  commands waits) and ACCEPTED or FAILED when the session finishes. The six-position
  calibration is ACKed ACCEPTED at once and then prompts. Baro, radio, ESC and the other
  values are UNSUPPORTED. All seven parameters 0 cancels the running calibration: that is what
  QGroundControl's cancel button sends (``Vehicle::stopCalibration``); ArduPilot answers it
  UNSUPPORTED and lets the accelerometer calibration run on, the bridge cancels.
- MAV_CMD_DO_START_MAG_CAL (42424): param1 compass mask (0 all; the bridge has compass 0),
  param2 retry (not used: a failed fit is reported), param3 autosave, param4 delay in s (the
  start waits that long on the endpoint clock), param5 autoreboot (not needed: results apply
  live). MAV_CMD_DO_ACCEPT_MAG_CAL (42425) applies a result that waits for acceptance;
  ACCEPTED also when nothing waits and nothing failed, FAILED while one runs or after a failed
  fit, as ArduPilot's ``Compass::_accept_calibration``. MAV_CMD_DO_CANCEL_MAG_CAL (42426)
  cancels a compass calibration and is ACCEPTED when none runs (QGroundControl probes with it).
  A mask outside 0..255 is FAILED.
- MAV_CMD_USER_1 (31010), the bridge's own, for what ArduPilot does not have: param1 = 1 the
  2015 report's min/max compass calibration (param2 autosave, as 42424's param3); param1 = 2
  gyro scale factors (param2 full turns about each axis, 1..10, 0 means 1); param1 = 3
  confirm the current step ("press any key", for clients that cannot send the COMMAND_ACK
  below; TEMPORARILY_REJECTED while the session collects); param1 = 4 go back to the
  calibration set in force before the current one (``RollbackCalibration``; refused while a
  calibration runs). Other values, or turns out of range, are DENIED.
- Any start while a calibration runs (also a delayed compass start, or a result waiting for
  acceptance) is TEMPORARILY_REJECTED, with a STATUSTEXT naming the running one. The same
  command from the same sender again is a retry and gets the first answer again.

Confirming a step ("Place vehicle on its LEFT side and press any key."):

- COMMAND_ACK with result 1 (TEMPORARILY_REJECTED) and command 0..6, from the one who started
  the calibration: QGroundControl sends command 0, MAVProxy the count 1..6 of its confirmations
  (``AP_AccelCal::handle_command_ack`` lists both; the command is not a position and is not
  checked against one).
- COMMAND_LONG MAV_CMD_ACCELCAL_VEHICLE_POS with param1 = the position asked for (Mission
  Planner's way), ACKed ACCEPTED; another position is FAILED with a STATUSTEXT, as
  ``AP_AccelCal::gcs_vehicle_position`` refuses it.
- One confirmation per prompt: the rest are ignored until the session prompts again (a
  repeat of the position just confirmed is ACKed ACCEPTED, since it is a retry).

While a six-position calibration waits, the position asked for goes to the starter every
second as COMMAND_LONG MAV_CMD_ACCELCAL_VEHICLE_POS; it ends with SUCCESS or FAILED (also
after a cancel, so a ground station waiting on positions stops) and "Calibration successful" /
"Calibration FAILED". A compass calibration sends MAG_CAL_PROGRESS (a registry row, 10 Hz) and
MAG_CAL_REPORT when it ends and again once its result is applied. Final messages are repeated
every second ``RESULT_REPEATS`` times (ArduPilot repeats them until the next calibration).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from bridge.mavlink import calibration_messages as cm
from bridge.mavlink.calibration_run import (
    ACCEPT_MAG,
    ACK_CONFIRMS,
    CANCEL_MAG,
    COMPASS_KINDS,
    DEFERRED_ACK,
    MAX_ACK_POSITION,
    MAX_TURNS,
    POSITION_INTERVAL_S,
    PREFLIGHT,
    START_MAG,
    START_TIMEOUT_S,
    USER_COMPASS_MINMAX,
    USER_CONFIRM,
    USER_GYRO_SCALE,
    USER_ROLLBACK,
    VEHICLE_POS,
    CalibrationOutcome,
    K,
    M,
    Repeat,
    Run,
    compass_mask,
    severity,
)
from bridge.mavlink.commands import Command, whole_number
from bridge.mavlink.links import Outbox
from bridge.mavlink.requests import (
    AcceptCalibration,
    CancelCalibration,
    EndpointRequest,
    RollbackCalibration,
    StartCalibration,
    StepCalibration,
)
from bridge.mavlink.status_messages import command_ack
from bridge.records import AccelPosition, CalibrationKind, CalibrationProgress, CalibrationState


class CalibrationProtocol:
    """See the module docstring. ``outbox`` sends; the ids are the bridge's own."""

    def __init__(self, outbox: Outbox, system_id: int, component_id: int):
        self.outbox = outbox
        self.system_id = system_id
        self.component_id = component_id
        self._run: Run | None = None
        """The calibration that runs (or waits to start, or waits for acceptance)."""
        self._repeats: dict[str, Repeat] = {}
        """Final messages still being repeated, by "accel" / "compass"."""
        self._report: Any | None = None
        """The latest MAG_CAL_REPORT, for REQUEST_MESSAGE."""
        self._compass_result: CalibrationState | None = None
        self._last_final: CalibrationProgress | None = None

    # -- what the message builders read -----------------------------------------------------

    @property
    def calibrating(self) -> bool:
        return self._run is not None

    @property
    def running(self) -> CalibrationKind | None:
        return None if self._run is None else self._run.kind

    @property
    def compass_running(self) -> bool:
        """A compass calibration asked for or collecting; not once its result waits for
        acceptance (the report says it then)."""
        run = self._run
        if run is None or run.kind not in COMPASS_KINDS:
            return False
        return run.progress is None or not run.progress.finished

    def mag_cal_progress(self, mag_ut: np.ndarray | None) -> Any | None:
        run = self._run
        if run is None or not self.compass_running:
            return None
        return cm.mag_cal_progress(run.progress, mag_ut)

    def mag_cal_report(self) -> Any | None:
        return self._report

    # -- commands ---------------------------------------------------------------------------

    def handle_command(self, link: Any, cmd: Command, now_s: float) -> CalibrationOutcome:
        """Answer a command in ``COMMANDS`` (already checked to be addressed to us)."""
        if cmd.command == PREFLIGHT:
            return self._preflight(link, cmd, now_s)
        if cmd.command == START_MAG:
            return self._start_mag(link, cmd, now_s)
        if cmd.command == ACCEPT_MAG:
            return self._accept_mag(link, cmd)
        if cmd.command == CANCEL_MAG:
            if compass_mask(cmd.params[0]) is None:
                return CalibrationOutcome(M.MAV_RESULT_FAILED)
            return self._cancel(link, cmd, COMPASS_KINDS)
        if cmd.command == VEHICLE_POS:
            return self._vehicle_pos(link, cmd)
        return self._user(link, cmd, now_s)

    def _preflight(self, link: Any, cmd: Command, now_s: float) -> CalibrationOutcome:
        p = cmd.params
        if all(v == 0 for v in p):
            return self._cancel(link, cmd, None)
        if p[0] == 1:
            return self._start(link, cmd, K.GYRO, now_s)
        if p[2] == 1:
            return CalibrationOutcome(M.MAV_RESULT_UNSUPPORTED)  # no barometer
        accel = {1: K.ACCEL, 2: K.LEVEL, 4: K.SIMPLE_ACCEL}.get(whole_number(p[4]) or 0)
        if accel is not None:
            return self._start(link, cmd, accel, now_s)
        if p[1] == 1:
            return self._start(link, cmd, K.COMPASS, now_s)
        return CalibrationOutcome(M.MAV_RESULT_UNSUPPORTED)

    def _start_mag(self, link: Any, cmd: Command, now_s: float) -> CalibrationOutcome:
        mask = compass_mask(cmd.params[0])
        if mask is None:
            return CalibrationOutcome(M.MAV_RESULT_FAILED)
        if mask != 0 and not mask & cm.CAL_MASK:
            text = f"Compass mask {mask} names no compass: the bridge has compass 0 only"
            return CalibrationOutcome(M.MAV_RESULT_FAILED, texts=((M.MAV_SEVERITY_WARNING, text),))
        delay_s = cmd.params[3]
        if not (math.isfinite(delay_s) and delay_s >= 0):
            return CalibrationOutcome(M.MAV_RESULT_FAILED)
        return self._start(
            link, cmd, K.COMPASS, now_s, autosave=cmd.params[2] != 0, delay_s=delay_s
        )

    def _user(self, link: Any, cmd: Command, now_s: float) -> CalibrationOutcome:
        which = whole_number(cmd.params[0])
        if which == USER_COMPASS_MINMAX:
            return self._start(link, cmd, K.COMPASS_MINMAX, now_s, autosave=cmd.params[1] != 0)
        if which == USER_GYRO_SCALE:
            turns = whole_number(cmd.params[1])
            if turns == 0:
                turns = 1
            if turns is None or not 1 <= turns <= MAX_TURNS:
                return CalibrationOutcome(M.MAV_RESULT_DENIED)
            return self._start(link, cmd, K.GYRO_SCALE, now_s, turns=turns)
        if which == USER_ROLLBACK:
            if self._run is not None:
                text = "Rollback refused: a calibration is running"
                return CalibrationOutcome(
                    M.MAV_RESULT_TEMPORARILY_REJECTED, texts=((M.MAV_SEVERITY_WARNING, text),)
                )
            request = RollbackCalibration(cmd.source_system, cmd.source_component, link.url)
            return CalibrationOutcome(M.MAV_RESULT_ACCEPTED, (request,))
        if which == USER_CONFIRM:
            run = self._run
            if run is None:
                return CalibrationOutcome(M.MAV_RESULT_FAILED)
            if run.confirmed:
                return CalibrationOutcome(M.MAV_RESULT_ACCEPTED)  # a repeat: ignored
            if not run.awaiting:  # it collects: the next prompt will want one
                return CalibrationOutcome(M.MAV_RESULT_TEMPORARILY_REJECTED)
            return CalibrationOutcome(M.MAV_RESULT_ACCEPTED, self._confirm(run, link, cmd, None))
        return CalibrationOutcome(M.MAV_RESULT_DENIED)

    def _start(
        self,
        link: Any,
        cmd: Command,
        kind: CalibrationKind,
        now_s: float,
        *,
        autosave: bool = True,
        turns: int = 1,
        delay_s: float = 0.0,
    ) -> CalibrationOutcome:
        sender = (cmd.source_system, cmd.source_component)
        run = self._run
        if run is not None:
            if (run.requester, run.command, run.params) == (sender, cmd.command, cmd.params):
                return CalibrationOutcome(run.start_result)  # a retry of the starting command
            text = (
                f"{cm.LABELS[kind].capitalize()} calibration refused: "
                f"the {cm.LABELS[run.kind]} calibration is running"
            )
            return CalibrationOutcome(
                M.MAV_RESULT_TEMPORARILY_REJECTED, texts=((M.MAV_SEVERITY_WARNING, text),)
            )
        deferred = kind in DEFERRED_ACK
        result = M.MAV_RESULT_IN_PROGRESS if deferred else M.MAV_RESULT_ACCEPTED
        request = StartCalibration(sender[0], sender[1], link.url, kind, autosave, turns)
        run = Run(kind, link, sender, cmd.command, cmd.params, deferred, result, now_s)
        self._run = run
        self._repeats.clear()
        if kind in COMPASS_KINDS:
            self._report, self._compass_result = None, None
        if delay_s > 0:
            run.start_due_s, run.start_request = now_s + delay_s, request
            return CalibrationOutcome(result)
        return CalibrationOutcome(result, (request,))

    def _cancel(
        self, link: Any, cmd: Command, kinds: frozenset[CalibrationKind] | None
    ) -> CalibrationOutcome:
        run = self._run
        if run is None or (kinds is not None and run.kind not in kinds):
            if kinds is not None:  # ArduPilot's cancel clears the compass calibrators
                self._report, self._compass_result = None, None
                self._repeats.pop("compass", None)
            return CalibrationOutcome(M.MAV_RESULT_ACCEPTED)
        if run.start_due_s is not None:  # a delayed start that has not gone out yet
            self._run = None
            text = (M.MAV_SEVERITY_INFO, "Calibration cancelled")
            return CalibrationOutcome(M.MAV_RESULT_ACCEPTED, texts=(text,))
        if run.cancel_sent:
            return CalibrationOutcome(M.MAV_RESULT_ACCEPTED)
        run.cancel_sent = True
        request = CancelCalibration(cmd.source_system, cmd.source_component, link.url)
        return CalibrationOutcome(M.MAV_RESULT_ACCEPTED, (request,))

    def _accept_mag(self, link: Any, cmd: Command) -> CalibrationOutcome:
        if compass_mask(cmd.params[0]) is None:
            return CalibrationOutcome(M.MAV_RESULT_FAILED)
        run = self._run
        if run is not None and run.kind in COMPASS_KINDS:
            progress = run.progress
            waiting = progress is not None and progress.awaiting_accept
            if waiting and progress is not None and progress.state is CalibrationState.SUCCESS:
                if run.accept_sent:
                    return CalibrationOutcome(M.MAV_RESULT_ACCEPTED)
                run.accept_sent = True
                request = AcceptCalibration(cmd.source_system, cmd.source_component, link.url)
                return CalibrationOutcome(M.MAV_RESULT_ACCEPTED, (request,))
            text = "Nothing to accept yet: the compass calibration is still running"
            return CalibrationOutcome(M.MAV_RESULT_FAILED, texts=((M.MAV_SEVERITY_WARNING, text),))
        if self._compass_result is CalibrationState.FAILED:
            return CalibrationOutcome(M.MAV_RESULT_FAILED)
        return CalibrationOutcome(M.MAV_RESULT_ACCEPTED)

    def _vehicle_pos(self, link: Any, cmd: Command) -> CalibrationOutcome:
        position = whole_number(cmd.params[0])
        run = self._run
        if run is None or position is None:
            return CalibrationOutcome(M.MAV_RESULT_FAILED)
        if run.confirmed and position == run.confirmed_position:
            return CalibrationOutcome(M.MAV_RESULT_ACCEPTED)  # a retry: already confirmed
        if not run.awaiting or run.confirmed:
            return CalibrationOutcome(M.MAV_RESULT_FAILED)
        asked = run.progress.position if run.progress is not None else None
        if asked is None:
            return CalibrationOutcome(M.MAV_RESULT_ACCEPTED, self._confirm(run, link, cmd, None))
        if position != int(asked):
            text = (
                f"Vehicle position {cm.position_name(position)} is not the one asked for "
                f"({cm.position_name(int(asked))})"
            )
            return CalibrationOutcome(M.MAV_RESULT_FAILED, texts=((M.MAV_SEVERITY_WARNING, text),))
        requests = self._confirm(run, link, cmd, AccelPosition(position))
        return CalibrationOutcome(M.MAV_RESULT_ACCEPTED, requests)

    def handle_ack(self, link: Any, msg: Any) -> list[EndpointRequest]:
        """A COMMAND_ACK from a ground station: the QGroundControl / MAVProxy confirmation."""
        run = self._run
        if run is None or not run.awaiting or run.confirmed:
            return []
        if not (0 <= int(msg.command) <= MAX_ACK_POSITION and int(msg.result) == ACK_CONFIRMS):
            return []
        if getattr(msg, "target_system", 0) not in (0, self.system_id) or getattr(
            msg, "target_component", 0
        ) not in (0, self.component_id):
            return []
        sender = (msg.get_srcSystem(), msg.get_srcComponent())
        if run.requester is not None and sender != run.requester:
            return []
        return self._step(run, link, sender, None)

    def _confirm(
        self, run: Run, link: Any, cmd: Command, position: AccelPosition | None
    ) -> tuple[EndpointRequest, ...]:
        return tuple(self._step(run, link, (cmd.source_system, cmd.source_component), position))

    def _step(
        self, run: Run, link: Any, sender: tuple[int, int], position: AccelPosition | None
    ) -> list[EndpointRequest]:
        run.confirmed = True
        run.confirmed_position = None if position is None else int(position)
        run.position_due_s = None
        return [StepCalibration(sender[0], sender[1], link.url, position)]

    # -- the pipeline's reports and the timers ----------------------------------------------

    def update(self, progress: CalibrationProgress, now_s: float) -> None:
        """Render a session's progress: STATUSTEXT, positions, reports, the final ACK."""
        run = self._run
        if run is None and progress is self._last_final:
            return  # the same final report again
        if run is None or run.kind is not progress.kind:
            if run is not None:
                self._give_up(run, now_s, f"the {cm.LABELS[progress.kind]} calibration took over")
            run = self._run = Run(progress.kind, None, None, started_s=now_s)
            self._repeats.clear()
        previous = run.progress
        run.answered = True
        run.progress = progress
        waiting = progress.state is CalibrationState.WAITING
        rearm = waiting and (
            previous is None
            or previous.state is not CalibrationState.WAITING
            or run.confirmed
            or previous.position != progress.position
        )
        if progress.message and (previous is None or progress.message != previous.message or rearm):
            self.outbox.text(severity(progress), progress.message)
        run.awaiting = waiting
        if rearm:
            run.confirmed, run.confirmed_position = False, None
            if progress.kind is K.ACCEL and progress.position is not None:
                self._send_position(run, now_s)
        elif not waiting:
            run.confirmed, run.confirmed_position, run.position_due_s = False, None, None
        if progress.state is CalibrationState.SUCCESS and progress.awaiting_accept:
            if run.kind in COMPASS_KINDS and (previous is None or not previous.awaiting_accept):
                self._publish_report(progress, now_s)
            return
        if progress.finished:
            self._finish(run, progress, now_s)

    def tick(self, now_s: float) -> None:
        """The timers: the 1 s position request, the result repeats, the start timeout."""
        run = self._run
        if run is not None:
            due = run.position_due_s
            if due is not None and now_s >= due and run.awaiting and not run.confirmed:
                self._send_position(run, now_s)
            if (
                not run.answered
                and run.start_due_s is None
                and now_s - run.started_s >= START_TIMEOUT_S
            ):
                self._give_up(run, now_s, "the bridge did not answer")
        for key, repeat in list(self._repeats.items()):
            if now_s >= repeat.due_s:
                self.outbox.send(repeat.link, repeat.msg)
                repeat.left -= 1
                repeat.due_s = now_s + POSITION_INTERVAL_S
                if repeat.left <= 0:
                    del self._repeats[key]

    def due_requests(self, now_s: float) -> list[EndpointRequest]:
        """A delayed compass start whose time has come."""
        run = self._run
        if run is None or run.start_due_s is None or now_s < run.start_due_s:
            return []
        request = run.start_request
        run.start_due_s, run.start_request, run.started_s = None, None, now_s
        return [] if request is None else [request]

    def _send_position(self, run: Run, now_s: float) -> None:
        progress = run.progress
        if progress is None or progress.position is None:
            return
        system, component = run.target()
        self.outbox.send(
            run.link, cm.accelcal_vehicle_pos(int(progress.position), system, component)
        )
        run.position_due_s = now_s + POSITION_INTERVAL_S

    def _publish_report(self, progress: CalibrationProgress, now_s: float) -> None:
        self._report = cm.mag_cal_report(progress)
        self.outbox.send(None, self._report)
        self._repeats["compass"] = Repeat(self._report, None, now_s + POSITION_INTERVAL_S)

    def _finish(self, run: Run, progress: CalibrationProgress, now_s: float) -> None:
        self._run, self._last_final = None, progress
        success = progress.state is CalibrationState.SUCCESS
        self._final_ack(run, M.MAV_RESULT_ACCEPTED if success else M.MAV_RESULT_FAILED)
        if run.kind is K.ACCEL:
            words = {
                CalibrationState.SUCCESS: "Calibration successful",
                CalibrationState.FAILED: "Calibration FAILED",
            }.get(progress.state)
            if words is not None and words not in progress.message:
                self.outbox.text(M.MAV_SEVERITY_CRITICAL, words)
            self._final_position(run, success, now_s)
        if run.kind in COMPASS_KINDS:
            if progress.state is CalibrationState.CANCELLED:
                self._report, self._compass_result = None, None
            else:
                self._compass_result = progress.state
                self._publish_report(progress, now_s)

    def _final_ack(self, run: Run, result: int) -> None:
        if run.ack_deferred and run.command is not None and run.requester is not None:
            self.outbox.send(run.link, command_ack(run.command, result, *run.requester))

    def _final_position(self, run: Run, success: bool, now_s: float) -> None:
        final = AccelPosition.SUCCESS if success else AccelPosition.FAILED
        msg = cm.accelcal_vehicle_pos(int(final), *run.target())
        self.outbox.send(run.link, msg)
        self._repeats["accel"] = Repeat(msg, run.link, now_s + POSITION_INTERVAL_S)

    def _give_up(self, run: Run, now_s: float, why: str) -> None:
        """End ``run`` without a result from the session (FAILED for the ground station)."""
        self._run = None
        self.outbox.text(
            M.MAV_SEVERITY_WARNING, f"{cm.LABELS[run.kind].capitalize()} calibration ended: {why}"
        )
        self._final_ack(run, M.MAV_RESULT_FAILED)
        if run.kind is K.ACCEL:
            self._final_position(run, False, now_s)
