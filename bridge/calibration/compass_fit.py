"""Magnetometer calibration by ellipsoid fit, as ArduPilot's CompassCalibrator does it.

Model: ``m = S (m_raw - c)``, S symmetric (COMPASS_DIA_* on its diagonal, COMPASS_ODI_* off it),
c the hard-iron offset (ArduPilot's COMPASS_OFS is ``-c``: its field is ``S (m_raw + ofs)``).
Turned through all orientations in a uniform field, a calibrated magnetometer draws a sphere.

The steps are ArduPilot's (libraries/AP_Compass/CompassCalibrator.cpp):

1. Collect ``num_samples`` (300) readings, each kept only if it lies at least
   ``radius * 2 sin(theta / 2)`` from every kept one, where theta is the angle between
   neighbouring vertices of a geodesic polyhedron with that many vertices
   (``theta = acos(cos A / (1 - cos A)) / 2``, ``A = (4 pi / F + pi) / 3``, ``F = 2 N - 4``): the
   buffer can only fill when the readings spread over the sphere. The radius starts at a
   conservative 200 mG.
2. Full: start the offset at the samples' mean and fit a sphere (radius and offset, S kept) by
   Levenberg-Marquardt, 10 iterations.
3. Thin: shuffle, drop every sample now too close to another under the fitted radius, collect
   again until full.
4. Full again: 15 sphere iterations, then 20 ellipsoid iterations (offset, diag, offdiag; the
   radius stays the sphere's, which fixes the scale of S). Then, unlike ArduPilot, S is scaled
   to unit determinant (and the radius with it): a magnetometer alone cannot tell the field
   strength from an overall scale error, and the sphere's radius depends on which directions
   the person favoured, while the geometric-mean radius of the raw ellipsoid does not.
5. Accept only a fit with ArduPilot's checks: radius 150..950 mG, each offset within
   COMPASS_OFFS_MAX (1800 mG), diag 0.2..5, |offdiag| < 1, and fitness (the RMS of
   ``radius - |S (m_raw - c)|``) at most COMPASS_CAL_FIT (16 mG). A radius outside the band is an
   implausible field for the Earth (22-67 uT at its surface; the band is wider because a
   sensor's scale error cannot be told from the field strength): a magnet or steel nearby.

The fits run to their iteration counts at once when the buffer fills (ArduPilot spreads them one
iteration per scheduler call). Progress splits the bar as ArduPilot does: 0 to 33.3 % while the
first buffer fills, 33.3 to 99 % while the thinned buffer refills, 100 % only on success;
``completion_mask`` marks the geodesic sections
(``bridge.calibration.geodesic``) the corrected samples cover. Units: uT inside, milligauss in the
``CompassFit`` ArduPilot reports (1 uT = 10 mG). The shuffle is seeded: a run is reproducible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bridge.calibration import geodesic
from bridge.calibration.least_squares import ellipsoid_terms, levenberg_marquardt
from bridge.calibration.model import symmetric
from bridge.records import CalibrationFailure, CompassFit

MGAUSS_PER_UT = 10.0


@dataclass(frozen=True)
class CompassFitSettings:
    num_samples: int = 300
    initial_radius_ut: float = 20.0
    """ArduPilot's conservative 200 mG: smaller than any Earth field, so step 1 accepts freely."""
    fitness_max_mgauss: float = 16.0
    """COMPASS_CAL_FIT's default."""
    field_min_ut: float = 15.0
    field_max_ut: float = 95.0
    """ArduPilot's 150 and 950 mG."""
    offset_max_ut: float = 180.0
    """COMPASS_OFFS_MAX's default, 1800 mG."""
    diag_min: float = 0.2
    diag_max: float = 5.0
    offdiag_max: float = 1.0
    step_one_sphere_iterations: int = 10
    step_two_sphere_iterations: int = 15
    ellipsoid_iterations: int = 20
    seed: int = 0
    """Seeds the thinning shuffle."""


DEFAULT_COMPASS_FIT_SETTINGS = CompassFitSettings()


def acceptance_angle_rad(num_samples: int) -> float:
    """ArduPilot's ``accept_sample`` angle theta for a buffer of ``num_samples``."""
    faces = 2 * num_samples - 4
    a = 4.0 * math.pi / (3.0 * faces) + math.pi / 3.0
    return 0.5 * math.acos(math.cos(a) / (1.0 - math.cos(a)))


