"""The parameters screen in a real (headless) Textual app against the real CLI bridge on the
simulator over loopback UDP: the list, the filter, a write the bridge takes (and saves in its
config file), a value stopped before it is sent, and refusals with the bridge's reason."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from bridge_harness import cli_bridge
from textual.app import App
from textual.widgets import Input, Static
from tui_testkit import free_udp_port, run, screen_text, wait_for, wait_until

from tui.client import MavlinkClient
from tui.param_client import FetchState, WriteState
from tui.param_metadata import load_metadata
from tui.screens.confirm import ConfirmScreen
from tui.screens.parameters import ParametersScreen
from tui.widgets.param_editor import ParamEditScreen
from tui.widgets.param_table import ParamTable

SIZE = (100, 30)
BRIDGE_WAIT_S = 30.0
"""Bound on the bridge's start and on a list: generous for a loaded machine."""
ANSWER_WAIT_S = 10.0


@pytest.fixture(scope="module")
def bridge(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[int, Path]]:
    """The CLI bridge on the simulated device sending to a free port; its files in a folder."""
    folder = tmp_path_factory.mktemp("parameters")
    port = free_udp_port()
    with cli_bridge(folder, port):
        yield port, folder


class ParamsApp(App[None]):
    def __init__(self, client: MavlinkClient) -> None:
        super().__init__()
        self.client = client

    def on_mount(self) -> None:
        self.push_screen(ParametersScreen(self.client))


def screen_of(app: App[None]) -> ParametersScreen:
    for screen in app.screen_stack:
        if isinstance(screen, ParametersScreen):
            return screen
    raise AssertionError(f"no parameters screen in {app.screen_stack}")


async def open_listed(pilot, app: ParamsApp) -> ParametersScreen:
    """Wait for the full list."""
    await wait_until(
        pilot,
        lambda: (
            screen_of(app).params is not None
            and screen_of(app).params.fetch_state is FetchState.COMPLETE
        ),  # type: ignore[union-attr]
        BRIDGE_WAIT_S,
    )
    return screen_of(app)


async def select(pilot, screen: ParametersScreen, name: str) -> None:
    """Filter down to ``name`` and put the cursor on it."""
    table = screen.query_one(ParamTable)
    screen.query_one("#param-filter", Input).value = name
    await wait_until(pilot, lambda: name in table.shown)
    table.focus()
    table.move_cursor(row=table.shown.index(name))
    await pilot.pause()
    assert table.selected == name


async def type_value(pilot, app: App[None], text: str) -> ParamEditScreen:
    await pilot.press("e")
    await wait_until(pilot, lambda: isinstance(app.screen, ParamEditScreen))
    editor = app.screen
    assert isinstance(editor, ParamEditScreen)
    editor.query_one("#edit-value", Input).value = ""
    await pilot.press(*text)
    await pilot.pause()
    return editor


def check_text(editor: ParamEditScreen) -> str:
    return str(editor.query_one("#edit-check", Static).render())


async def write(pilot, app: App[None], text: str) -> None:
    """Type ``text`` as the new value of the selected parameter, Enter, and confirm."""
    await type_value(pilot, app, text)
    await pilot.press("enter")
    await wait_until(pilot, lambda: isinstance(app.screen, ConfirmScreen))
    await pilot.press("y")
    await wait_until(pilot, lambda: isinstance(app.screen, ParametersScreen))


def test_the_list_completes_and_the_filter_narrows_it(bridge) -> None:
    port, _ = bridge

    async def scenario() -> None:
        with MavlinkClient(f"udpin:127.0.0.1:{port}") as client:
            app = ParamsApp(client)
            async with app.run_test(size=SIZE) as pilot:
                screen = await open_listed(pilot, app)
                table = screen.query_one(ParamTable)
                count = len(load_metadata())
                assert screen.params is not None and screen.params.count == count
                await wait_until(pilot, lambda: len(table.shown) == count)
                text = screen_text(app)
                assert f"{count} parameters, all received" in text
                assert "INS_GYROFFS_X" in text and "rad/s" in text and "-0.5..0.5" in text
                # the description of the selected (first) one
                assert "Gyro offset, X axis" in text

                await pilot.press("slash")
                await pilot.press(*"SR_")
                await wait_until(pilot, lambda: len(table.shown) < count)
                assert table.shown and all(name.startswith("SR_") for name in table.shown)
                assert len(table.shown) == 7

                by_text = "board orientation"  # in descriptions, in no name
                screen.query_one("#param-filter", Input).value = by_text
                await wait_until(pilot, lambda: "AHRS_ORIENTATION" in table.shown)
                assert len(table.shown) < count
                assert table.selected == table.shown[0]
                assert "10 ROLL_180_YAW_90" in screen_text(app)  # an enumeration by name

                screen.query_one("#param-filter", Input).value = ""
                await wait_until(pilot, lambda: len(table.shown) == count)
                table.focus()
                fetch = screen.params._fetch
                await pilot.press("R")  # read all again: the same count comes back
                # A new fetch began (on a quick machine it may already be complete here).
                assert screen.params._fetch is not fetch
                await open_listed(pilot, app)
                assert screen.params.count == count and screen.params.received == count
                await pilot.press("escape")
                await wait_until(pilot, lambda: not isinstance(app.screen, ParametersScreen))

    run(scenario())


