"""``imu-bridge tui --sim``: the bridge it starts sends to the address the TUI listens on."""

from __future__ import annotations

import os
import subprocess
import time

import pytest
from bridge_harness import free_udp_port

from bridge.cli_tui import bridge_command
from bridge.mavlink import mavutil


def test_the_simulated_bridge_sends_where_the_tui_listens(tmp_path) -> None:
    port = free_udp_port()
    url = f"udpin:127.0.0.1:{port}"
    listener = mavutil.mavlink_connection(url, source_system=255, source_component=190)
    command = bridge_command(url, ["--no-first-calibration", "--calibration", str(tmp_path / "c")])
    bridge = subprocess.Popen(command, stderr=subprocess.PIPE, text=True, env=os.environ.copy())
    try:
        deadline = time.monotonic() + 60.0
        kinds: set[str] = set()
        while not {"HEARTBEAT", "ATTITUDE"} <= kinds:
            assert time.monotonic() < deadline, f"only {sorted(kinds)} arrived"
            msg = listener.recv_match(blocking=True, timeout=0.5)
            if msg is not None:
                kinds.add(msg.get_type())
    finally:
        bridge.terminate()
        _, err = bridge.communicate(timeout=20)
        listener.close()
    assert bridge.returncode in (0, -15), err


@pytest.mark.parametrize("url", ["udpout:127.0.0.1:14550", "tcp:127.0.0.1:5760", "udpin:14550"])
def test_sim_needs_a_udpin_address_to_send_to(url: str) -> None:
    with pytest.raises(ValueError, match="udpin:HOST:PORT"):
        bridge_command(url, [])
