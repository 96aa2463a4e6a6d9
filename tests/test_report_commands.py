"""The 2015 report's server commands, as a user gives them to a running bridge:
``reset`` (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, param1=1) and ``heading [deg]``.

The listener waits for what must arrive (counted in messages, ordered as the bridge sent them),
never for a fixed time, so a loaded machine only makes the tests take longer.
"""

from __future__ import annotations

import math

from bridge_harness import TIMEOUT_S, free_udp_port, simulated_bridge

from bridge.cli import main

MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN = 246
MAV_RESULT_ACCEPTED = 0


def test_reset_restarts_the_estimator_and_zeroes_position(tmp_path):
    # The uncalibrated simulated device's accelerometer errors make the report's double
    # integration run away within seconds (as the report found): position is far from zero.
    sim, listener, bridge = simulated_bridge(tmp_path, scenario="smr-straight")

    def distance(p) -> float:
        return math.hypot(p.x, p.y, p.z)

    try:
        got = listener.collect_until(
            "0.3 m from the start",
            lambda got: bool(pos := got.of("LOCAL_POSITION_NED")) and distance(pos[-1]) > 0.3,
        )
        moved = got.of("LOCAL_POSITION_NED")[-1]
        listener.conn.mav.command_long_send(
            1, 1, MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 0, 1, 0, 0, 0, 0, 0, 0
        )
        after = listener.collect_until(
            "the reset acknowledged and announced, then a position",
            lambda got: (
                bool(got.of("COMMAND_ACK"))
                and bool(got.after_text("Estimator reset").of("LOCAL_POSITION_NED"))
            ),
        )
        acks = [
            a for a in after.of("COMMAND_ACK") if a.command == MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
        ]
        assert acks and acks[0].result == MAV_RESULT_ACCEPTED
        first = after.after_text("Estimator reset").of("LOCAL_POSITION_NED")[0]
        assert distance(first) < 0.1 * distance(moved)
        assert bridge.pipeline.stats.resets == 1
    finally:
        bridge.stop()
        listener.close()
        sim.stop()


def between(angle: float, first: float, last: float, tol: float) -> bool:
    """``angle`` on the shorter arc from ``first`` to ``last`` (rad), within ``tol``."""

    def wrap(x: float) -> float:
        return math.remainder(x, math.tau)

    offset, span = wrap(angle - first), wrap(last - first)
    return min(0.0, span) - tol <= offset <= max(0.0, span) + tol


def test_heading_command_asks_a_running_bridge(tmp_path, capsys):
    port = free_udp_port()
    sim, listener, bridge = simulated_bridge(
        tmp_path, scenario="still", extra_outputs=(f"udpin:127.0.0.1:{port}",)
    )
    ask = ["--timeout", str(TIMEOUT_S), "--connect", f"udpout:127.0.0.1:{port}"]
    try:
        # 1.5 s of samples (ATTITUDE at 50 Hz): the estimator has its heading.
        listener.collect_until("75 ATTITUDE", lambda got: len(got.of("ATTITUDE")) >= 75)

        def heading_rad() -> float:
            return bridge.pipeline.last_estimate.mag_heading_rad

        # The heading still settles while the command runs (longer on a loaded machine): the
        # answer is the bridge's heading at some moment between the asking and the answer.
        before = heading_rad()
        assert main(["heading", *ask]) == 0
        rad = float(capsys.readouterr().out)
        assert between(rad, before, heading_rad(), tol=math.radians(2))
        before = heading_rad()
        assert main(["heading", "--deg", *ask]) == 0
        deg = math.radians(float(capsys.readouterr().out))
        assert between(deg, before, heading_rad(), tol=math.radians(2))
    finally:
        bridge.stop()
        listener.close()
        sim.stop()


def test_heading_without_a_bridge_says_so(capsys):
    port = free_udp_port()
    assert main(["heading", "--timeout", "0.5", "--connect", f"udpin:127.0.0.1:{port}"]) == 1
    assert "no bridge heartbeat" in capsys.readouterr().err


def test_text_format_device_is_detected_and_fused(tmp_path):
    """The report's own firmware speaks text lines; the bridge detects them and fuses them."""
    sim, listener, bridge = simulated_bridge(tmp_path, scenario="still", fmt="text")
    try:
        got = listener.collect_until(
            "81 ATTITUDE and a RAW_IMU",
            lambda got: len(got.of("ATTITUDE")) > 80 and bool(got.of("RAW_IMU")),
        )
        assert bridge.pipeline.decoder.stats.format == "text"
        assert bridge.pipeline.decoder.stats.frames_corrupt == 0
        attitude = got.of("ATTITUDE")
        assert len(attitude) > 80
        # The still scenario tilts a few degrees; the text format is at +/-2 g, +/-250 deg/s.
        assert abs(math.degrees(attitude[-1].roll)) < 10
        assert abs(math.degrees(attitude[-1].pitch)) < 10
        assert got.of("RAW_IMU")[-1].temperature == 0  # the text format carries none
    finally:
        bridge.stop()
        listener.close()
        sim.stop()
