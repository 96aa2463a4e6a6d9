"""The bridge's settings tree: one frozen dataclass per stage, gathered in ``PipelineSettings``.

Each stage owns its settings type (``UnitsSettings``, ``TimebaseSettings``, ``EndpointSettings``,
``EkfSettings``, ``Report2015Settings``); this module only gathers them, so the config file
(``bridge.config``), the MAVLink parameters (``bridge.parameters``) and the CLI all work on the
same tree. Both estimators' settings are kept, whichever one runs, so switching estimator keeps
each one's tuning.
"""

from __future__ import annotations

from dataclasses import dataclass

from bridge.calibration.model import IDENTITY_CALIBRATION, CalibrationSet
from bridge.fusion.ekf_settings import DEFAULT_EKF_SETTINGS, EkfSettings
from bridge.fusion.interface import DEFAULT_ESTIMATOR, estimator_names
from bridge.fusion.report2015 import DEFAULT_REPORT2015_SETTINGS, Report2015Settings
from bridge.mavlink.endpoint import DEFAULT_ENDPOINT_SETTINGS, EndpointSettings
from bridge.timebase import DEFAULT_TIMEBASE_SETTINGS, TimebaseSettings
from bridge.units import DEFAULT_UNITS_SETTINGS, UnitsSettings

EstimatorSettings = EkfSettings | Report2015Settings


@dataclass(frozen=True)
class PipelineSettings:
    """Everything the pipeline is built from. Times in s."""

    fmt: str = "auto"
    """Wire format: "auto" (detect), "binary" or "text"."""
    estimator: str = DEFAULT_ESTIMATOR
    """Which estimator runs (``bridge.fusion.interface.ESTIMATORS``)."""
    ekf: EkfSettings = DEFAULT_EKF_SETTINGS
    report2015: Report2015Settings = DEFAULT_REPORT2015_SETTINGS
    units: UnitsSettings = DEFAULT_UNITS_SETTINGS
    timebase: TimebaseSettings = DEFAULT_TIMEBASE_SETTINGS
    endpoint: EndpointSettings = DEFAULT_ENDPOINT_SETTINGS
    calibration: CalibrationSet = IDENTITY_CALIBRATION
    """The calibration in force at start (loaded from the calibration file)."""
    link_timeout_s: float = 0.5
    """No sample for this long: the sensors are reported unhealthy."""
    mag_timeout_s: float = 0.5
    """No fresh magnetometer reading for this long: the compass is reported unhealthy."""
    info_retry_s: float = 0.5
    """How often INFO is requested again while the device has not sent it."""
    info_wait_s: float = 2.0
    """Binary samples before INFO are held back this long; then the text-format ranges are
    assumed (with a warning) so that a firmware which never answers still gives data."""
    health_interval_s: float = 1.0
    """How often link health (and the drop rate over the interval) is handed to the endpoint."""
    read_timeout_s: float = 0.01

    def __post_init__(self) -> None:
        if self.estimator not in estimator_names():
            raise ValueError(
                f"unknown estimator {self.estimator!r}; expected one of: "
                f"{', '.join(estimator_names())}"
            )

    @property
    def estimator_settings(self) -> EstimatorSettings:
        """The settings of the estimator that runs."""
        return self.report2015 if self.estimator == "report2015" else self.ekf


DEFAULT_PIPELINE_SETTINGS = PipelineSettings()
