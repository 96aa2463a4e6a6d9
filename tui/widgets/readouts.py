"""Bordered text readouts of the link, sensor health, IMU and position, from a LinkSnapshot.

The ``*_lines`` functions are pure (snapshot in, lines out) so screens can reuse the wording;
the widgets only put the lines on screen. Units at the UI: degrees, deg/s, m/s^2, uT, degC.
"""

from __future__ import annotations

from collections.abc import Sequence

from textual.content import Content
from textual.widgets import Static

from tui.mavlink_names import mav_state_name
from tui.telemetry import LinkSnapshot
from tui.widgets.format import (
    STYLE_BAD,
    STYLE_DIM,
    STYLE_GOOD,
    STYLE_LABEL,
    Line,
    assemble,
    deg,
    norm3,
    num,
)

MISSING_STATE = "unknown (no HEARTBEAT)"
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
DROP_RATE_UNITS_PER_PERCENT = 100.0
"""SYS_STATUS.drop_rate_comm is in 0.01 %."""


class Readout(Static):
    """A bordered block of text lines with a title and a subtitle (the feeding message's rate
    or age)."""

    DEFAULT_CSS = """
    Readout {
        border: round $primary;
        padding: 0 1;
        height: auto;
    }
    """

    def __init__(self, title: str, *, id: str | None = None, classes: str | None = None):
        super().__init__("", id=id, classes=classes, markup=False)
        self.border_title = title

    @property
    def text(self) -> str:
        """The plain text shown (styles dropped)."""
        content = self.content
        return content.plain if isinstance(content, Content) else str(content)

    def show_lines(self, lines: Sequence[Line], subtitle: str = "") -> None:
        self.update(assemble(lines))
        self.border_subtitle = subtitle


def message_subtitle(snapshot: LinkSnapshot, kind: str) -> str:
    """The subtitle of a readout fed by `kind`: its rate, its age when stale, or its absence."""
    age = snapshot.message_age_s.get(kind)
    if age is None:
        return f"no {kind} yet"
    if age > STALE_AFTER_S:
        return f"{kind} stale {age:.1f} s"
    return f"{kind} {snapshot.rates_hz.get(kind, 0.0):.1f} Hz"


