"""The calibration walkthroughs: the board orientation to check first, a menu of the
calibrations, and the walkthrough of the one that runs, with the bridge's log always visible.

A MAVLink client of the bridge like any ground station: it starts calibrations with
COMMAND_LONG (``tui.calibration_kinds``), confirms steps with COMMAND_ACK(command 0, result 1)
as QGroundControl does, and follows them with a ``CalibrationTracker`` fed from
``client.subscribe`` and the STATUSTEXT log. Keys: o orientation checked, g/a/l/m/t start,
n Next, s Accept, x Cancel (asks first), escape back.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar

from pymavlink.dialects.v20 import all as dialect
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, VerticalScroll
from textual.screen import Screen
from textual.widgets import Button, Footer, Header, Static

from tui.calibration_check import CHECK_PARAMS, CalibrationCheck, ParamValues, SensorCalibration
from tui.calibration_kinds import KINDS, POSITION_WORDS, SIX_POSITIONS, Kind, cancel_command
from tui.calibration_motion import MotionWatch, TurnCounter, reading
from tui.calibration_orientation import PARAM as ORIENTATION_PARAM
from tui.calibration_orientation import Orientation, describe
from tui.calibration_tracker import FINAL_ACK_COMMANDS, CalibrationTracker, Phase
from tui.client import MavlinkClient
from tui.mavlink_names import SEVERITY_INFO
from tui.screens.confirm import ConfirmScreen
from tui.widgets import calibration_view as view
from tui.widgets.board import BoardOrientation
from tui.widgets.coverage import CoverageMap
from tui.widgets.positions import StepsView
from tui.widgets.status_log import StatusLog

MESSAGES = (
    "COMMAND_ACK",
    "COMMAND_LONG",
    "MAG_CAL_PROGRESS",
    "MAG_CAL_REPORT",
    "HEARTBEAT",
    "PARAM_VALUE",
    "HIGHRES_IMU",
    "SCALED_IMU",
)
REFRESH_HZ = 10.0
PARAM_RETRY_S = 1.0
"""Unanswered PARAM_REQUEST_READs are sent again after this long."""
REREAD_AFTER_S = (1.0, 3.0)
"""After a success the parameters are read again this long after it (the new values)."""
CONFIRMS = dialect.MAV_RESULT_TEMPORARILY_REJECTED
"""COMMAND_ACK.result that confirms a step (ArduPilot's AP_AccelCal checks for exactly it)."""


class CalibrationScreen(Screen[None]):
    """See the module docstring."""

    AUTO_FOCUS = None
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("o", "orientation_ok", "Orientation OK"),
        *(
            Binding(info.key, f"start('{kind.value}')", info.title, show=False)
            for kind, info in KINDS.items()
        ),
        Binding("n", "next", "Next"),
        Binding("s", "accept", "Accept"),
        Binding("x", "cancel", "Cancel"),
        Binding("escape", "back", "Back"),
    ]

    DEFAULT_CSS = """
    CalibrationScreen #columns { height: 1fr; }
    CalibrationScreen #menu { width: 40; min-width: 30; }
    CalibrationScreen #walk { width: 1fr; padding: 0 1; }
    CalibrationScreen #choices { border: round $primary; height: auto; padding: 0 1; }
    CalibrationScreen #title { text-style: bold; }
    CalibrationScreen #buttons { height: auto; }
    CalibrationScreen #buttons Button { margin-right: 1; min-width: 10; }
    CalibrationScreen #log { height: 7; }
    """

    def __init__(self, client: MavlinkClient) -> None:
        super().__init__()
        self.client = client
        self.tracker = CalibrationTracker()
        self.motion = MotionWatch()
        self.turns = TurnCounter()
        self.check = CalibrationCheck()
        self.params = ParamValues((ORIENTATION_PARAM, *CHECK_PARAMS))
        self.orientation: Orientation | None = None
        self.orientation_error = ""
        self.orientation_checked = False
        self.extra = ""
        """A note on the last key press ("Next is not available yet ...")."""
        self._queue: Any = None
        self._requested_s = -1e9
        self._phase = Phase.IDLE
        self._requests = 0
        self._step: int | None = None
        self._ended_s: float | None = None
        self._fresh: set[str] = set()
        self._rereads: list[float] = []

    def compose(self) -> ComposeResult:
        yield Header(show_clock=False)
        with Horizontal(id="columns"):
            with VerticalScroll(id="menu"):
                yield BoardOrientation(id="board")
                yield Static(id="choices")
            with VerticalScroll(id="walk"):
                yield Static(id="title")
                yield Static(id="instruction")
                yield StepsView(id="steps")
                yield CoverageMap(id="coverage")
                yield Static(id="progress")
                yield Static(id="device")
                yield Static(id="notice")
                yield Static(id="result")
                with Horizontal(id="buttons"):
                    yield Button("Next (n)", id="next", variant="primary")
                    yield Button("Accept (s)", id="accept", variant="success")
                    yield Button("Cancel (x)", id="cancel", variant="error")
                yield Static(id="check")
        yield StatusLog(id="log")
        yield Footer()

    def on_mount(self) -> None:
        self.sub_title = "calibration"
        self.query_one("#choices", Static).border_title = "calibrations"
        self._queue = self.client.subscribe(MESSAGES)
        self.refresh_view()
        self.set_interval(1.0 / REFRESH_HZ, self.refresh_view)

    def on_unmount(self) -> None:
        if self._queue is not None:
            self.client.unsubscribe(self._queue)

    # -- reading --------------------------------------------------------------------------

    def _read(self, now: float) -> None:
        for msg in self._queue.drain():
            kind = msg.get_type()
            if kind == "PARAM_VALUE":
                self.params.feed(msg)
                name = str(msg.param_id).rstrip("\x00")
                self._fresh.add(name)
            elif kind in ("HIGHRES_IMU", "SCALED_IMU"):
                self._imu(msg)
            else:
                self.tracker.feed(msg, now)
        log = self.query_one(StatusLog)
        entries = self.client.log_since(log.next_index)
        for entry in entries:
            if entry.origin == "vehicle":
                self.tracker.statustext(entry.text, now)
        log.add(entries)

    def _imu(self, msg: Any) -> None:
        if msg.get_type() == "SCALED_IMU" and "HIGHRES_IMU" in self.client.snapshot().latest:
            return  # one source of readings: HIGHRES_IMU when the bridge sends it
        r = reading(msg)
        if r is None:
            return
        self.motion.add(r)
        self.turns.add(r)
        t = self.tracker
        collecting = t.phase in (Phase.RUNNING, Phase.MEASURING)
        if self.check.applied or collecting or t.phase is Phase.STARTING:
            self.check.add(r.accel_mps2, r.mag_ut, self.motion.still, self.motion.rotating)

    def _request_params(self, now: float) -> None:
        """AHRS_ORIENTATION and the calibration values, by name, until each has answered."""
        if now - self._requested_s < PARAM_RETRY_S or self.client.vehicle is None:
            return
        due = [n for n in self.params.names if n not in self._fresh]
        if not due:
            return
        self._requested_s = now
        system, component = self.client.vehicle
        for name in due:
            self.client.send_message(_param_request(system, component, name))

    # -- the state changes the screen reacts to ------------------------------------------

    def _follow(self, now: float) -> None:
        t = self.tracker
        if t.requests != self._requests:  # a new request: count turns / rests afresh
            self._requests = t.requests
            if t.kind is Kind.GYRO_SCALE and t.step is not None:
                self.turns.reset(t.step)
        if t.kind is Kind.ACCEL and (t.step != self._step or t.phase is Phase.SUCCESS):
            if self._phase is Phase.MEASURING or t.phase is Phase.SUCCESS:
                self.check.close_rest()
            self._step = t.step
        if t.phase is not self._phase:
            if t.phase is Phase.SUCCESS:
                self._ended_s = now
                self._rereads = [now + d for d in REREAD_AFTER_S]
                self.check.applied = True
            self._phase = t.phase
        if self._rereads and now >= self._rereads[0]:
            self._rereads.pop(0)
            self._fresh -= set(CHECK_PARAMS)
            self._requested_s = -1e9
        read_back = not self._rereads and not set(CHECK_PARAMS) - self._fresh
        if self.check.applied and read_back and self.check.new is None:
            self.check.new = SensorCalibration.from_params(self.params.values)
        if self.orientation is None and ORIENTATION_PARAM in self.params.values:
            number = int(self.params.values[ORIENTATION_PARAM])
            self.orientation = describe(number)
            if self.orientation is None:
                self.orientation_error = f"AHRS_ORIENTATION {number} is no known rotation"

    def refresh_view(self) -> None:
        now = self.client.now()
        self._read(now)
        self._request_params(now)
        self._follow(now)
        self._show(now)

    def _show(self, now: float) -> None:
        t = self.tracker
        self.query_one(BoardOrientation).show(
            self.orientation, self.orientation_checked, self.orientation_error
        )
        self.query_one("#choices", Static).update(view.menu(t, self.orientation_checked))
        # While a walkthrough shows, it gets the width (the orientation was checked already).
        self.query_one(BoardOrientation).display = t.kind is None
        self.query_one("#menu").styles.width = 40 if t.kind is None else 26
        kind = t.kind
        title = "Choose a calibration (keys on the left)" if kind is None else KINDS[kind].title
        self.query_one("#title", Static).update(title)
        self.query_one("#instruction", Static).update(self._instruction())
        steps = self.query_one(StepsView)
        steps.display = kind in (Kind.ACCEL, Kind.GYRO_SCALE)
        if kind is Kind.ACCEL:
            steps.show_positions(t.steps())
        elif kind is Kind.GYRO_SCALE:
            live = self.turns.turns if t.phase in (Phase.WAITING, Phase.MEASURING) else None
            steps.show_axes(t.steps(), t.turns, live)
        coverage = self.query_one(CoverageMap)
        coverage.display = kind is Kind.COMPASS
        if kind is Kind.COMPASS:
            coverage.show(t.compass.mask, t.compass.attempt, t.compass.status)
        self.query_one("#progress", Static).update(view.progress(t, now) if kind else "")
        self.query_one("#device", Static).update(view.device_state(t, self.motion))
        self.query_one("#notice", Static).update(view.notice(t, now, self.extra))
        self.query_one("#result", Static).update(
            view.result(t, self.params.values, self._residual())
        )
        self.query_one("#buttons").display = kind is not None
        self.query_one("#next", Button).display = kind is not None and KINDS[kind].stepped
        self.query_one("#accept", Button).display = kind is Kind.COMPASS
        self.query_one("#next", Button).disabled = not t.can_next
        self.query_one("#accept", Button).disabled = not t.can_accept
        self.query_one("#cancel", Button).disabled = not t.busy
        lines = []
        if kind in (Kind.ACCEL, Kind.GYRO, Kind.LEVEL):
            lines.append(self.check.accel_line())
        if kind is Kind.COMPASS:
            lines.append(self.check.mag_line())
        check = self.query_one("#check", Static)
        check.display = bool(lines)
        if lines:
            check.update(view.check_table(lines))

    def _instruction(self) -> str:
        """The one instruction line (what to do now), then the bridge's own words."""
        t = self.tracker
        if t.kind is None:
            return ""
        advice = KINDS[t.kind].advice
        if t.kind is Kind.ACCEL and t.phase is Phase.WAITING and t.step is not None:
            advice = f"Place the device {POSITION_WORDS[SIX_POSITIONS[t.step]]}, hold it "
            advice += "still, then press Next (n)."
        if t.instruction and t.instruction != advice:
            return f"{advice}\nbridge: {t.instruction}"
        return advice

    def _residual(self) -> str | None:
        if self.tracker.kind is not Kind.ACCEL or self.check.new is None:
            return None
        residual = self.check.residual_mps2()
        return None if residual is None else f"{residual:.3f} m/s²"

    # -- actions ----------------------------------------------------------------------------

    def action_orientation_ok(self) -> None:
        if self.orientation is None:
            self.extra = "The board orientation has not been read yet."
            return
        self.orientation_checked = True
        self.extra = ""
        self.refresh_view()

    def action_start(self, value: str) -> None:
        kind = Kind(value)
        t = self.tracker
        if not self.orientation_checked:
            self.extra = "Check the board orientation first, then press o."
        elif t.busy:
            self.extra = "Another calibration is running: it must end, or be cancelled (x)."
        else:
            self.extra = ""
            t.forget()
            command, params = t.start(kind, self.client.now())
            self._reset_check()
            if kind in FINAL_ACK_COMMANDS:
                # ACKed IN_PROGRESS, then with the result once done: the tracker follows it
                # (and says so when the bridge does not answer), so no retries here.
                self.client.send_message(_command_long(self.client, command, params))
                self.client.note(SEVERITY_INFO, f"{KINDS[kind].title} calibration started")
            else:
                self.client.send_command(f"{KINDS[kind].title} calibration", command, params)
        self.refresh_view()

    def _reset_check(self) -> None:
        self.check = CalibrationCheck()
        self.check.old = SensorCalibration.from_params(self.params.values)
        self._step, self._requests, self._rereads = None, 0, []

    def action_next(self) -> None:
        t = self.tracker
        vehicle = self.client.vehicle
        if vehicle is None or not t.next(self.client.now()):
            self.extra = "Next is not available: the bridge has not asked for a step."
            self.refresh_view()
            return
        self.extra = ""
        system, component = vehicle
        self.client.send_message(
            lambda mav: mav.command_ack_send(0, CONFIRMS, 0, 0, system, component)
        )
        self.client.note(SEVERITY_INFO, "Next: step confirmed")
        self.refresh_view()

    def action_accept(self) -> None:
        t = self.tracker
        if not t.can_accept:
            self.extra = "There is no compass result waiting to be accepted."
        else:
            self.extra = ""
            t.accept_sent(self.client.now())
            self.client.send_command(
                "accept compass calibration", dialect.MAV_CMD_DO_ACCEPT_MAG_CAL
            )
        self.refresh_view()

    def action_cancel(self) -> None:
        t = self.tracker
        if not t.busy:
            self.extra = "No calibration is running."
            self.refresh_view()
            return
        label = KINDS[t.kind].title.lower() if t.kind and t.ours_running else "running"
        question = f"Cancel the {label} calibration? The calibration in force stays."

        def answer(yes: bool | None) -> None:
            if not yes:
                return
            command, params = cancel_command(t.kind if t.ours_running else None)
            t.cancel_sent(self.client.now())
            self.client.send_command("cancel calibration", command, params)
            self.refresh_view()

        self.app.push_screen(ConfirmScreen(question, "Cancel it"), answer)

    def action_back(self) -> None:
        t = self.tracker
        if t.ours_running:
            self.extra = "A calibration is running: cancel it (x) or let it finish first."
            self.refresh_view()
        elif t.kind is not None:
            t.forget()
            self.extra = ""
            self.refresh_view()
        else:
            self.app.pop_screen()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        actions = {"next": self.action_next, "accept": self.action_accept}
        if event.button.id == "cancel":
            self.action_cancel()
        elif event.button.id in actions:
            actions[event.button.id]()


def _param_request(system: int, component: int, name: str) -> Callable[[Any], None]:
    """PARAM_REQUEST_READ of ``name`` (index -1: by name)."""

    def write(mav: Any) -> None:
        mav.param_request_read_send(system, component, name.encode("ascii"), -1)

    return write


def _command_long(
    client: MavlinkClient, command: int, params: tuple[float, ...]
) -> Callable[[Any], None]:
    """COMMAND_LONG to the bridge, untracked."""
    system, component = client.vehicle or (1, 1)

    def write(mav: Any) -> None:
        mav.command_long_send(system, component, command, 0, *params)

    return write
