"""The estimator readout: EST_FLAGS (NAMED_VALUE_INT) decoded and shown in a real Textual app.

The flags come from a plain pymavlink peer posing as the bridge, so each test decides exactly
which values arrive and in what order; the last test checks the same against the bridge's own
endpoint.
"""

from __future__ import annotations

import dataclasses
import re
from typing import Any

from textual.color import Color
from tui_testkit import (
    BridgeThread,
    PeerVehicle,
    free_udp_port,
    make_estimate,
    make_sample,
    run,
    screen_text,
    wait_until,
)

from bridge.records import Estimate, EstimatorFlags, ImuSample
from tui.app import MonitorApp
from tui.client import MavlinkClient
from tui.widgets.estimator import EstimatorReadout

SIZE = (120, 40)
F = EstimatorFlags
LABEL_WIDTH = 10


def rows(text: str) -> dict[str, str]:
    """The readout's rows as label -> value."""
    return {line[:LABEL_WIDTH].strip(): line[LABEL_WIDTH:].strip() for line in text.splitlines()}


def is_yellow(color: Any) -> bool:
    return color is not None and color.triplet == Color.parse("yellow").rgb


def styles_on_screen(app: Any, text: str) -> list[Any]:
    """The styles of every on-screen segment that contains ``text``."""
    return [
        segment.style
        for strip in app.screen._compositor.render_strips()
        for segment in strip
        if text in segment.text
    ]


class ManualClock:
    """Monotonic seconds that move only when a test says so."""

    def __init__(self, start_s: float = 100.0):
        self.now_s = start_s

    def __call__(self) -> float:
        return self.now_s


async def wait_linked(pilot: Any, client: MavlinkClient, peer: PeerVehicle) -> None:
    def linked() -> bool:
        peer.heartbeat()
        return client.snapshot().vehicle is not None

    await wait_until(pilot, linked)


async def show(pilot: Any, readout: EstimatorReadout, flags_row: str) -> dict[str, str]:
    """Wait until the readout shows the EST_FLAGS whose flags row is ``flags_row``."""
    await wait_until(pilot, lambda: rows(readout.text).get("flags") == flags_row)
    return rows(readout.text)


def test_before_any_est_flags_every_row_is_unknown():
    async def scenario() -> None:
        port = free_udp_port()
        url = f"udpin:127.0.0.1:{port}"
        with MavlinkClient(url) as client, PeerVehicle(port) as peer:
            app = MonitorApp(url, client)
            async with app.run_test(size=SIZE) as pilot:
                readout = app.screen.query_one(EstimatorReadout)
                await wait_linked(pilot, client, peer)
                await wait_until(pilot, lambda: "system 1" in screen_text(app))
                shown = rows(readout.text)
                subtitle = readout.border_subtitle
                text = screen_text(app)

        assert shown == {
            "estimator": "unknown",
            "motion": "unknown",
            "compass": "unknown",
            "heading": "unknown",
            "flags": "no EST_FLAGS received yet",
        }
        assert subtitle == "no EST_FLAGS yet"
        assert "estimator state" in text and "no EST_FLAGS received yet" in text

    run(scenario())


def test_flags_are_shown_in_words_and_follow_a_change():
    async def scenario() -> None:
        port = free_udp_port()
        url = f"udpin:127.0.0.1:{port}"
        with MavlinkClient(url) as client, PeerVehicle(port) as peer:
            app = MonitorApp(url, client)
            async with app.run_test(size=SIZE) as pilot:
                readout = app.screen.query_one(EstimatorReadout)
                await wait_linked(pilot, client, peer)

                peer.named_int("EST_FLAGS", F.INITIALISED | F.HEADING_FROM_MAG | F.AT_REST, 12500)
                still = await show(pilot, readout, "0x07 at bridge time 12.50 s")
                still_subtitle = readout.border_subtitle
                calm_styles = styles_on_screen(app, "no disturbance detected")

                peer.named_int(
                    "EST_FLAGS", F.INITIALISED | F.HEADING_FROM_MAG | F.MAG_DISTURBED, 13000
                )
                disturbed = await show(pilot, readout, "0x0b at bridge time 13.00 s")
                warning_styles = styles_on_screen(app, "DISTURBED: ignored, heading on gyro")
                text = screen_text(app)

        assert still == {
            "estimator": "initialised",
            "motion": "at rest (still)",
            "compass": "no disturbance detected",
            "heading": "compass, magnetic north",
            "flags": "0x07 at bridge time 12.50 s",
        }
        assert still_subtitle.startswith("EST_FLAGS ") and still_subtitle.endswith(" s ago")
        assert disturbed == {
            "estimator": "initialised",
            "motion": "not at rest",
            "compass": "DISTURBED: ignored, heading on gyro",
            "heading": "compass, magnetic north",
            "flags": "0x0b at bridge time 13.00 s",
        }
        # The disturbance is highlighted as a warning; the calm state is not.
        assert warning_styles and all(is_yellow(s.bgcolor) and s.bold for s in warning_styles)
        assert calm_styles and not any(is_yellow(s.bgcolor) for s in calm_styles)
        # On screen, each row whole on its line (not wrapped or clipped), next to its label.
        for label, value in disturbed.items():
            assert f"{label:<{LABEL_WIDTH}}{value}" in text, label

    run(scenario())


