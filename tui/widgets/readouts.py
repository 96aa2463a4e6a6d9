"""Bordered text readouts of the link, sensor health, IMU and position, from a LinkSnapshot.

The ``*_lines`` functions are pure (snapshot in, lines out) so screens can reuse the wording;
the widgets only put the lines on screen. Units at the UI: degrees, deg/s, m/s^2, uT, degC.
"""

from __future__ import annotations

from collections.abc import Sequence

from textual.content import Content
from textual.widgets import Static

from tui.link_counters import LinkCounters
from tui.mavlink_names import mav_state_name
from tui.telemetry import LinkSnapshot
from tui.widgets.format import (
    STALE_MARK,
    STYLE_BAD,
    STYLE_DIM,
    STYLE_GOOD,
    STYLE_LABEL,
    STYLE_STALE,
    STYLE_WARNING,
    Line,
    Part,
    assemble,
    deg,
    line_key,
    norm3,
    num,
)
from tui.widgets.format import stale as stale_lines

LINK_WAITING, LINK_CONNECTED, LINK_LOST = "waiting", "connected", "lost"
"""``LinkSnapshot.link_state`` values."""
MISSING_STATE = "unknown (no HEARTBEAT)"
WAITING_TEXT = "waiting for heartbeat"
NO_HEARTBEAT_TEXT = "no bridge heartbeat yet -- is `imu-bridge run` sending to this address?"
STALE_AFTER_S = 2.0
"""A readout's message older than this is marked stale (the slowest stream is 1 Hz)."""

SENSOR_3D_GYRO = 0x1
SENSOR_3D_ACCEL = 0x2
SENSOR_3D_MAG = 0x4
SENSOR_AHRS = 0x200000
HEALTH_SENSORS: tuple[tuple[str, int], ...] = (
    ("gyro", SENSOR_3D_GYRO),
    ("accel", SENSOR_3D_ACCEL),
    ("mag", SENSOR_3D_MAG),
    ("AHRS", SENSOR_AHRS),
)
"""SYS_STATUS onboard_control_sensors_* bits the bridge reports (label, bit)."""

HIGHRES_MAG = 64 | 128 | 256
HIGHRES_TEMPERATURE = 4096
GAUSS_TO_UT = 100.0


class Readout(Static):
    """A bordered block of text lines with a title and a subtitle (the feeding message's rate
    or age). ``show_lines`` redraws only when the text changed, and lays the screen out again
    only when the number of lines did: at 5 refreshes a second most readouts change rarely."""

    DEFAULT_CSS = """
    Readout {
        border: round $primary;
        padding: 0 1;
        height: auto;
    }
    Readout.-stale {
        border: round $error 60%;
    }
    """

    def __init__(self, title: str, *, id: str | None = None, classes: str | None = None):
        super().__init__("", id=id, classes=classes, markup=False)
        self.border_title = title
        self._key: object = None
        self._line_count = -1

    @property
    def text(self) -> str:
        """The plain text shown (styles dropped)."""
        content = self.content
        return content.plain if isinstance(content, Content) else str(content)

    def show_lines(
        self, lines: Sequence[Line], subtitle: str = "", stale: bool = False, strike: bool = True
    ) -> None:
        """Show ``lines``; ``stale`` (the link is lost) says STALE in the subtitle and, with
        ``strike``, strikes every value through (readouts that style their own stale values,
        such as the health, pass False)."""
        if stale and strike:
            lines = stale_lines(lines)
        if stale:
            subtitle = f"{STALE_MARK}: {subtitle}" if subtitle else STALE_MARK
        key = (line_key(lines), subtitle, stale)
        if key == self._key:
            return
        self._key = key
        self.update(assemble(lines), layout=len(lines) != self._line_count)
        self._line_count = len(lines)
        self.border_subtitle = subtitle
        self.set_class(stale, "-stale")


def message_subtitle(snapshot: LinkSnapshot, kind: str) -> str:
    """The subtitle of a readout fed by `kind`: its rate (whole Hz, so it does not flicker), its
    age when stale, or its absence."""
    age = snapshot.message_age_s.get(kind)
    if age is None:
        return f"no {kind} yet"
    if age > STALE_AFTER_S:
        return f"{kind} stale {age:.0f} s"
    return f"{kind} {snapshot.rates_hz.get(kind, 0.0):.0f} Hz"


