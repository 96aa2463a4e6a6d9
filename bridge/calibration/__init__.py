"""Calibration: the calibration set, its application, and its file."""

from bridge.calibration.model import IDENTITY_CALIBRATION, CalibrationSet, Calibrator

__all__ = ["IDENTITY_CALIBRATION", "CalibrationSet", "Calibrator"]
