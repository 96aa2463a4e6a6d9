"""A simulated operator wired to a scripted bridge over real UDP on 127.0.0.1, and the clock.

``ScriptedBridge`` sends exactly what ArduPilot's calibration protocol (and the bridge, which
follows it) sends: HEARTBEAT with system_status CALIBRATING, STATUSTEXT prompts (chunked when
longer than 50 characters, as MAVLink 2 does), COMMAND_LONG MAV_CMD_ACCELCAL_VEHICLE_POS,
MAG_CAL_PROGRESS and MAG_CAL_REPORT. Simulated time advances only when the test says so, after
the operator has read what was sent, so each request lands at a known simulated time.
"""

from __future__ import annotations

import time
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as apm

from bridge.mavlink import mavutil
from bridge.mavlink.connection import read_pending
from bridge.sim.operator import OperatorEvent, OperatorSettings, SimOperator
from bridge.sim.operator_prompts import STATUSTEXT_CHUNK
from bridge.sim.person import SimulatedPerson
from bridge.sim.poses import ControllableMotion
from bridge.sim.scenarios import create_scenario

WAIT_S = 10.0
"""Wall-clock bound on waiting for the operator (never reached unless something is broken)."""
SAMPLE_S = 0.005


class Rig:
    """Motion + person + operator (listening on a free port) + the scripted bridge."""

    def __init__(self, seed: int = 1, scenario: str = "handheld", **settings: Any) -> None:
        self.base = create_scenario(scenario, seed=0)
        self.motion = ControllableMotion(create_scenario(scenario, seed=0))
        self.person = SimulatedPerson(self.motion, seed=seed)
        self.operator = SimOperator(self.person, OperatorSettings(port=0, **settings))
        self.operator.start()
        self.bridge = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{self.operator.port}",
            source_system=1,
            source_component=1,
            dialect="ardupilotmega",
        )
        self.sent = 0
        self.received: list[Any] = []

    def close(self) -> None:
        self.operator.stop()
        self.bridge.close()

    # --- simulated time -------------------------------------------------------------------

    def advance(self, t_s: float, every_s: float | None = None, call: Any = None) -> None:
        """Sample the motion up to ``t_s`` as the simulator does; ``call()`` each ``every_s``."""
        t = self.motion.now_s
        next_call = t + every_s if every_s else None
        while t < t_s:
            t = min(t + SAMPLE_S, t_s)
            self.motion.truth(t)
            if next_call is not None and t >= next_call - 1e-12:
                next_call += every_s
                call()

    # --- the bridge's side ----------------------------------------------------------------

    def _sent(self, count: int = 1) -> None:
        """Wait until the operator has read everything sent so far."""
        self.sent += count
        deadline = time.monotonic() + WAIT_S
        while self.operator.stats().messages < self.sent:
            if time.monotonic() > deadline:
                raise AssertionError(f"the operator read {self.operator.stats().messages} of "
                                     f"{self.sent} messages")  # fmt: skip
            time.sleep(0.001)

    def heartbeat(self, calibrating: bool) -> None:
        status = apm.MAV_STATE_CALIBRATING if calibrating else apm.MAV_STATE_STANDBY
        self.bridge.mav.heartbeat_send(
            apm.MAV_TYPE_GENERIC, apm.MAV_AUTOPILOT_GENERIC, 0, 0, status
        )
        self._sent()

    def text(self, text: str, text_id: int = 0) -> None:
        """STATUSTEXT, in chunks of 50 characters under ``text_id`` when it is longer."""
        data = text.encode()
        if len(data) <= STATUSTEXT_CHUNK and not text_id:
            self.bridge.mav.statustext_send(apm.MAV_SEVERITY_CRITICAL, data)
            self._sent()
            return
        chunks = [data[i : i + STATUSTEXT_CHUNK] for i in range(0, len(data), STATUSTEXT_CHUNK)]
        for seq, chunk in enumerate(chunks):
            self.bridge.mav.statustext_send(apm.MAV_SEVERITY_CRITICAL, chunk, text_id, seq)
        self._sent(len(chunks))

    def vehicle_pos(self, position: int) -> None:
        self.bridge.mav.command_long_send(
            255, 190, apm.MAV_CMD_ACCELCAL_VEHICLE_POS, 0, position, 0, 0, 0, 0, 0, 0
        )
        self._sent()

    def mag_cal_progress(self, pct: int = 0) -> None:
        self.bridge.mav.mag_cal_progress_send(
            0, 1, apm.MAG_CAL_RUNNING_STEP_TWO, 1, pct, [0] * 10, 0.0, 0.0, 0.0
        )
        self._sent()

    def mag_cal_report(self, autosaved: bool) -> None:
        self.bridge.mav.mag_cal_report_send(
            0, 1, apm.MAG_CAL_SUCCESS, int(autosaved), 3.2, 10, 20, 30, 1, 1, 1, 0, 0, 0
        )
        self._sent()

    def raw(self, data: bytes) -> None:
        self.bridge.port.sendto(data, ("127.0.0.1", self.operator.port))
        self._sent(0)

    # --- what the operator sends and does -------------------------------------------------

    def receive(self, kind: str, count: int = 1) -> list[Any]:
        """Wait for ``count`` messages of ``kind`` from the operator (all are kept)."""
        deadline = time.monotonic() + WAIT_S
        while True:
            self.received += read_pending(self.bridge).messages
            found = [m for m in self.received if m.get_type() == kind]
            if len(found) >= count or time.monotonic() > deadline:
                return found
            time.sleep(0.002)

    def events(self, what: str) -> list[OperatorEvent]:
        return [e for e in self.operator.events() if e.what == what]

    def wait_events(self, what: str, count: int = 1) -> list[OperatorEvent]:
        self.operator.wait_for(lambda ev: sum(e.what == what for e in ev) >= count, WAIT_S)
        return self.events(what)