def is_stale(snapshot: LinkSnapshot) -> bool:
    """The link is lost: every value on screen is the last one heard, not a live one."""
    return snapshot.link_state == LINK_LOST


def link_state_part(snapshot: LinkSnapshot) -> Part:
    """The link state in words and colour: waiting, connected, or lost and since when."""
    if snapshot.link_state == LINK_LOST:
        return (f"LINK LOST {snapshot.link_state_age_s:.0f} s ago", STYLE_BAD)
    if snapshot.link_state == LINK_CONNECTED:
        return ("connected", STYLE_GOOD)
    return (f"{WAITING_TEXT}...", "yellow")


def link_lines(snapshot: LinkSnapshot) -> list[Line]:
    """Link state, connection string, vehicle id, heartbeat age and MAV_STATE, restarts, a
    second vehicle with the same ids, packet loss (%) and traffic counters. Not struck through
    when the link is lost: this panel is the one that says so."""
    connection: Line = ["connection ", (snapshot.url, STYLE_LABEL)]
    if not snapshot.running:
        connection = [*connection, ("  (not open)", STYLE_BAD)]
    lines: list[Line] = [["link       ", link_state_part(snapshot)], connection]
    heartbeat = snapshot.latest.get("HEARTBEAT")
    if snapshot.vehicle is None or snapshot.heartbeat_age_s is None:
        lines.append(["vehicle    ", ("none yet", STYLE_DIM)])
        lines.append(["heartbeat  ", (NO_HEARTBEAT_TEXT, "yellow")])
        lines.append(["state      ", (MISSING_STATE, STYLE_DIM)])
    else:
        system, component = snapshot.vehicle
        lines.append(["vehicle    ", f"system {system}, component {component}"])
        age = snapshot.heartbeat_age_s
        state = mav_state_name(heartbeat.system_status) if heartbeat is not None else "?"
        if snapshot.heartbeat_lost or snapshot.link_state == LINK_LOST:
            lines.append(["heartbeat  ", (f"LOST: last one {age:.1f} s ago", STYLE_BAD)])
            lines.append(
                ["state      ", ("unknown", STYLE_BAD), (f"  last known {state}", STYLE_STALE)]
            )
        else:
            lines.append(["heartbeat  ", (f"{age:.1f} s ago", STYLE_GOOD)])
            lines.append(["state      ", (state, STYLE_GOOD if state == "ACTIVE" else STYLE_BAD)])
    if snapshot.restarts:
        since = (
            "" if snapshot.restart_age_s is None else f", latest {snapshot.restart_age_s:.0f} s ago"
        )
        lines.append(["restarts   ", (f"bridge restarted {snapshot.restarts}x{since}", "yellow")])
    if snapshot.duplicate_vehicle:
        lines.append(["WARNING    ", (snapshot.duplicate_vehicle, STYLE_WARNING)])
    loss = snapshot.packet_loss_pct
    loss_part: Part = (
        ("not measured yet", STYLE_DIM)
        if loss is None
        else (f"{loss:.2f} %", STYLE_BAD if loss > 0 else "")
    )
    lines.append(["packet loss ", loss_part, " (MAVLink sequence numbers)"])
    lines.append(
        [
            "traffic    ",
            f"{snapshot.packets_received} messages, {snapshot.bad_packets} bad, "
            f"{snapshot.receive_errors} read errors",
        ]
    )
    if snapshot.last_error:
        lines.append(["error      ", (snapshot.last_error, STYLE_BAD)])
    return lines


def health_lines(snapshot: LinkSnapshot) -> list[Line]:
    """SYS_STATUS: each sensor present/healthy, the link counters (``link_counter_lines``),
    and the IMU message rate received (Hz). With the link
    lost, no sensor is shown as healthy: its health is unknown, the last report is struck
    through beside it."""
    status = snapshot.latest.get("SYS_STATUS")
    if status is None:
        return [[("waiting for SYS_STATUS", STYLE_DIM)]]
    lost = is_stale(snapshot)
    present = int(status.onboard_control_sensors_present)
    healthy = int(status.onboard_control_sensors_health)
    lines: list[Line] = []
    for label, bit in HEALTH_SENSORS:
        name = f"{label:<6}"
        if not present & bit:
            lines.append([name, ("not present", STYLE_DIM)])
            continue
        word = "healthy" if healthy & bit else "UNHEALTHY"
        if lost:
            lines.append(
                [name, "present  ", ("unknown", STYLE_BAD), (f"  was {word}", STYLE_STALE)]
            )
        else:
            lines.append([name, "present  ", (word, STYLE_GOOD if healthy & bit else STYLE_BAD)])
    lines.extend(link_counter_lines(LinkCounters.from_sys_status(status)))
    imu_hz = snapshot.rates_hz.get("HIGHRES_IMU")
    rate: Part = ("-", STYLE_DIM) if imu_hz is None else f"{imu_hz:.0f} Hz"
    lines.append(["IMU samples  ", rate, " received (HIGHRES_IMU)"])
    if lost:
        lines = [
            line if index < len(HEALTH_SENSORS) else stale_lines([line])[0]
            for index, line in enumerate(lines)
        ]
    return lines


