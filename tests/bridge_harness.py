"""A bridge running in a thread, fed by the simulated Arduino on a real pty, and a real pymavlink
listener on 127.0.0.1: the pieces the link and command tests share."""

from __future__ import annotations

import socket
import threading
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from bridge.clock import BridgeClock
from bridge.mavlink import mavutil
from bridge.mavlink.endpoint import EndpointSettings
from bridge.pipeline import Pipeline, PipelineSettings
from bridge.sim.arduino import SimArduinoSettings, SimulatedArduino
from bridge.sources.serial_port import SerialSettings, SerialSource


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Received:
    """Messages by type, each as (arrival monotonic s, message)."""

    by_type: dict[str, list] = field(default_factory=lambda: defaultdict(list))

    def of(self, name: str) -> list:
        return [m for _, m in self.by_type.get(name, [])]

    def texts(self) -> list[str]:
        return [m.text for m in self.of("STATUSTEXT")]


class Listener:
    """A ground station on 127.0.0.1 that reads everything (never recv_match by type)."""

    def __init__(self) -> None:
        self.port = free_udp_port()
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.port}", source_system=255)

    def collect(self, seconds: float) -> Received:
        got = Received()
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            if msg is not None and msg.get_type() != "BAD_DATA":
                got.by_type[msg.get_type()].append((time.monotonic(), msg))
        return got

    def close(self) -> None:
        self.conn.close()


class RunningBridge:
    """Pipeline.run() in a background thread; stop() ends it within a second."""

    def __init__(self, pipeline: Pipeline) -> None:
        self.pipeline = pipeline
        self.stop_event = threading.Event()
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._run, name="bridge", daemon=True)

    def _run(self) -> None:
        try:
            self.pipeline.run(stop=self.stop_event)
        except BaseException as exc:  # surfaced by stop()
            self.error = exc

    def start(self) -> RunningBridge:
        self.thread.start()
        return self

    def stop(self) -> None:
        self.stop_event.set()
        self.thread.join(timeout=5)
        assert not self.thread.is_alive(), "bridge did not stop"
        if self.error is not None:
            raise self.error


def simulated_bridge(
    tmp_path: Path, scenario: str = "still", fmt: str = "binary", extra_outputs: tuple = ()
) -> tuple[SimulatedArduino, Listener, RunningBridge]:
    clock = BridgeClock()
    link = tmp_path / "imu-sim"
    sim = SimulatedArduino(
        SimArduinoSettings(scenario=scenario, fmt=fmt, link_path=str(link)), clock=clock
    )
    sim.start()
    listener = Listener()
    outputs = (f"udpout:127.0.0.1:{listener.port}", *extra_outputs)
    settings = PipelineSettings(endpoint=EndpointSettings(outputs=outputs))
    source = SerialSource(SerialSettings(port=str(link)))
    bridge = RunningBridge(Pipeline(source, settings, clock=clock)).start()
    return sim, listener, bridge
