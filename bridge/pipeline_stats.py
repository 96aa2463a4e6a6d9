"""The pipeline's own counters (``Pipeline.stats``), which its health checks, the status line
and the run report read."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class PipelineStats:
    samples: int = 0
    samples_before_info: int = 0
    mag_samples: int = 0
    disconnects: int = 0
    resets: int = 0
    device_texts: int = 0
    silences: int = 0
    """The device went silent while connected (no sample for ``link_timeout_s``)."""
    samples_invalid: int = 0
    """Samples not used because calibration left them non-finite."""
    estimate_resets: int = 0
    """Estimator resets because its output became non-finite."""
    started_s: float = 0.0
    last_sample_s: float = -math.inf
