"""The calibration walkthroughs, run whole in a headless Textual app against the real CLI bridge
on the simulator over loopback UDP: the simulated person moves the device when the bridge asks,
the test presses the keys a person would (o, then g / a / m, Next, Accept), and checks what the
screen shows at each step. One bridge process for the module; each walkthrough runs once.
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Iterator

import pytest
from calibration_rig import SIZE, CalibrationApp, shown, simulated_bridge
from tui_testkit import run, screen_text, wait_until

from tui.calibration_kinds import POSITION_WORDS, SIX_POSITIONS
from tui.calibration_tracker import Phase
from tui.client import MavlinkClient

PERSON_S = 30.0
"""Generous bound for the simulated person to do one thing (a position, a settle)."""


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[MavlinkClient]:
    with simulated_bridge(tmp_path_factory.mktemp("walkthrough")) as c:
        yield c


async def _ready(pilot, app) -> None:
    """The orientation is read and shown; the person checks it (o)."""
    await wait_until(pilot, lambda: "ROLL_180_YAW_90" in shown(app, "board"), timeout_s=10.0)
    assert "Check:" in shown(app, "board")
    assert "IMU y: ↑ forward" in shown(app, "board")
    await pilot.press("g")  # locked until the orientation is checked
    assert "orientation first" in shown(app, "notice")
    assert app.screen.tracker.kind is None
    await pilot.press("o")
    assert "✓ checked" in shown(app, "board")


def _phase(app) -> Phase:
    return app.screen.tracker.phase


def test_gyro_walkthrough(client: MavlinkClient) -> None:
    async def scenario() -> None:
        app = CalibrationApp(client)
        async with app.run_test(size=SIZE) as pilot:
            await _ready(pilot, app)
            await pilot.press("g")
            assert "leave it still" in shown(app, "instruction")
            await wait_until(pilot, lambda: _phase(app) is Phase.RUNNING, timeout_s=10.0)
            await wait_until(pilot, lambda: "Hold the vehicle still" in shown(app, "instruction"))
            assert "█" in shown(app, "progress") or "░" in shown(app, "progress")
            assert "the bridge gives no %" in shown(app, "progress")
            await pilot.press("a")  # locked while the gyro runs
            assert "Another calibration is running" in shown(app, "notice")
            assert "Locked while" in shown(app, "choices")
            await wait_until(pilot, lambda: _phase(app) is Phase.SUCCESS, timeout_s=PERSON_S)
            assert "SUCCESS" in shown(app, "progress")
            assert "100 %" in shown(app, "progress")
            await wait_until(pilot, lambda: "gyro bias" in shown(app, "result"))
            assert "Calibration successful" in screen_text(app)
            assert "|a| at rest" in shown(app, "check")

    run(scenario())


@pytest.mark.timeout(300)
def test_six_position_walkthrough(client: MavlinkClient) -> None:
    async def scenario() -> None:
        app = CalibrationApp(client)
        async with app.run_test(size=SIZE) as pilot:
            await _ready(pilot, app)
            await pilot.press("a")
            tracker = app.screen.tracker
            for index, position in enumerate(SIX_POSITIONS):
                words = POSITION_WORDS[position]
                await wait_until(
                    pilot,
                    lambda i=index: tracker.can_next and tracker.step == i,
                    timeout_s=PERSON_S,
                )
                steps = shown(app, "steps")
                assert steps.count("✓ done") == index, steps
                assert steps.count("▶ now") == 1, steps
                assert steps.count("· to do") == 5 - index, steps
                assert f"Place the device {words}" in shown(app, "instruction")
                assert not app.screen.query_one("#next").disabled
                # A person waits until the device lies still in place: the screen says when.
                await wait_until(
                    pilot, lambda: "ready for Next" in shown(app, "device"), timeout_s=PERSON_S
                )
                await pilot.press("n")
                assert _phase(app) is Phase.MEASURING
                assert app.screen.query_one("#next").disabled
                await pilot.press("n")  # a second press is not a second confirmation
                assert "Next is not available" in shown(app, "notice")
                assert tracker.step == index
            await wait_until(pilot, lambda: _phase(app) is Phase.SUCCESS, timeout_s=PERSON_S)
            assert shown(app, "steps").count("✓ done") == 6
            assert "6 of 6 positions" in shown(app, "progress")
            await wait_until(
                pilot,
                lambda: (
                    "residual" in shown(app, "result")
                    and "m/s²" in shown(app, "result")
                    and "reading" not in shown(app, "result")
                    and "computing" not in shown(app, "result")
                ),
                timeout_s=15.0,
            )
            result = shown(app, "result")
            assert re.search(r"offsets -?\d+\.\d+, -?\d+\.\d+, -?\d+\.\d+ m/s²", result), result
            assert re.search(r"scales  \d\.\d{4}, \d\.\d{4}, \d\.\d{4}", result), result
            residual = float(re.search(r"residual (\d+\.\d+)", result).group(1))
            assert residual < 0.05, result
            check = shown(app, "check")
            assert "6 rests" in check and "g = 9.807" in check, check

    run(scenario())


@pytest.mark.timeout(420)
def test_compass_walkthrough(client: MavlinkClient) -> None:
    async def scenario() -> None:
        app = CalibrationApp(client)
        async with app.run_test(size=SIZE) as pilot:
            await _ready(pilot, app)
            await pilot.press("m")
            assert "Rotate the device slowly through all orientations" in shown(app, "instruction")
            tracker = app.screen.tracker
            counts: list[int] = []
            while _phase(app) in (Phase.STARTING, Phase.RUNNING):
                await pilot.pause(2.0)
                match = re.search(r"(\d+) of 80 sections covered", shown(app, "coverage"))
                assert match, shown(app, "coverage")
                counts.append(int(match.group(1)))
                assert len(counts) < 200, "the compass calibration did not end in 400 s"
            assert _phase(app) is Phase.ACCEPT, (tracker.reason, shown(app, "notice"))
            # The map fills in (it starts again for the fit's second pass, as ArduPilot's).
            growing = sum(later > earlier for earlier, later in itertools.pairwise(counts))
            assert growing >= 3 and max(counts) >= 40, counts
            assert "█" in shown(app, "coverage")
            result = shown(app, "result")
            assert re.search(r"fitness \d+\.\d mGauss \((good|fair|poor)\)", result), result
            assert "offsets" in result
            assert "Accept (s)" in shown(app, "progress")
            assert not app.screen.query_one("#accept").disabled
            assert "spread of |m| while rotating" in shown(app, "check")
            assert re.search(r"\d+\.\d %", shown(app, "check")), shown(app, "check")
            await pilot.press("s")
            try:
                await wait_until(pilot, lambda: _phase(app) is Phase.SUCCESS, timeout_s=15.0)
            except AssertionError:
                raise AssertionError(screen_text(app)) from None
            assert "applied and saved" in shown(app, "result")
            assert "SUCCESS" in shown(app, "progress")
            assert app.screen.query_one("#accept").disabled

    run(scenario())


@pytest.mark.timeout(300)
def test_level_walkthrough(client: MavlinkClient) -> None:
    async def scenario() -> None:
        app = CalibrationApp(client)
        async with app.run_test(size=SIZE) as pilot:
            await _ready(pilot, app)
            await pilot.press("l")
            await wait_until(pilot, lambda: _phase(app) is Phase.SUCCESS, timeout_s=PERSON_S)
            await wait_until(pilot, lambda: "level trim" in shown(app, "result"))
            assert "SUCCESS" in shown(app, "progress")

    run(scenario())


@pytest.mark.timeout(300)
def test_gyro_scale_walkthrough_counts_the_turns_live(client: MavlinkClient) -> None:
    async def scenario() -> None:
        app = CalibrationApp(client)
        async with app.run_test(size=SIZE) as pilot:
            await _ready(pilot, app)
            await pilot.press("t")
            tracker = app.screen.tracker
            for index, axis in enumerate("XYZ"):
                await wait_until(
                    pilot,
                    lambda i=index: tracker.can_next and tracker.step == i,
                    timeout_s=PERSON_S,
                )
                steps = shown(app, "steps")
                assert f"about {axis}" in steps and steps.count("▶ now") == 1, steps
                assert steps.count("✓ done") == index, steps
                # The simulated person turns the device once about the axis: the count grows.
                await wait_until(
                    pilot,
                    lambda: (
                        (m := re.search(r"turned (\d\.\d\d) of 1", shown(app, "steps"))) is not None
                        and float(m.group(1)) >= 0.5
                    ),
                    timeout_s=PERSON_S,
                )
                await wait_until(pilot, lambda: "still" in shown(app, "device"), timeout_s=PERSON_S)
                await pilot.press("n")
            await wait_until(pilot, lambda: _phase(app) is Phase.SUCCESS, timeout_s=PERSON_S)
            assert shown(app, "steps").count("✓ done") == 3
            await wait_until(pilot, lambda: "gyro scale" in shown(app, "result"))

    run(scenario())
