"""The simulator: scenarios with ground truth and an MPU-9250 + AK8963 model producing raw counts.

    from bridge.sim import SimulatedImu, Mpu9250Model, create_scenario
    imu = SimulatedImu(create_scenario("smr-square"), Mpu9250Model(seed=1), rate_hz=200.0)
    raw, truth = imu.next_sample()

Modules: ``motion`` (truth state, Euler/pose -> truth, S-curve profiles), ``scenarios``
(still, tumble, smr-square, smr-straight), ``earth`` (magnetic field, gravity), ``sensor``
(errors and the counts model), ``device`` (clock, sequence numbers, host commands).

Device simulators put that device at the far end of a pseudo-terminal, so the bridge reads it
through an ordinary serial source: ``arduino`` (``SimulatedArduino``, the imu_bridge firmware's
behaviour in Python) and ``firmware`` (``FirmwareSim``, the real firmware ELF in simavr on a
virtual MPU-9250 fed by the same sensor model).
"""

from bridge.sim.device import SimulatedImu
from bridge.sim.earth import DEFAULT_FIELD, MagneticField
from bridge.sim.motion import TruthState
from bridge.sim.scenarios import SCENARIOS, Scenario, create_scenario
from bridge.sim.sensor import (
    DEFAULT_DEVICE_ERRORS,
    DEFAULT_SIM_INFO,
    PERFECT_DEVICE,
    Mpu9250Model,
    SensorErrors,
)

__all__ = [
    "DEFAULT_DEVICE_ERRORS",
    "DEFAULT_FIELD",
    "DEFAULT_SIM_INFO",
    "PERFECT_DEVICE",
    "SCENARIOS",
    "MagneticField",
    "Mpu9250Model",
    "Scenario",
    "SensorErrors",
    "SimulatedImu",
    "TruthState",
    "create_scenario",
]
