"""Attitude, heading and position estimators behind one interface (see ``interface``)."""

from bridge.fusion.interface import (
    DEFAULT_ESTIMATOR,
    Estimator,
    create_estimator,
    estimator_names,
)

__all__ = ["DEFAULT_ESTIMATOR", "Estimator", "create_estimator", "estimator_names"]