@dataclass(frozen=True)
class CompassResult:
    center_ut: tuple[float, float, float]
    diag: tuple[float, float, float]
    offdiag: tuple[float, float, float]
    radius_ut: float
    fitness_mgauss: float
    failure: CalibrationFailure
    reason: str
    """Empty on success; else what failed, with the value and the limit."""

    def report(self) -> CompassFit:
        """The fit as MAG_CAL_REPORT carries it (ArduPilot's offsets: ``-center``, in mG)."""
        cx, cy, cz = self.center_ut
        return CompassFit(
            fitness_mgauss=self.fitness_mgauss,
            offsets_mgauss=(-MGAUSS_PER_UT * cx, -MGAUSS_PER_UT * cy, -MGAUSS_PER_UT * cz),
            diag=self.diag,
            offdiag=self.offdiag,
            field_mgauss=MGAUSS_PER_UT * self.radius_ut,
        )


class CompassCollector:
    """The CompassCalibrator state machine, fed raw body-frame magnetometer readings in uT."""

    def __init__(self, settings: CompassFitSettings = DEFAULT_COMPASS_FIT_SETTINGS) -> None:
        self.settings = settings
        self._buffer = np.zeros((settings.num_samples, 3))
        self._count = 0
        self._kept = 0
        self.step = 1
        self.radius_ut = settings.initial_radius_ut
        self.center = np.zeros(3)
        self.diag = np.ones(3)
        self.offdiag = np.zeros(3)
        self._chord = 2.0 * math.sin(acceptance_angle_rad(settings.num_samples) / 2.0)
        self._rng = np.random.default_rng(settings.seed)
        self.result: CompassResult | None = None
        self.mask = bytes(geodesic.MASK_BYTES)

    @property
    def samples(self) -> np.ndarray:
        return self._buffer[: self._count]

    @property
    def completion_pct(self) -> float:
        n, total = self._count, self.settings.num_samples
        if self.result is not None:
            return 100.0 if not self.result.reason else 0.0
        if self.step == 1:
            return 33.3 * n / total
        return 33.3 + 65.7 * (n - self._kept) / (total - self._kept)

    def _accepts(self, m: np.ndarray, kept: np.ndarray) -> bool:
        if not len(kept):
            return True
        nearest = float(np.min(np.sum((kept - m) ** 2, axis=1)))
        return nearest >= (self.radius_ut * self._chord) ** 2

    def add(self, mag_ut: np.ndarray) -> bool:
        """Offer one reading; True when it was kept (the buffer, and maybe the fit, changed)."""
        if self.result is not None:
            return False
        m = np.array(mag_ut, dtype=float)  # a copy: the caller may calibrate it in place
        if not (m.shape == (3,) and np.all(np.isfinite(m))):
            return False
        if not self._accepts(m, self.samples):
            return False
        self._buffer[self._count] = m
        self._count += 1
        self._mark(m[None, :])
        if self._count == self.settings.num_samples:
            if self.step == 1:
                self._finish_step_one()
            else:
                self._finish_step_two()
        return True

    def _mark(self, points: np.ndarray) -> None:
        corrected = (points - self.center) @ self._matrix()
        new = geodesic.mask(corrected)
        self.mask = bytes(a | b for a, b in zip(self.mask, new, strict=True))

    def _remask(self) -> None:
        self.mask = bytes(geodesic.MASK_BYTES)
        self._mark(self.samples)

    def _matrix(self) -> np.ndarray:
        return symmetric(self.diag, self.offdiag)

    def _sphere_fit(self, iterations: int) -> float:
        points, diag, offdiag = self.samples, self.diag, self.offdiag

        def fun(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            t = ellipsoid_terms(points, x[1:], diag, offdiag)
            jac = np.hstack([-np.ones((len(points), 1)), t.d_center])
            return t.length - x[0], jac

        fit = levenberg_marquardt(
            fun, np.concatenate([[self.radius_ut], self.center]), max_iterations=iterations
        )
        if np.all(np.isfinite(fit.params)) and fit.cost <= fit.initial_cost:
            self.radius_ut, self.center = float(fit.params[0]), fit.params[1:].copy()
        return fit.cost

    def _ellipsoid_fit(self, iterations: int) -> float:
        points, radius = self.samples, self.radius_ut

        def fun(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            t = ellipsoid_terms(points, x[:3], x[3:6], x[6:])
            return t.length - radius, np.hstack([t.d_center, t.d_diag, t.d_offdiag])

        x0 = np.concatenate([self.center, self.diag, self.offdiag])
        fit = levenberg_marquardt(fun, x0, max_iterations=iterations)
        if np.all(np.isfinite(fit.params)) and fit.cost <= fit.initial_cost:
            self.center, self.diag, self.offdiag = fit.params[:3], fit.params[3:6], fit.params[6:]
        return fit.cost

    def _finish_step_one(self) -> None:
        self.center = self.samples.mean(axis=0)
        self._sphere_fit(self.settings.step_one_sphere_iterations)
        # Thin: shuffled so that neighbours in time are not dropped in a row.
        order = self._rng.permutation(self._count)
        kept: list[np.ndarray] = []
        for i in order:
            m = self._buffer[i]
            if self._accepts(m, np.array(kept) if kept else np.zeros((0, 3))):
                kept.append(m)
        self._kept = len(kept)
        self._count = len(kept)
        self._buffer[: self._count] = np.array(kept)
        self.step = 2
        self._remask()
        if self._count == self.settings.num_samples:  # nothing thinned: the buffer is full
            self._finish_step_two()

    def _finish_step_two(self) -> None:
        s = self.settings
        self._sphere_fit(s.step_two_sphere_iterations)
        self._ellipsoid_fit(s.ellipsoid_iterations)
        # The fit fixes S's scale by the sphere's radius, which leans towards the directions the
        # samples favoured; scale S to unit determinant instead (the calibrated field keeps the
        # raw ellipsoid's geometric-mean radius, whatever the coverage). This changes no
        # direction and no check but the radius band.
        det = float(np.linalg.det(self._matrix()))
        if det > 0.0:
            k = det ** (1.0 / 3.0)
            self.diag, self.offdiag, self.radius_ut = (
                self.diag / k,
                self.offdiag / k,
                self.radius_ut / k,
            )
        self._remask()
        t = ellipsoid_terms(self.samples, self.center, self.diag, self.offdiag)
        rms = float(np.sqrt(np.mean((t.length - self.radius_ut) ** 2)))
        fitness = MGAUSS_PER_UT * rms if math.isfinite(rms) else math.inf
        failure, reason = self._judge(fitness)
        self.result = CompassResult(
            center_ut=_vec(self.center),
            diag=_vec(self.diag),
            offdiag=_vec(self.offdiag),
            radius_ut=self.radius_ut,
            fitness_mgauss=fitness,
            failure=failure,
            reason=reason,
        )

    def _judge(self, fitness_mgauss: float) -> tuple[CalibrationFailure, str]:
        s = self.settings
        r = self.radius_ut
        if not s.field_min_ut < r < s.field_max_ut:
            return CalibrationFailure.RADIUS, (
                f"the field strength is {r:.0f} uT, implausible for the Earth (accepted "
                f"{s.field_min_ut:.0f}..{s.field_max_ut:.0f} uT): a magnet or steel nearby?"
            )
        for axis, c in zip("xyz", self.center, strict=True):
            if not abs(c) < s.offset_max_ut:
                return CalibrationFailure.FIT, (
                    f"the offset {axis} is {c:.0f} uT (at most {s.offset_max_ut:.0f}): a "
                    "magnet or magnetised part next to the sensor?"
                )
        for axis, d in zip("xyz", self.diag, strict=True):
            if not s.diag_min < d < s.diag_max:
                return CalibrationFailure.FIT, (
                    f"the soft-iron diagonal {axis} is {d:.2f} "
                    f"(accepted {s.diag_min}..{s.diag_max})"
                )
        for name, o in zip(("xy", "xz", "yz"), self.offdiag, strict=True):
            if not abs(o) < s.offdiag_max:
                return CalibrationFailure.FIT, (
                    f"the soft-iron term {name} is {o:.2f} (at most {s.offdiag_max})"
                )
        if not fitness_mgauss <= s.fitness_max_mgauss:
            return CalibrationFailure.FIT, (
                f"the fitness is {fitness_mgauss:.1f} mGauss (at most {s.fitness_max_mgauss:g}): "
                "the field changed while turning (steel, currents) or the turning was too fast"
            )
        return CalibrationFailure.NONE, ""


def _vec(v: np.ndarray) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))
