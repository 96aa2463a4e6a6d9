"""Magnetic-disturbance detection for the ``ekf``: the field's norm and dip angle against
references learned online.

A disturbed field is rejected. A disturbance that stays steady for ``mag_new_reference_s`` while
the device turns becomes the new reference (a field that keeps its norm and dip while turning is
not a magnet that moves with the device). After a disturbance the field must look normal for
``mag_min_undisturbed_s`` before it is used again, and then the compass is trusted more for
``mag_recovery_s`` to pull the heading back.
"""

from __future__ import annotations

import math

from bridge.fusion.ekf_settings import EkfSettings


class FieldReference:
    """The learned field norm (any unit) and dip angle (rad, positive down), and whether the
    field is disturbed now."""

    def __init__(self, settings: EkfSettings) -> None:
        self._settings = settings
        self._norm_ref = math.nan
        self._dip_ref = math.nan
        self._ref_age = 0.0
        self._disturbed_time = 0.0
        self._undisturbed_time = 0.0
        self._candidate: tuple[float, float] | None = None
        self._recovery_left = 0.0
        self.disturbed = False

    def restart_settling(self) -> None:
        """The dip seen so far came with a wrong tilt: let the references follow the field
        quickly again, as at start."""
        self._ref_age = 0.0

    def noise_factor(self, t: float) -> float:
        """Factor on the compass noise for an update covering ``t`` s: below 1 while
        recovering from a disturbance."""
        if self._recovery_left > 0.0:
            self._recovery_left -= t
            return self._settings.mag_recovery_factor
        return 1.0

    def check(self, norm: float, dip: float, t: float, turning: bool) -> bool:
        """Is a field of this ``norm`` and ``dip`` (mean over ``t`` s) fit to correct heading?
        ``turning``: the device turns faster than ``mag_new_reference_min_rate_rads``."""
        s = self._settings
        if math.isnan(self._norm_ref):
            self._norm_ref, self._dip_ref = norm, dip
            self._ref_age = 0.0
            return True
        if self._ref_age < s.mag_reference_settle_s:
            # A young reference follows the field quickly: the dip seen at start depends on a
            # tilt estimate that may still be settling.
            self._ref_age += t
            a = t / (1.0 + t)
            self._norm_ref += a * (norm - self._norm_ref)
            self._dip_ref += a * (dip - self._dip_ref)
            return True
        ok = (
            abs(norm - self._norm_ref) <= s.mag_norm_tolerance * self._norm_ref
            and abs(dip - self._dip_ref) <= s.mag_dip_tolerance_rad
        )
        if ok:
            self._disturbed_time = 0.0
            self._candidate = None
            if self.disturbed:
                # Passing through the normal band is not enough: it must stay there a while.
                self._undisturbed_time += t
                if self._undisturbed_time < s.mag_min_undisturbed_s:
                    return False
                self.disturbed = False
                self._recovery_left = s.mag_recovery_s
            a = t / (s.mag_reference_tau_s + t)
            self._norm_ref += a * (norm - self._norm_ref)
            self._dip_ref += a * (dip - self._dip_ref)
            return True
        self._undisturbed_time = 0.0
        # Disturbed: is it a new steady field?
        self.disturbed = True
        cand = self._candidate
        steady = (
            cand is not None
            and abs(norm - cand[0]) <= 0.5 * s.mag_norm_tolerance * cand[0]
            and abs(dip - cand[1]) <= 0.5 * s.mag_dip_tolerance_rad
        )
        if not steady:
            self._candidate = (norm, dip)
            self._disturbed_time = 0.0
        else:
            if turning:
                self._disturbed_time += t
            if self._disturbed_time >= s.mag_new_reference_s:
                self._norm_ref, self._dip_ref = norm, dip
                self.disturbed = False
                self._recovery_left = s.mag_recovery_s
                self._candidate = None
                self._disturbed_time = 0.0
        return False
