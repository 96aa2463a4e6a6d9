"""Calibration: the calibration set and its application, its file, and the routines and
sessions that measure it (``bridge.calibration.sessions``)."""

from bridge.calibration.model import IDENTITY_CALIBRATION, CalibrationSet, Calibrator

__all__ = ["IDENTITY_CALIBRATION", "CalibrationSet", "Calibrator"]
