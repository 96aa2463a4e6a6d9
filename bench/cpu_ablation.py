"""The bridge with part of its work taken out: how much CPU a faster version of that part could
save at most, compiled or not. These are measurements, never a way to run the bridge.

``python3 bench/cpu_ablation.py KIND run ...`` is ``imu-bridge run ...`` with one change:

- ``ekf``: once the ekf has initialised from its first sample, ``EkfEstimator.update`` returns
  at once, so neither the prediction nor the corrections run. Everything else (decoding, time
  base, units, calibration, the pipeline's checks, the snapshot when a message is due,
  publishing, the loop) runs as it does for a user. The attitude it sends stays at the first
  sample's.
- ``due-only``: a sample that no message goes out with (stamped before the endpoint's quiet
  window ends) is decoded and stamped, and nothing more: no units, calibration, checks,
  estimator update or publishing. The samples a message goes out with take the whole path, the
  estimator stepping over the time of the skipped ones, so corrections, rounds, services and the
  loop's waits cost what they do for a user. What is left is what a compiled path for the
  samples between messages could not save (it would still cost its own microseconds, and the
  decoding here stays in Python).

``bench/cpu.py --ablation`` runs both at 200 Hz and 1 kHz beside the real bridge and prints their
CPU without a verdict.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from pathlib import Path

# Run as a script, its folder is first on the path, not the repository root that ``python -m
# bridge.cli`` finds the package in: the same package either way.
sys.path.insert(1, str(Path(__file__).resolve().parents[1]))

from bridge.fusion.ekf import EkfEstimator
from bridge.pipeline import Pipeline
from bridge.records import RawSample

KINDS = {"ekf": "ekf updates skipped", "due-only": "due samples only"}
"""The kinds of ablation, with the name ``bench/cpu.py``'s report gives each."""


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


def process_due_samples_only() -> Callable[[], None]:
    """Make ``Pipeline._on_sample`` stop after the time stamp for a sample no message goes out
    with; returns the function that puts the real one back."""
    real = Pipeline._on_sample

    def due_only(self: Pipeline, raw: RawSample) -> None:
        timebase = self.timebase
        if self.info is None or raw.time_us is None or self.control.calibrating:
            real(self, raw)
            return
        time_s, dt_s = timebase.stamp(raw.time_us, raw.arrival_s, raw.lost_before)
        skipped_s = getattr(self, "_ablation_skipped_s", 0.0)
        if time_s < self.endpoint.quiet_until_s():
            self._ablation_skipped_s = skipped_s + dt_s  # type: ignore[attr-defined]
            self.stats.samples += 1
            self.stats.last_sample_s = raw.arrival_s
            return
        self._ablation_skipped_s = 0.0  # type: ignore[attr-defined]
        stamped = (time_s, dt_s + skipped_s)
        # The real path stamps the sample again: it gets this stamp, with the skipped time.
        timebase.stamp = lambda *_: stamped  # type: ignore[method-assign]
        try:
            real(self, raw)
        finally:
            del timebase.stamp

    Pipeline._on_sample = due_only  # type: ignore[method-assign]

    def restore() -> None:
        Pipeline._on_sample = real  # type: ignore[method-assign]

    return restore


def main(argv: Sequence[str] | None = None) -> int:
    from bridge.cli import main as bridge_main

    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] not in KINDS:
        raise SystemExit(f"usage: cpu_ablation.py {{{','.join(KINDS)}}} run ...")
    if args[0] == "ekf":
        skip_ekf_updates()
    else:
        process_due_samples_only()
    return bridge_main(args[1:])


if __name__ == "__main__":
    raise SystemExit(main())
