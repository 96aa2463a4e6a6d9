"""A ground station that writes NaN or an infinity to a calibration parameter of a running bridge
is refused: PARAM_VALUE echoes the value in force, a STATUSTEXT says why, and the attitude keeps
streaming finite numbers (before, a NaN gyro bias froze ATTITUDE at 0, 0, 0 while SYS_STATUS
reported a healthy link)."""

from __future__ import annotations

import math
from pathlib import Path

from bridge_harness import Received, simulated_bridge

CALIBRATION_PARAMS = ("INS_GYROFFS_X", "INS_ACCSCAL_Y", "COMPASS_DIA_Z")


def test_non_finite_calibration_writes_are_refused_and_the_attitude_stays_finite(
    tmp_path: Path,
) -> None:
    sim, listener, bridge = simulated_bridge(tmp_path)
    try:
        listener.collect_until("an ATTITUDE", lambda got: len(got.of("ATTITUDE")) >= 5)
        before = {
            name: bridge.pipeline.control.store.parameter_table(bridge.pipeline.settings).value(
                name
            )
            for name in CALIBRATION_PARAMS
        }
        for name in CALIBRATION_PARAMS:
            for value in (math.nan, math.inf, -math.inf):
                listener.conn.mav.param_set_send(
                    1,
                    1,
                    name.encode(),
                    value,
                    9,  # MAV_PARAM_TYPE_REAL32
                )

                def answered(got: Received, name: str = name) -> bool:
                    # The echo goes first and the STATUSTEXT after it: wait for both.
                    echoed = any(m.param_id == name for m in got.of("PARAM_VALUE"))
                    return echoed and any(name in text for text in got.texts())

                got = listener.collect_until(f"{name} echoed and explained", answered)
                (echo,) = [m for m in got.of("PARAM_VALUE") if m.param_id == name]
                assert echo.param_value == before[name]  # the value in force, unchanged
                assert any(name in text for text in got.texts()), got.texts()
        later = listener.collect_until("more ATTITUDE", lambda got: len(got.of("ATTITUDE")) >= 20)
        for msg in later.of("ATTITUDE"):
            values = (msg.roll, msg.pitch, msg.yaw, msg.rollspeed, msg.pitchspeed, msg.yawspeed)
            assert all(math.isfinite(v) for v in values)
        assert bridge.pipeline.settings.calibration.problems() == []
        assert bridge.pipeline.calibrator.calibration.is_identity()
    finally:
        bridge.stop()
        listener.close()
        sim.stop()
