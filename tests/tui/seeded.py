"""Seeded screens: a bridge's messages built here, fed to a real ``MavlinkClient`` on a clock the
test moves, so a screen shows the same thing on every run (for snapshots and screenshots).

The messages are real MAVLink 2 packets (packed by one pymavlink encoder as system 1 component
1, decoded by another), with the fields and rates the bridge sends; the motion is a seeded,
smooth hand-held wobble whose roll crosses +-180 deg once, so the plots show the unwrapping.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np

from bridge.mavlink import mavutil
from tui.client import MavlinkClient
from tui.settings import ClientSettings

DIALECT = mavutil.mavlink
WALL_EPOCH_S = 1_800_000_000.0
"""The seeded log's time of day (UNIX seconds): 2027-01-15 08:00:00 UTC."""
RATE_HZ = 50.0


class FakeClock:
    """Monotonic seconds that move only when the test says so."""

    def __init__(self, start_s: float = 1000.0) -> None:
        self.start_s = start_s
        self.t = start_s

    def __call__(self) -> float:
        return self.t

    def wall(self) -> float:
        return WALL_EPOCH_S + (self.t - self.start_s)


class Encoder:
    """Packs messages as the bridge (1/1) and decodes them again, as a client receives them."""

    def __init__(self) -> None:
        self._out = DIALECT.MAVLink(None, srcSystem=1, srcComponent=1)
        self._in = DIALECT.MAVLink(None)

    def __call__(self, msg: Any) -> Any:
        decoded = self._in.parse_buffer(msg.pack(self._out))
        assert decoded is not None and len(decoded) == 1
        return decoded[0]


def seeded_client(clock: FakeClock) -> MavlinkClient:
    """A client on the test's clock (started by the app; nothing is sent to it)."""
    return MavlinkClient("udpin:127.0.0.1:0", ClientSettings(), clock=clock, wall_clock=clock.wall)


def _attitude(t: float, rng_phase: np.ndarray) -> tuple[float, float, float]:
    roll = math.radians(170.0 + 20.0 * math.sin(0.6 * t + rng_phase[0]))  # crosses 180
    roll = math.atan2(math.sin(roll), math.cos(roll))
    pitch = math.radians(8.0 * math.sin(0.9 * t + rng_phase[1]))
    yaw = math.radians(40.0 + 25.0 * math.sin(0.3 * t + rng_phase[2]))
    return roll, pitch, yaw


def bridge_messages(seconds: float = 10.0, seed: int = 3) -> Iterator[tuple[float, Any]]:
    """(time since start s, message) of a bridge at its default rates, in time order."""
    rng = np.random.default_rng(seed)
    phase = rng.uniform(0, 2 * math.pi, 3)
    noise = rng.normal(0.0, 1.0, (int(seconds * RATE_HZ) + 1, 9))
    m = DIALECT
    for i in range(int(seconds * RATE_HZ)):
        t = i / RATE_HZ
        ms = int(t * 1000) + 5000
        if i % int(RATE_HZ) == 0:
            yield (
                t,
                m.MAVLink_heartbeat_message(
                    m.MAV_TYPE_GENERIC, m.MAV_AUTOPILOT_GENERIC, 0, 0, m.MAV_STATE_ACTIVE, 3
                ),
            )
            sensors = 0b1000000000000000000111  # gyro, accel, mag, AHRS
            yield (
                t,
                m.MAVLink_sys_status_message(
                    sensors, sensors, sensors, 120, 0, 0, 0, 0, 7, 12, 1, 0, 3
                ),
            )
            yield t, m.MAVLink_named_value_float_message(ms, b"MAG_HDG", math.radians(41.5))
            yield t, m.MAVLink_named_value_int_message(ms, b"EST_FLAGS", 0x03)
        roll, pitch, yaw = _attitude(t, phase)
        rates = (0.1 * math.cos(0.6 * t), 0.05 * math.cos(0.9 * t), 0.02 * math.cos(0.3 * t))
        yield t, m.MAVLink_attitude_message(ms, roll, pitch, yaw, *rates)
        n = noise[i]
        accel = (
            -9.80665 * math.sin(pitch) + 0.05 * n[0],
            9.80665 * math.sin(roll) * math.cos(pitch) + 0.05 * n[1],
            -9.80665 * math.cos(roll) * math.cos(pitch) + 0.05 * n[2],
        )
        gyro = tuple(r + 0.002 * k for r, k in zip(rates, n[3:6], strict=True))
        mag_g = tuple(0.01 * v for v in (18.0 + 0.3 * n[6], 2.0 + 0.3 * n[7], 45.0 + 0.3 * n[8]))
        yield (
            t,
            m.MAVLink_highres_imu_message(
                ms * 1000, *accel, *gyro, *mag_g, 1013.0, 0.0, 0.0, 31.5, 0x1FFF, 0
            ),
        )
        if i % 5 == 0:
            x, y = 0.4 * math.sin(0.2 * t), 0.3 * math.sin(0.15 * t)
            yield t, m.MAVLink_local_position_ned_message(ms, x, y, -0.75, 0.08, 0.045, 0.0)
            q = _quaternion(roll, pitch, yaw)
            cov = [float("nan")] * 21
            for k, value in zip((0, 6, 11), (0.04, 0.04, 0.09), strict=True):
                cov[k] = value
            yield (
                t,
                m.MAVLink_odometry_message(
                    ms * 1000, 1, 8, x, y, -0.75, q, 0.08, 0.045, 0.0, *rates, cov, cov, 0, 0, 100
                ),
            )
        if i == 50:
            yield (
                t,
                m.MAVLink_statustext_message(
                    m.MAV_SEVERITY_INFO, b"imu-bridge 0.1: MPU-9250 at 200 Hz", 0, 0
                ),
            )


def _quaternion(roll: float, pitch: float, yaw: float) -> list[float]:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]


def feed(
    client: MavlinkClient, clock: FakeClock, messages: Iterator[tuple[float, Any]], t0: float
) -> None:
    """Deliver ``messages`` to ``client``, each at ``t0`` + its time on the clock."""
    encode = Encoder()
    for t, msg in messages:
        clock.t = t0 + t
        client.receive([encode(msg)], address=("127.0.0.1", 14555))
