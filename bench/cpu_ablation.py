"""The bridge with the ekf's per-sample work taken out: how much CPU any faster estimator could
save at most, compiled or not.

``python3 bench/cpu_ablation.py run ...`` is ``imu-bridge run ...`` with one change: once the
ekf has initialised from its first sample, ``EkfEstimator.update`` returns at once, so neither
the prediction nor the corrections run. Everything else (decoding, time base, units,
calibration, the pipeline's checks, the snapshot when a message is due, publishing, the loop)
runs as it does for a user. The attitude it sends then stays at the first sample's, so this is a
measurement, never a way to run the bridge. ``bench/cpu.py --ablation`` runs it at 200 Hz and
1 kHz beside the real bridge and prints its CPU without a verdict.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from pathlib import Path

# Run as a script, its folder is first on the path, not the repository root that ``python -m
# bridge.cli`` finds the package in: the same package either way.
sys.path.insert(1, str(Path(__file__).resolve().parents[1]))

from bridge.fusion.ekf import EkfEstimator


def skip_ekf_updates() -> Callable[[], None]:
    """Make every ``EkfEstimator.update`` after the first usable sample a no-op; returns the
    function that puts the real one back."""
    real = EkfEstimator.update

    def initialise_only(
        self: EkfEstimator, gyro: object, accel: object, mag: object | None, dt: float
    ) -> None:
        # The live state's flag, not get_state(): that deep copy would cost more per sample
        # than the update it stands in for.
        if not self._state.initialised:
            real(self, gyro, accel, mag, dt)

    EkfEstimator.update = initialise_only  # type: ignore[method-assign]

    def restore() -> None:
        EkfEstimator.update = real  # type: ignore[method-assign]

    return restore


def main(argv: Sequence[str] | None = None) -> int:
    from bridge.cli import main as bridge_main

    skip_ekf_updates()
    return bridge_main(list(sys.argv[1:] if argv is None else argv))


if __name__ == "__main__":
    raise SystemExit(main())
