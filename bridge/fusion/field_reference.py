"""Magnetic-disturbance detection for the ``ekf``: the field's norm and dip angle against
references learned online.

A disturbed field is rejected. A disturbance that stays steady for ``mag_new_reference_s`` while
the device turns becomes the new reference (a field that keeps its norm and dip while turning is
not a magnet that moves with the device). After a disturbance the field must look normal for
``mag_min_undisturbed_s`` before it is used again, and then the compass is trusted more for
``mag_recovery_s`` to pull the heading back. The tolerances and times that VQF also has default
to VQF's (see the ``ekf`` module docstring).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from bridge.fusion.ekf_settings import EkfSettings


@dataclass(slots=True)
class FieldReferenceState:
    """What the field reference remembers; part of ``EkfState`` (``EkfState.magnetic_field``).
    Field norms are in the magnetometer's own unit."""

    norm_ref: float = math.nan
    """Learned norm of the undisturbed field (NaN: no field seen yet)."""
    dip_ref_rad: float = math.nan
    """Learned dip angle of the undisturbed field, rad, positive down."""
    ref_age_s: float = 0.0
    """Time the references have been settling, s (settled at ``mag_reference_settle_s``)."""
    candidate_s: float = 0.0
    """Turning time a steady disturbance (``candidate``) has lasted, s."""
    undisturbed_s: float = 0.0
    """Time the field has looked normal again after a disturbance, s."""
    candidate: tuple[float, float] | None = None
    """(norm, dip rad) of the disturbed field that may become the new reference."""
    recovery_left_s: float = 0.0
    """Time left with the reduced compass noise after a disturbance, s."""
    disturbed: bool = False
    """The field departs from the references now: the compass is not used."""


class FieldReference:
    """The learned field norm (any unit) and dip angle (rad, positive down), and whether the
    field is disturbed now.

    Holds the settings; what it learns lives in ``state``, which its owner may replace (the
    ``ekf`` binds it to its own ``EkfState.magnetic_field``).
    """

    def __init__(self, settings: EkfSettings, state: FieldReferenceState | None = None) -> None:
        self._settings = settings
        self.state = FieldReferenceState() if state is None else state

    @property
    def disturbed(self) -> bool:
        """The field departs from the references now: the compass is not used."""
        return self.state.disturbed

    def restart_settling(self) -> None:
        """The dip seen so far came with a wrong tilt: let the references follow the field
        quickly again, as at start."""
        self.state.ref_age_s = 0.0

    def noise_factor(self, t: float) -> float:
        """Factor on the compass noise for an update covering ``t`` s: below 1 while
        recovering from a disturbance."""
        st = self.state
        if st.recovery_left_s > 0.0:
            st.recovery_left_s -= t
            return self._settings.mag_recovery_factor
        return 1.0

    def check(self, norm: float, dip: float, t: float, turning: bool) -> bool:
        """Is a field of this ``norm`` and ``dip`` (mean over ``t`` s) fit to correct heading?
        ``turning``: the device turns faster than ``mag_new_reference_min_rate_rads``."""
        cfg = self._settings
        st = self.state
        if math.isnan(st.norm_ref):
            st.norm_ref, st.dip_ref_rad = norm, dip
            st.ref_age_s = 0.0
            return True
        if st.ref_age_s < cfg.mag_reference_settle_s:
            # A young reference follows the field quickly: the dip seen at start depends on a
            # tilt estimate that may still be settling.
            st.ref_age_s += t
            a = t / (1.0 + t)
            st.norm_ref += a * (norm - st.norm_ref)
            st.dip_ref_rad += a * (dip - st.dip_ref_rad)
            return True
        ok = (
            abs(norm - st.norm_ref) <= cfg.mag_norm_tolerance * st.norm_ref
            and abs(dip - st.dip_ref_rad) <= cfg.mag_dip_tolerance_rad
        )
        if ok:
            st.candidate_s = 0.0
            st.candidate = None
            if st.disturbed:
                # Passing through the normal band is not enough: it must stay there a while.
                st.undisturbed_s += t
                if st.undisturbed_s < cfg.mag_min_undisturbed_s:
                    return False
                st.disturbed = False
                st.recovery_left_s = cfg.mag_recovery_s
            a = t / (cfg.mag_reference_tau_s + t)
            st.norm_ref += a * (norm - st.norm_ref)
            st.dip_ref_rad += a * (dip - st.dip_ref_rad)
            return True
        st.undisturbed_s = 0.0
        # Disturbed: is it a new steady field?
        st.disturbed = True
        cand = st.candidate
        steady = (
            cand is not None
            and abs(norm - cand[0]) <= 0.5 * cfg.mag_norm_tolerance * cand[0]
            and abs(dip - cand[1]) <= 0.5 * cfg.mag_dip_tolerance_rad
        )
        if not steady:
            st.candidate = (norm, dip)
            st.candidate_s = 0.0
        else:
            if turning:
                st.candidate_s += t
            if st.candidate_s >= cfg.mag_new_reference_s:
                st.norm_ref, st.dip_ref_rad = norm, dip
                st.disturbed = False
                st.recovery_left_s = cfg.mag_recovery_s
                st.candidate = None
                st.candidate_s = 0.0
        return False
