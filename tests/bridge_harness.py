"""A bridge running in a thread, fed by the simulated Arduino on a real pty, and a real pymavlink
listener on 127.0.0.1: the pieces the link and command tests share.

Tests wait for what must arrive (``Listener.collect_until``) rather than listening for a fixed
time and counting: a loaded machine delivers the same messages, later.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bridge.clock import BridgeClock
from bridge.mavlink import mavutil
from bridge.mavlink.endpoint import EndpointSettings
from bridge.pipeline import Pipeline
from bridge.records import Estimate
from bridge.settings import PipelineSettings
from bridge.sim.arduino import SimulatedArduino
from bridge.source_factory import SourceSettings, open_source

REPO = Path(__file__).resolve().parents[1]
BROAD = REPO.parent / "shared" / "data" / "broad"
"""The BROAD trials beside the checkout, as bench/README.md describes (tests skip without)."""
TIMEOUT_S = 30.0
"""Bound on any wait for the bridge, in wall-clock seconds: far longer than a loaded machine
needs, so it only ends a test that hangs."""


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Received:
    """Messages by type, each as (arrival monotonic s, message), and all of them in arrival
    order (``in_order``: UDP on the loopback keeps the order the bridge sent them in)."""

    by_type: dict[str, list] = field(default_factory=lambda: defaultdict(list))
    in_order: list = field(default_factory=list)

    def add(self, msg) -> None:
        self.by_type[msg.get_type()].append((time.monotonic(), msg))
        self.in_order.append(msg)

    def of(self, name: str) -> list:
        return [m for _, m in self.by_type.get(name, [])]

    def texts(self) -> list[str]:
        return [m.text for m in self.of("STATUSTEXT")]

    def after(self, check: Callable[[object], bool]) -> Received:
        """The messages after the first one ``check`` accepts (none if there is none)."""
        later = Received()
        found = False
        for msg in self.in_order:
            if found:
                later.add(msg)
            found = found or check(msg)
        return later

    def after_text(self, fragment: str) -> Received:
        """The messages after the first STATUSTEXT containing ``fragment``."""
        return self.after(lambda m: m.get_type() == "STATUSTEXT" and fragment in m.text)


class Listener:
    """A ground station on 127.0.0.1 that reads everything (never recv_match by type)."""

    def __init__(self) -> None:
        self.port = free_udp_port()
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.port}", source_system=255)

    def collect(self, seconds: float) -> Received:
        """Everything that arrives within ``seconds`` (wall clock)."""
        got = Received()
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            if msg is not None and msg.get_type() != "BAD_DATA":
                got.add(msg)
        return got

    def collect_until(
        self, what: str, done: Callable[[Received], bool], timeout_s: float = TIMEOUT_S
    ) -> Received:
        """Everything that arrives until ``done`` holds for it; AssertionError naming ``what``
        after ``timeout_s``."""
        got = Received()
        end = time.monotonic() + timeout_s
        next_check = 0.0
        while True:
            now = time.monotonic()
            if now >= next_check:  # ``done`` may scan everything: not after every message
                if done(got):
                    return got
                if now > end:
                    counts = {name: len(items) for name, items in got.by_type.items()}
                    raise AssertionError(f"never {what} in {timeout_s} s; got {counts}")
                next_check = now + 0.02
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            if msg is not None and msg.get_type() != "BAD_DATA":
                got.add(msg)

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
    opened = open_source(
        SourceSettings(
            sim="python",
            sim_scenario=scenario,
            sim_format=fmt,
            sim_link_path=str(tmp_path / "imu-sim"),
        ),
        clock,
    )
    sim = opened.simulator
    assert isinstance(sim, SimulatedArduino)
    listener = Listener()
    outputs = (f"udpout:127.0.0.1:{listener.port}", *extra_outputs)
    settings = PipelineSettings(endpoint=EndpointSettings(outputs=outputs))
    bridge = RunningBridge(Pipeline(opened.source, settings, clock=clock)).start()
    return sim, listener, bridge


def cli_bridge_command(folder: Path, port: int, *extra: str) -> list[str]:
    """``imu-bridge run --sim`` as a user starts it, on the never-calibrated simulated device (no
    first-start calibration), its config (empty unless there) and calibration files in
    ``folder``, sending to 127.0.0.1:``port``, with ``extra`` arguments."""
    config = folder / "config.toml"
    if not config.exists():
        config.write_text("")
    return [
        sys.executable,
        "-m",
        "bridge.cli",
        "run",
        "--sim",
        "--no-first-calibration",
        "--config",
        str(config),
        "--calibration",
        str(folder / "calibration.toml"),
        "--out",
        f"udpout:127.0.0.1:{port}",
        "--quiet",
        *extra,
    ]


@contextmanager
def cli_bridge(folder: Path, port: int, *extra: str) -> Iterator[subprocess.Popen[str]]:
    """The bridge of ``cli_bridge_command``, stopped at the end, which must be clean (its
    stderr otherwise)."""
    cmd = cli_bridge_command(folder, port, *extra)
    proc = subprocess.Popen(cmd, cwd=REPO, env=os.environ.copy(), stderr=subprocess.PIPE, text=True)
    try:
        yield proc
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=20)
        assert proc.returncode in (0, -15), err


def raised_within(seconds: float, action: Callable[[], object]) -> BaseException | None:
    """Run ``action`` in a thread; the exception it raised (None if none), failing the test if
    it is still blocked after ``seconds`` (a FIFO opened or read without O_NONBLOCK)."""
    found: list[BaseException] = []

    def run() -> None:
        try:
            action()
        except BaseException as exc:
            found.append(exc)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(seconds)
    assert not thread.is_alive(), "blocked (a FIFO waited on?)"
    return found[0] if found else None


def estimate_is_finite(estimate: Estimate) -> bool:
    """The slow, obvious reference for ``Estimator.outputs_finite`` and the estimate guard:
    the attitude, rates, velocity and position of ``estimate`` are all finite."""
    return bool(
        np.isfinite(estimate.quaternion).all()
        and np.isfinite(estimate.euler_rad).all()
        and np.isfinite(estimate.rates_rads).all()
        and np.isfinite(estimate.velocity_mps).all()
        and np.isfinite(estimate.position_m).all()
    )