HEADING_CASES: list[tuple[int, int, dict[str, str]]] = [
    (
        F.INITIALISED | F.HEADING_FROM_MAG | F.YAW_RELATIVE,
        20000,
        {"estimator": "initialised", "heading": "compass, relative to start heading"},
    ),
    (
        F.INITIALISED | F.YAW_RELATIVE,
        21000,
        {"heading": "gyro only, relative to start", "compass": "no disturbance detected"},
    ),
    (
        F.INITIALISED | F.MAG_DISTURBED,
        22000,
        {
            "compass": "DISTURBED: ignored, heading on gyro",
            "heading": "gyro only, relative to start",
        },
    ),
    (
        F.NONE,
        23000,
        {"estimator": "NOT INITIALISED", "motion": "not at rest"},
    ),
    (
        -(2**31) + 1,  # int32 with bit 31 (unknown to the TUI) and INITIALISED set
        24000,
        {"estimator": "initialised", "heading": "gyro only, relative to start"},
    ),
]


def test_heading_source_and_unknown_bits():
    async def scenario() -> list[dict[str, str]]:
        port = free_udp_port()
        url = f"udpin:127.0.0.1:{port}"
        seen: list[dict[str, str]] = []
        with MavlinkClient(url) as client, PeerVehicle(port) as peer:
            app = MonitorApp(url, client)
            async with app.run_test(size=SIZE) as pilot:
                readout = app.screen.query_one(EstimatorReadout)
                await wait_linked(pilot, client, peer)
                for value, time_ms, _ in HEADING_CASES:
                    peer.named_int("EST_FLAGS", value, time_ms)
                    bits = value & 0xFFFF_FFFF
                    seen.append(
                        await show(
                            pilot, readout, f"0x{bits:02x} at bridge time {time_ms / 1000:.2f} s"
                        )
                    )
        return seen

    seen = run(scenario())
    for (value, _, expected), shown in zip(HEADING_CASES, seen, strict=True):
        assert {label: shown[label] for label in expected} == expected, hex(value)
    assert seen[-1]["flags"].startswith("0x80000001 ")


def test_flags_that_stop_coming_are_marked_stale():
    async def scenario() -> tuple[str, str, dict[str, str]]:
        port = free_udp_port()
        url = f"udpin:127.0.0.1:{port}"
        clock = ManualClock()
        with MavlinkClient(url, clock=clock) as client, PeerVehicle(port) as peer:
            app = MonitorApp(url, client)
            async with app.run_test(size=SIZE) as pilot:
                readout = app.screen.query_one(EstimatorReadout)
                await wait_linked(pilot, client, peer)
                peer.named_int("EST_FLAGS", F.INITIALISED | F.AT_REST, 5000)
                await show(pilot, readout, "0x05 at bridge time 5.00 s")
                fresh = readout.border_subtitle
                clock.now_s += 2.5
                await wait_until(pilot, lambda: "stale" in readout.border_subtitle)
                return fresh, readout.border_subtitle, rows(readout.text)

    fresh, stale, shown = run(scenario())
    assert fresh == "EST_FLAGS 0.0 s ago"
    assert stale == "EST_FLAGS stale 2.5 s"
    assert shown["motion"] == "at rest (still)"  # the last known flags stay shown


def test_the_bridge_endpoint_s_est_flags_are_shown():
    """The same against the bridge's own MavlinkEndpoint, which stamps the sample's time."""
    flags = F.INITIALISED | F.HEADING_FROM_MAG | F.AT_REST

    def with_flags(t: float) -> tuple[ImuSample, Estimate]:
        return make_sample(t), dataclasses.replace(make_estimate(t), flags=flags)

    async def scenario() -> tuple[dict[str, str], float]:
        port = free_udp_port()
        url = f"udpin:127.0.0.1:{port}"
        with MavlinkClient(url) as client, BridgeThread(port, values=with_flags):
            app = MonitorApp(url, client)
            async with app.run_test(size=SIZE) as pilot:
                readout = app.screen.query_one(EstimatorReadout)
                await wait_until(pilot, lambda: rows(readout.text)["estimator"] == "initialised")
                shown = rows(readout.text)
                attitude = client.snapshot().latest["ATTITUDE"]
        return shown, attitude.time_boot_ms / 1000.0

    shown, attitude_time_s = run(scenario())
    assert shown["motion"] == "at rest (still)"
    assert shown["compass"] == "no disturbance detected"
    assert shown["heading"] == "compass, magnetic north"
    flags_row = re.fullmatch(r"0x07 at bridge time (\d+\.\d\d) s", shown["flags"])
    assert flags_row is not None, shown["flags"]
    # Sent at once when the flags first appear: stamped on the bridge clock, not after now.
    assert 0.0 <= float(flags_row.group(1)) <= attitude_time_s + 0.01