def _count(value: int) -> Part:
    return (f"{value}", STYLE_BAD if value else "")


def link_counter_lines(counters: LinkCounters) -> list[Line]:
    """The device link's frame errors and recent loss, its counts since the bridge started
    (samples lost to gaps, interruptions, device restarts), and the MAVLink packets the bridge
    rejected; a count above 0 in the warning colour."""
    c = counters
    return [
        [
            "device link  frame errors ",
            _count(c.frames_corrupt),
            "  lost samples ",
            (f"{c.drop_rate_pct:.2f} %", STYLE_BAD if c.drop_rate_pct else ""),
        ],
        [
            "  since start  lost ",
            _count(c.samples_lost),
            "  interruptions ",
            _count(c.link_interruptions),
            "  restarts ",
            _count(c.device_restarts),
        ],
        ["MAVLink in   packets rejected ", _count(c.packets_rejected)],
    ]


def imu_lines(snapshot: LinkSnapshot) -> list[Line]:
    """HIGHRES_IMU: accel m/s^2 and its norm, gyro deg/s, field uT and its norm, temperature."""
    imu = snapshot.latest.get("HIGHRES_IMU")
    if imu is None:
        return [[("waiting for HIGHRES_IMU", STYLE_DIM)]]
    accel = (imu.xacc, imu.yacc, imu.zacc)
    gyro = (imu.xgyro, imu.ygyro, imu.zgyro)
    mag_ut = (imu.xmag * GAUSS_TO_UT, imu.ymag * GAUSS_TO_UT, imu.zmag * GAUSS_TO_UT)
    updated = int(imu.fields_updated)
    lines: list[Line] = [
        [
            "accel ",
            *(num(v, 8, 3) for v in accel),
            " m/s^2 |a| ",
            num(norm3(*accel), 0, 3),
        ],
        ["gyro  ", *(deg(v, 8, 2) for v in gyro), " deg/s"],
        [
            "mag   ",
            *(num(v, 8, 2) for v in mag_ut),
            " uT    |m| ",
            num(norm3(*mag_ut), 0, 2),
            ("" if updated & HIGHRES_MAG else "  (held)", STYLE_DIM),
        ],
    ]
    if updated & HIGHRES_TEMPERATURE:
        lines.append(["temp  ", num(imu.temperature, 8, 2), " degC"])
    else:
        lines.append(["temp  ", ("not provided", STYLE_DIM)])
    return lines


class LinkReadout(Readout):
    def __init__(self, *, id: str | None = None, classes: str | None = None):
        super().__init__("link", id=id, classes=classes)

    def show(self, snapshot: LinkSnapshot) -> None:
        subtitle = message_subtitle(snapshot, "HEARTBEAT")
        self.show_lines(link_lines(snapshot), subtitle, is_stale(snapshot), strike=False)


class HealthReadout(Readout):
    def __init__(self, *, id: str | None = None, classes: str | None = None):
        super().__init__("sensor health", id=id, classes=classes)

    def show(self, snapshot: LinkSnapshot) -> None:
        subtitle = message_subtitle(snapshot, "SYS_STATUS")
        self.show_lines(health_lines(snapshot), subtitle, is_stale(snapshot), strike=False)


class ImuReadout(Readout):
    def __init__(self, *, id: str | None = None, classes: str | None = None):
        super().__init__("IMU (body FRD)", id=id, classes=classes)

    def show(self, snapshot: LinkSnapshot) -> None:
        subtitle = message_subtitle(snapshot, "HIGHRES_IMU")
        self.show_lines(imu_lines(snapshot), subtitle, is_stale(snapshot))