def link_lines(snapshot: LinkSnapshot) -> list[Line]:
    """Connection string, vehicle id, heartbeat age and MAV_STATE, traffic counters."""
    connection: Line = ["connection ", (snapshot.url, STYLE_LABEL)]
    if not snapshot.running:
        connection = [*connection, ("  (not open)", STYLE_BAD)]
    lines: list[Line] = [connection]
    heartbeat = snapshot.latest.get("HEARTBEAT")
    if snapshot.vehicle is None or snapshot.heartbeat_age_s is None:
        lines.append(["vehicle    ", ("none yet", STYLE_DIM)])
        lines.append(["heartbeat  ", (NO_HEARTBEAT_TEXT, "yellow")])
        lines.append(["state      ", (MISSING_STATE, STYLE_DIM)])
    else:
        system, component = snapshot.vehicle
        lines.append(["vehicle    ", f"system {system}, component {component}"])
        age = snapshot.heartbeat_age_s
        if snapshot.heartbeat_lost:
            lines.append(["heartbeat  ", (f"LOST: last one {age:.1f} s ago", STYLE_BAD)])
        else:
            lines.append(["heartbeat  ", (f"{age:.1f} s ago", STYLE_GOOD)])
        state = mav_state_name(heartbeat.system_status) if heartbeat is not None else "?"
        style = STYLE_GOOD if state == "ACTIVE" else STYLE_BAD
        suffix = " (last known)" if snapshot.heartbeat_lost else ""
        lines.append(["state      ", (state, style), suffix])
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
    """SYS_STATUS: each sensor present/healthy, errors_comm and drop_rate_comm (%)."""
    status = snapshot.latest.get("SYS_STATUS")
    if status is None:
        return [[("waiting for SYS_STATUS", STYLE_DIM)]]
    present = int(status.onboard_control_sensors_present)
    healthy = int(status.onboard_control_sensors_health)
    lines: list[Line] = []
    for label, bit in HEALTH_SENSORS:
        name = f"{label:<6}"
        if not present & bit:
            lines.append([name, ("not present", STYLE_DIM)])
        elif healthy & bit:
            lines.append([name, "present  ", ("healthy", STYLE_GOOD)])
        else:
            lines.append([name, "present  ", ("UNHEALTHY", STYLE_BAD)])
    drop_percent = status.drop_rate_comm / DROP_RATE_UNITS_PER_PERCENT
    errors_style = STYLE_BAD if status.errors_comm else ""
    drop_style = STYLE_BAD if status.drop_rate_comm else ""
    lines.append(
        [
            "comm  ",
            "errors ",
            (f"{status.errors_comm}", errors_style),
            "   drop ",
            (f"{drop_percent:.2f} %", drop_style),
        ]
    )
    return lines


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
            *(num(v, 9, 3) for v in accel),
            " m/s^2  |a| ",
            num(norm3(*accel), 0, 3),
        ],
        ["gyro  ", *(deg(v, 9, 2) for v in gyro), " deg/s"],
        [
            "mag   ",
            *(num(v, 9, 2) for v in mag_ut),
            " uT     |m| ",
            num(norm3(*mag_ut), 0, 2),
            ("" if updated & HIGHRES_MAG else "  (held)", STYLE_DIM),
        ],
    ]
    if updated & HIGHRES_TEMPERATURE:
        lines.append(["temp  ", num(imu.temperature, 9, 2), " degC"])
    else:
        lines.append(["temp  ", ("not provided", STYLE_DIM)])
    return lines


def position_lines(snapshot: LinkSnapshot) -> list[Line]:
    """LOCAL_POSITION_NED: position (m) and velocity (m/s), north-east-down."""
    pos = snapshot.latest.get("LOCAL_POSITION_NED")
    if pos is None:
        return [[("waiting for LOCAL_POSITION_NED", STYLE_DIM)]]
    return [
        [
            "position  x ",
            num(pos.x, 9, 3),
            "  y ",
            num(pos.y, 9, 3),
            "  z ",
            num(pos.z, 9, 3),
            " m",
        ],
        [
            "velocity vx ",
            num(pos.vx, 9, 3),
            " vy ",
            num(pos.vy, 9, 3),
            " vz ",
            num(pos.vz, 9, 3),
            " m/s",
        ],
    ]


class LinkReadout(Readout):
    def __init__(self, *, id: str | None = None, classes: str | None = None):
        super().__init__("link", id=id, classes=classes)

    def show(self, snapshot: LinkSnapshot) -> None:
        self.show_lines(link_lines(snapshot), message_subtitle(snapshot, "HEARTBEAT"))


class HealthReadout(Readout):
    def __init__(self, *, id: str | None = None, classes: str | None = None):
        super().__init__("sensor health", id=id, classes=classes)

    def show(self, snapshot: LinkSnapshot) -> None:
        self.show_lines(health_lines(snapshot), message_subtitle(snapshot, "SYS_STATUS"))


class ImuReadout(Readout):
    def __init__(self, *, id: str | None = None, classes: str | None = None):
        super().__init__("IMU (body FRD)", id=id, classes=classes)

    def show(self, snapshot: LinkSnapshot) -> None:
        self.show_lines(imu_lines(snapshot), message_subtitle(snapshot, "HIGHRES_IMU"))


class PositionReadout(Readout):
    def __init__(self, *, id: str | None = None, classes: str | None = None):
        super().__init__("local position (NED)", id=id, classes=classes)

    def show(self, snapshot: LinkSnapshot) -> None:
        self.show_lines(position_lines(snapshot), message_subtitle(snapshot, "LOCAL_POSITION_NED"))
