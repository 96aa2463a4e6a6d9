"""Snapshots of the TUI's screens with seeded data (pytest-textual-snapshot): the monitor at
80x24 and 160x48, the link-lost state, and each calibration walkthrough at a telling moment.

The data is a seeded bridge (``seeded.py``) fed to a real client on a clock the test moves, so
every run draws the same screen. After a deliberate change of a screen, look at the new
pictures and approve them with ``pytest tests/tui/test_tui_snapshots.py --snapshot-update``.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable, Iterator
from typing import Any

from seeded import DIALECT as M
from seeded import FakeClock, bridge_messages, feed, seeded_client
from textual.pilot import Pilot

from tui.app import MonitorApp

Scene = Callable[[Pilot[Any]], Awaitable[None]]
SETTLE_S = 1.5
"""Real time for the screens' refresh timers to draw the fed data: at least two of each of the
monitor's alternating frames. The content is the same however long it takes, since the data no
longer changes."""


def seeded_app() -> tuple[MonitorApp, FakeClock]:
    clock = FakeClock()
    client = seeded_client(clock)
    return MonitorApp(client.url, client), clock


def live(app: MonitorApp, clock: FakeClock, seconds: float = 10.0) -> Scene:
    async def scene(pilot: Pilot[Any]) -> None:
        await pilot.pause()
        feed(app.client, clock, bridge_messages(seconds), clock.t)
        await pilot.pause(SETTLE_S)

    return scene


def test_monitor_at_80x24(snap_compare) -> None:
    app, clock = seeded_app()
    assert snap_compare(app, terminal_size=(80, 24), run_before=live(app, clock))


def test_monitor_at_160x48(snap_compare) -> None:
    app, clock = seeded_app()
    assert snap_compare(app, terminal_size=(160, 48), run_before=live(app, clock))


def test_monitor_when_the_link_is_lost(snap_compare) -> None:
    app, clock = seeded_app()
    show = live(app, clock)

    async def scene(pilot: Pilot[Any]) -> None:
        await show(pilot)
        clock.t += 12.0  # heartbeats stop
        app.client.receive([])
        await pilot.pause(SETTLE_S)

    assert snap_compare(app, terminal_size=(120, 40), run_before=scene)


# -- calibration ------------------------------------------------------------------------------

TARGET = (255, 190)
"""The TUI's own ids: the bridge addresses its answers to them."""


def calibration_scene(
    app: MonitorApp, clock: FakeClock, keys: str, story: Callable[[], Iterator[Any]]
) -> Scene:
    """``c`` (calibration), the seeded bridge, ``o`` (orientation checked), ``keys`` (the
    start), then the bridge's side of the calibration (``story``: messages, 0.1 s apart)."""

    async def scene(pilot: Pilot[Any]) -> None:
        await pilot.pause()
        await pilot.press("c")
        await pilot.pause()
        feed(app.client, clock, iter([(0.0, orientation_value())]), clock.t)
        feed(app.client, clock, bridge_messages(3.0), clock.t)
        await pilot.pause(SETTLE_S)
        await pilot.press("o", *keys)
        await pilot.pause()
        feed(app.client, clock, ((0.1 * i, m) for i, m in enumerate(story())), clock.t)
        await pilot.pause(SETTLE_S)

    return scene


def orientation_value() -> Any:
    return M.MAVLink_param_value_message(b"AHRS_ORIENTATION", 10.0, M.MAV_PARAM_TYPE_REAL32, 95, 32)


def calibrating_heartbeat() -> Any:
    return M.MAVLink_heartbeat_message(
        M.MAV_TYPE_GENERIC, M.MAV_AUTOPILOT_GENERIC, 0, 0, M.MAV_STATE_CALIBRATING, 3
    )


def ack(command: int, result: int) -> Any:
    return M.MAVLink_command_ack_message(command, result, 0, 0, *TARGET)


_text_ids = iter(range(1, 65536))


def text(words: str, severity: int = M.MAV_SEVERITY_INFO) -> list[Any]:
    """STATUSTEXT as the bridge sends it: 50-byte chunks sharing an id when it is longer."""
    data = words.encode()
    if len(data) <= 50:
        return [M.MAVLink_statustext_message(severity, data, 0, 0)]
    ident = next(_text_ids)
    chunks = [data[i : i + 50] for i in range(0, len(data), 50)]
    return [M.MAVLink_statustext_message(severity, c, ident, n) for n, c in enumerate(chunks)]


