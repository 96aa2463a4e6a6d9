"""The monitor shows the link counters the bridge reports in SYS_STATUS: corrupt device frames
(errors_comm), recent loss (drop_rate_comm), and since start the samples lost to gaps, link
interruptions, device restarts and rejected MAVLink packets (errors_count1..4)."""

from __future__ import annotations

import time

from tui_testkit import WAIT_S, PeerVehicle, free_udp_port, run

from tui.app import MonitorApp
from tui.client import MavlinkClient
from tui.link_counters import LinkCounters
from tui.widgets.format import STYLE_BAD
from tui.widgets.readouts import HealthReadout, link_counter_lines

SIZE = (120, 40)


def _line(text: str, label: str) -> list[str]:
    return next(line for line in text.splitlines() if line.strip().startswith(label)).split()


def test_the_health_panel_shows_every_link_counter_as_it_changes() -> None:
    async def scenario() -> tuple[str, str]:
        port = free_udp_port()
        url = f"udpin:127.0.0.1:{port}"
        with MavlinkClient(url) as client, PeerVehicle(port) as peer:
            app = MonitorApp(url, client)
            async with app.run_test(size=SIZE) as pilot:
                health = app.screen.query_one(HealthReadout)

                async def shown(fragment: str, counts: tuple[int, int, int, int], **kw: int) -> str:
                    """Sent again every 0.1 s until drawn (UDP, the panel's refresh timer)."""
                    deadline = time.monotonic() + WAIT_S
                    while fragment not in health.text:
                        assert time.monotonic() < deadline, f"{fragment!r} never shown"
                        peer.heartbeat()
                        peer.sys_status(kw["errors"], kw["drop"], counts)
                        await pilot.pause(0.1)
                    return health.text

                first = await shown("rejected 5", (12, 2, 1, 5), errors=4, drop=250)
                later = await shown("rejected 9", (40, 3, 1, 9), errors=6, drop=0)
        return first, later

    first, later = run(scenario())
    assert _line(first, "device link") == [
        "device", "link", "frame", "errors", "4", "lost", "samples", "2.50", "%"
    ]  # fmt: skip
    assert _line(first, "since start") == [
        "since", "start", "lost", "12", "interruptions", "2", "restarts", "1"
    ]  # fmt: skip
    assert _line(first, "MAVLink in") == ["MAVLink", "in", "packets", "rejected", "5"]
    assert _line(later, "device link")[4] == "6" and _line(later, "device link")[7] == "0.00"
    assert _line(later, "since start") == [
        "since", "start", "lost", "40", "interruptions", "3", "restarts", "1"
    ]  # fmt: skip


def test_a_count_above_zero_is_in_the_warning_colour() -> None:
    quiet = link_counter_lines(LinkCounters(0, 0.0, 0, 0, 0, 0))
    assert all(
        not (isinstance(part, tuple) and part[1] == STYLE_BAD) for line in quiet for part in line
    )
    busy = link_counter_lines(LinkCounters(1, 0.5, 2, 3, 4, 5))
    flagged = [
        part[0]
        for line in busy
        for part in line
        if isinstance(part, tuple) and part[1] == STYLE_BAD
    ]
    assert flagged == ["1", "0.50 %", "2", "3", "4", "5"]
