"""The real firmware in simavr: imu_bridge.elf runs unmodified against a virtual MPU-9250.

``firmware/sim/build/imu_sim`` (built by ``make -C firmware/sim``) runs the firmware ELF on a
simulated ATmega328P, puts its UART0 on a pseudo-terminal and answers its I2C traffic with a
register-level MPU-9250 + AK8963. The readings come from this module: for every sample the
virtual MPU-9250 will produce, the harness asks (time, dt, magnetometer due, ranges) and the
same scenario and sensor model the built-in simulator uses (``bridge.sim``) answer with raw
counts. The bridge then opens ``port`` with an ordinary ``SerialSource``, as it would a Nano.

- ``HarnessProcess`` (``bridge.sim.harness``) runs the harness for any ELF and any ``provider``
  (the harness's own tests use a test firmware and deterministic values).
- ``FirmwareSim`` is the launcher ``imu-bridge run --sim firmware`` uses, with the same shape as
  ``SimulatedArduino``: ``start()``, ``port``, ``stop()``, ``truth_sink(t_wall, truth)``.

Time: everything the harness does happens in simulated time (the MCU's cycle count), so what
the firmware sees and sends does not depend on how fast the machine is. ``realtime=True`` (the
default: a demo a person watches) paces simulated time to the clock: it never runs ahead of it;
a slow machine (or provider) makes it fall behind, and it catches up, or past 0.25 s behind
stops trying (``ANCHOR``; counted in ``HarnessCounters.re_anchors``). ``realtime=False`` runs in
lock-step with its consumers instead: as fast as the machine allows, waiting for a late provider
and for a host that leaves more than 4 KiB of output unread, so nothing is lost at any speed.

Sample instants are stamped on the device's own clock: the truth of sample k is stamped
``epoch + t_k`` on ``clock``, where ``t_k`` is its data-ready in simulated time (what the
firmware's ``micros()`` measures, up to its interrupt latency) and ``epoch`` the clock's reading
at simulated time 0 (``START``). The stamps never jump, so they stay on the device's timeline
(and on the bridge's, which follows that timeline) however often the pacing falls behind. Paced,
a stamp is never more than one 0.3 ms pacing step ahead of the moment the sample's bytes can
reach a host (the harness never runs ahead of real time, and only ever falls behind); when the
simulation runs slower than real time the stamps fall behind ``clock`` by that much, as the
device's ``micros()`` does (a bridge that first heard the device then stamps its messages that
much later than the truth: its clock mapping allows the device clock only 0.2 %/s of drift).
Unpaced they run ahead of it. If the provider is late the harness
waits for it (simulated time stands still); after ``data_timeout_s`` without a record it gives up
and exits.

Finding the files: ``bridge.sim.firmware_build`` (a checkout, or the sources installed with the
package and built by ``imu-bridge firmware build``).
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

from bridge import rotations
from bridge.records import RawSample
from bridge.sim.firmware_build import check_built, firmware_paths
from bridge.sim.harness import (
    NACK_MAG,
    NACK_MPU,
    FedSample,
    HarnessProcess,
    HarnessSettings,
    SensorRequest,
)
from bridge.sim.motion import TruthState
from bridge.sim.scenarios import Scenario, create_scenario
from bridge.sim.sensor import DEFAULT_DEVICE_ERRORS, DEFAULT_SIM_INFO, Mpu9250Model, SensorErrors
from bridge.sources.base import SourceError


@dataclass(frozen=True)
class FirmwareSimSettings:
    """The firmware simulation as ``imu-bridge run --sim firmware`` uses it.

    ``scenario`` and ``seed`` as for the built-in simulator (same motion, same sensor model, same
    noise for the same seed). ``realtime``: paced to the clock (the default, for a person or a
    ground station watching) or lock-step, as fast as the machine and the host allow (see the
    module docstring). ``repo_dir``: the checkout (see the module docstring);
    ``firmware_elf``/``harness`` override the built files. ``history``: how many fed samples
    ``fed_samples()`` keeps (for tests and benchmarks).
    """

    scenario: str = "tumble"
    seed: int = 0
    realtime: bool = True
    link_path: str | None = None
    reset_on_open: bool = True
    repo_dir: str | None = None
    firmware_elf: str | None = None
    harness: str | None = None
    errors: SensorErrors = DEFAULT_DEVICE_ERRORS
    board_orientation: str | int = rotations.DEFAULT_BOARD_ORIENTATION
    duration_s: float | None = None
    data_timeout_s: float = 10.0
    history: int = 10000


DEFAULT_FIRMWARE_SIM = FirmwareSimSettings()


class ModelProvider:
    """Answers harness requests from a scenario and an ``Mpu9250Model``: the same chain of
    motion and sensor errors as ``SimulatedImu``, sampled at the instants the firmware's
    configuration makes the virtual MPU-9250 produce."""

    def __init__(self, scenario: Scenario, model: Mpu9250Model) -> None:
        self._scenario = scenario
        self._model = model
        self._ranges = (model.info.gyro_fs_code, model.info.accel_fs_code, model.info.dlpf_cfg)

    @property
    def model(self) -> Mpu9250Model:
        return self._model

    def __call__(self, req: SensorRequest) -> tuple[RawSample, TruthState]:
        ranges = (req.gyro_fs_code, req.accel_fs_code, req.dlpf_cfg)
        if ranges != self._ranges:
            self._model.set_ranges(*ranges)
            self._ranges = ranges
        truth = self._scenario.truth(req.time_s)
        raw = self._model.sample(truth, req.dt_s, req.mag_ticks > 0)
        return raw, truth


class FirmwareSim:
    """``start()`` it, open ``port`` with a ``SerialSource``, ``stop()`` it.

    ``truth_sink(t_wall, truth)`` is called from the feeder thread for every sample the virtual
    MPU-9250 produced, with ``t_wall`` its data-ready instant on the device's clock, mapped to
    ``clock`` at simulated time 0 (see the module docstring).
    """

    def __init__(
        self,
        settings: FirmwareSimSettings = DEFAULT_FIRMWARE_SIM,
        truth_sink: Callable[[float, TruthState], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
        scenario: Scenario | None = None,
    ) -> None:
        """``scenario``: the motion to simulate, when not the named ``settings.scenario``."""
        self._settings = settings
        self._scenario = scenario
        self._truth_sink = truth_sink
        self._clock = clock
        self._history: collections.deque[FedSample] = collections.deque(maxlen=settings.history)
        self._history_lock = threading.Lock()
        self._harness: HarnessProcess | None = None
        self._provider: ModelProvider | None = None

    @property
    def settings(self) -> FirmwareSimSettings:
        return self._settings

    @property
    def port(self) -> str:
        return self._harness.port if self._harness is not None else ""

    @property
    def running(self) -> bool:
        return self._harness is not None and self._harness.running

    @property
    def harness(self) -> HarnessProcess:
        if self._harness is None:
            raise SourceError("the firmware simulation is not started")
        return self._harness

    @property
    def model(self) -> Mpu9250Model:
        if self._provider is None:
            raise SourceError("the firmware simulation is not started")
        return self._provider.model

    def start(self) -> None:
        """Locate the built harness and firmware, start them; SourceError saying how to build
        them when they are missing."""
        if self._harness is not None:
            raise SourceError("the firmware simulation is already started")
        s = self._settings
        if s.harness and s.firmware_elf:
            harness, elf = Path(s.harness), Path(s.firmware_elf)
        else:
            paths = firmware_paths(s.repo_dir)
            elf = Path(s.firmware_elf) if s.firmware_elf else paths.firmware_elf
            harness = Path(s.harness) if s.harness else paths.harness
            if s.harness:
                paths = replace(paths, sim_build=harness.parent)
            check_built(paths, elf)
        info = DEFAULT_SIM_INFO
        model = Mpu9250Model(
            errors=s.errors, info=info, board_orientation=s.board_orientation, seed=s.seed
        )
        scenario = self._scenario or create_scenario(s.scenario, s.seed)
        self._provider = ModelProvider(scenario, model)
        self._harness = HarnessProcess(
            HarnessSettings(
                harness=str(harness),
                firmware_elf=str(elf),
                realtime=s.realtime,
                reset_on_open=s.reset_on_open,
                link_path=s.link_path,
                who_am_i=info.who_am_i,
                asa=info.asa,
                duration_s=s.duration_s,
                data_timeout_s=s.data_timeout_s,
            ),
            self._provider,
            on_use=self._used,
            clock=self._clock,
        )
        try:
            self._harness.start()
        except SourceError:
            self._harness = None
            raise

    def stop(self) -> None:
        harness, self._harness = self._harness, None
        if harness is not None:
            harness.stop()

    def set_fault(self, mpu: bool = True, mag: bool = True) -> None:
        """Make the MPU-9250 and/or the AK8963 stop answering; ``set_fault(False, False)`` heals."""
        self.harness.set_fault((NACK_MPU if mpu else 0) | (NACK_MAG if mag else 0))

    def reset_mcu(self) -> None:
        self.harness.reset_mcu()

    def fed_samples(self) -> list[FedSample]:
        """The most recent samples the firmware could read, oldest first."""
        with self._history_lock:
            return list(self._history)

    def __enter__(self) -> FirmwareSim:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _used(self, fed: FedSample) -> None:
        with self._history_lock:
            self._history.append(fed)
        if self._truth_sink is not None and fed.truth is not None:
            self._truth_sink(fed.t_wall_s, fed.truth)