def position_request(position: int) -> Any:
    return M.MAVLink_command_long_message(
        *TARGET, M.MAV_CMD_ACCELCAL_VEHICLE_POS, 0, float(position), 0, 0, 0, 0, 0, 0
    )


def test_gyro_calibration_in_progress(snap_compare) -> None:
    app, clock = seeded_app()

    def story() -> Iterator[Any]:
        yield calibrating_heartbeat()
        yield ack(M.MAV_CMD_PREFLIGHT_CALIBRATION, M.MAV_RESULT_IN_PROGRESS)
        yield from text("Gyro calibration: keep the vehicle still")

    scene = calibration_scene(app, clock, "g", story)
    assert snap_compare(app, terminal_size=(100, 36), run_before=scene)


def test_six_positions_at_the_third(snap_compare) -> None:
    app, clock = seeded_app()

    def story() -> Iterator[Any]:
        yield calibrating_heartbeat()
        yield ack(M.MAV_CMD_PREFLIGHT_CALIBRATION, M.MAV_RESULT_ACCEPTED)
        for position, words in (
            (1, "level"),
            (2, "on its LEFT side"),
            (3, "on its RIGHT side"),
        ):
            yield from text(f"Place vehicle {words} and press any key.", M.MAV_SEVERITY_CRITICAL)
            yield position_request(position)

    scene = calibration_scene(app, clock, "a", story)
    assert snap_compare(app, terminal_size=(100, 36), run_before=scene)


def test_compass_coverage_filling_in(snap_compare) -> None:
    app, clock = seeded_app()

    def story() -> Iterator[Any]:
        yield calibrating_heartbeat()
        yield ack(M.MAV_CMD_DO_START_MAG_CAL, M.MAV_RESULT_ACCEPTED)
        mask = [0xFF, 0xFF, 0x7F, 0x3C, 0xF0, 0x0F, 0x03, 0x00, 0x00, 0x00]
        yield M.MAVLink_mag_cal_progress_message(
            0, 1, M.MAG_CAL_RUNNING_STEP_ONE, 1, 42, mask, 0.2, 0.1, 0.97
        )

    scene = calibration_scene(app, clock, "m", story)
    assert snap_compare(app, terminal_size=(100, 36), run_before=scene)


def test_compass_result_waiting_for_accept(snap_compare) -> None:
    app, clock = seeded_app()

    def story() -> Iterator[Any]:
        yield calibrating_heartbeat()
        yield ack(M.MAV_CMD_DO_START_MAG_CAL, M.MAV_RESULT_ACCEPTED)
        yield M.MAVLink_mag_cal_progress_message(
            0, 1, M.MAG_CAL_RUNNING_STEP_TWO, 1, 99, [0xFF] * 10, 0.2, 0.1, 0.97
        )
        yield M.MAVLink_mag_cal_report_message(
            0,
            1,
            M.MAG_CAL_SUCCESS,
            0,
            5.3,
            152.0,
            -61.5,
            88.25,
            1.02,
            0.99,
            1.0,
            0.011,
            -0.004,
            0.007,
            0.0,
            0,
            0,
            0.0,
        )
        yield from text("Calibration successful: fitness 5.3 mGauss, field 48.2 uT")

    scene = calibration_scene(app, clock, "m", story)
    assert snap_compare(app, terminal_size=(100, 36), run_before=scene)


def test_level_calibration_in_progress(snap_compare) -> None:
    app, clock = seeded_app()

    def story() -> Iterator[Any]:
        yield calibrating_heartbeat()
        yield ack(M.MAV_CMD_PREFLIGHT_CALIBRATION, M.MAV_RESULT_IN_PROGRESS)

    scene = calibration_scene(app, clock, "l", story)
    assert snap_compare(app, terminal_size=(100, 36), run_before=scene)


def test_gyro_scale_at_the_second_axis(snap_compare) -> None:
    app, clock = seeded_app()

    def story() -> Iterator[Any]:
        yield calibrating_heartbeat()
        yield ack(M.MAV_CMD_USER_1, M.MAV_RESULT_ACCEPTED)
        yield from text("Turn the vehicle 1 full turn about its X axis and put it back.")
        yield from text("Turn the vehicle 1 full turn about its Y axis and put it back.")

    scene = calibration_scene(app, clock, "t", story)
    assert snap_compare(app, terminal_size=(100, 36), run_before=scene)