def test_a_write_in_range_is_confirmed_read_back_and_saved(bridge) -> None:
    port, folder = bridge

    async def scenario() -> None:
        with MavlinkClient(f"udpin:127.0.0.1:{port}") as client:
            app = ParamsApp(client)
            async with app.run_test(size=SIZE) as pilot:
                screen = await open_listed(pilot, app)
                await select(pilot, screen, "EKF_ACC_TAU")
                await write(pilot, app, "0.1")
                await wait_until(
                    pilot,
                    lambda: "accepted by the bridge" in screen.result_text,
                    ANSWER_WAIT_S,
                )
                assert screen.result_text == "EKF_ACC_TAU = 0.1: accepted by the bridge"
                table = screen.query_one(ParamTable)
                assert str(table.get_cell("EKF_ACC_TAU", "value")) == "0.1"

                await pilot.press("r")
                await wait_until(
                    pilot,
                    lambda: screen.result_text == "EKF_ACC_TAU read from the bridge: 0.1",
                    ANSWER_WAIT_S,
                )
        wait_for(lambda: "accel_tau_s = 0.1" in (folder / "config.toml").read_text(), ANSWER_WAIT_S)

    run(scenario())


def test_a_value_out_of_range_is_stopped_before_it_is_sent(bridge) -> None:
    port, _ = bridge

    async def scenario() -> None:
        with MavlinkClient(f"udpin:127.0.0.1:{port}") as client:
            app = ParamsApp(client)
            async with app.run_test(size=SIZE) as pilot:
                screen = await open_listed(pilot, app)
                await select(pilot, screen, "EKF_ACC_TAU")
                editor = await type_value(pilot, app, "1000")
                assert check_text(editor) == "Cannot send: EKF_ACC_TAU must be at most 100 s"
                await pilot.press("enter")
                await pilot.pause()
                assert app.screen is editor  # Enter does nothing with a bad value
                await pilot.press("escape")
                await wait_until(pilot, lambda: app.screen is screen)

                await select(pilot, screen, "AHRS_ORIENTATION")
                editor = await type_value(pilot, app, "1.5")
                assert "takes whole numbers" in check_text(editor)
                editor.query_one("#edit-value", Input).value = "roll_180"
                await pilot.pause()
                assert check_text(editor) == "OK: 8 ROLL_180"
                await pilot.press("escape")
                await wait_until(pilot, lambda: app.screen is screen)
                assert screen.params is not None and screen.params.writes == {}

    run(scenario())


def test_a_write_the_bridge_refuses_shows_its_reason(bridge) -> None:
    port, _ = bridge

    async def scenario() -> None:
        with MavlinkClient(f"udpin:127.0.0.1:{port}") as client:
            app = ParamsApp(client)
            async with app.run_test(size=SIZE) as pilot:
                screen = await open_listed(pilot, app)
                # The metadata allows -300..150 degC; the bridge refuses below absolute zero.
                await select(pilot, screen, "INS_GYR1_CALTEMP")
                await write(pilot, app, "-280")
                params = screen.params
                assert params is not None
                await wait_until(
                    pilot, lambda: params.writes["INS_GYR1_CALTEMP"].done, ANSWER_WAIT_S
                )
                status = params.writes["INS_GYR1_CALTEMP"]
                assert status.state is WriteState.REFUSED and status.echoed == -300.0
                assert "below absolute zero" in screen.result_text
                assert screen.result_text.startswith(
                    "INS_GYR1_CALTEMP = -280 refused by the bridge: "
                )
                assert screen.result_text.endswith("It stays -300.")
                assert "below absolute zero" in screen_text(app)

                # a name the bridge does not have, straight through the client
                assert params.write("NO_SUCH_PARAM", 1.0) is None
                await wait_until(pilot, lambda: params.writes["NO_SUCH_PARAM"].done, ANSWER_WAIT_S)
                unknown = params.writes["NO_SUCH_PARAM"]
                assert unknown.state is WriteState.REFUSED
                assert unknown.reason == "Unknown parameter NO_SUCH_PARAM"

    run(scenario())
