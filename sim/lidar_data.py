"""LiDAR data types: a sensor's calibration, one sweep as a range image, point clouds.

A :class:`RangeImage` has one cell per ray, misses included, so weather can
act on rays that hit nothing (fog backscatter from the sky). It carries the
sensor's :class:`SensorCalibration` and, per ray, where the ray's open part
ends (its first hard surface) and each return's detection margin, so that
everything acting on it later (weather, sensor faults) decides detection and
intensity the way the sensor did. ``source`` and ``object_id`` are ground
truth for evaluation only; the detector never reads them.
"""

from __future__ import annotations

import json
import math
import weakref
from dataclasses import dataclass, field, fields, replace
from enum import IntEnum

import numpy as np
from scipy.special import lambertw, ndtr

from adathresh.types import InputError, frozen_array
from sim import compiled


class Source(IntEnum):
    """What produced a return (uint8 codes, stable: they are written to files).

    Compare arrays with ``int(Source.X)``, not the member: numpy takes an
    IntEnum operand for a strong int64 and upcasts the uint8 array, ten times
    slower on a sweep (92 against 9 us for 69,000 rays).
    """

    NONE = 0
    GROUND = 1
    VEHICLE = 2
    VEGETATION = 3
    STRUCTURE = 4
    FOG = 5
    RAIN = 6
    SNOW = 7
    NOISE = 8


SOURCE_NAMES = {int(s): s.name for s in Source}


def sources_json() -> str:
    """The code -> name mapping written as ``sources.json`` beside exported data."""
    return json.dumps({str(k): v for k, v in SOURCE_NAMES.items()}, indent=2) + "\n"


#: Sources that are solid surfaces: a ray ends at them.
HARD_SOURCES = (Source.GROUND, Source.VEHICLE, Source.STRUCTURE)


def _calibration_field(default, unit: str, doc: str, low: float, high: float, low_open=False):
    """A :class:`SensorCalibration` field with its unit, meaning and valid range."""
    return field(
        default=default,
        metadata={"unit": unit, "doc": doc, "low": low, "high": high, "low_open": low_open},
    )


@dataclass(frozen=True)
class SensorCalibration:
    """How a sensor turns received power into detections and intensities (one per sensor).

    Power convention: a diffuse target of reflectivity rho hit at incidence
    theta at range R (metres) in air of two-way transmittance L returns the
    mean power ``p = rho g(theta) L / R^2`` (units of reflectivity / m^2,
    ``g`` the surface's backscatter law, cos for a Lambertian one). Every
    return, hard target or weather, is measured on this scale.

    Detection: ``p_th = reference_reflectivity / reference_range_m^2`` is the
    mean power detected half the time; a return's *margin* is its power over
    ``p_th``. The power of one pulse fluctuates about its mean by a
    log-normal factor (speckle, surface texture, pulse to pulse) whose log
    has standard deviation ``detection_sigma``, so a target of mean margin q
    is detected with probability ``Phi(ln q / detection_sigma)`` (the normal
    CDF of the SNR in dB): returns thin out gradually with range,
    reflectivity and incidence, dark, far and grazing surfaces first. The
    range image stores each return's realised margin (>= 1), so that weather
    removes exactly the returns whose realised power it pushes below
    ``p_th``.

    Intensity, on the sensor's 0..1 scale: ``I = intensity_scale * (p *
    min(R, normalisation_range_m)^2)^intensity_exponent`` times a log-normal
    measurement noise of log-std ``intensity_sigma``; below
    ``intensity_floor`` the sensor reports 0, above 1 it saturates, and it
    reports in steps of ``intensity_step`` (KITTI's reflectance and
    Velodyne's calibrated reflectivity come in whole percent), so clutter
    too weak to read anything reads 0, as dark and far targets do. Within
    the normalisation range the intensity is range-compensated (it follows
    reflectivity x backscatter); beyond, it falls as ``R^(-2 exponent)``.
    A sensor that reports calibrated reflectivity has scale 1, exponent 1,
    an infinite normalisation range and no floor.

    Attributes are validated on construction (an error names the field and
    its valid range).
    """

    min_range_m: float = _calibration_field(0.5, "m", "returns closer are not reported", 0, 100)
    max_range_m: float = _calibration_field(
        100.0, "m", "rated range: no return beyond", 0, 10_000, low_open=True
    )
    range_noise_m: float = _calibration_field(
        0.02, "m", "range accuracy (1 sigma) of a clear-air return", 0, 1
    )
    beam_divergence_rad: float = _calibration_field(
        3e-3, "rad", "full-angle beam divergence", 0, 0.1, low_open=True
    )
    reference_reflectivity: float = _calibration_field(
        0.1, "1", "reflectivity detected half the time at reference_range_m", 0, 1, low_open=True
    )
    reference_range_m: float = _calibration_field(
        37.5, "m", "range of that 50 % detection (normal incidence)", 0, 10_000, low_open=True
    )
    detection_sigma: float = _calibration_field(
        2.0, "1", "std of ln(pulse power) about its mean (hard surfaces)", 0, 5
    )
    intensity_scale: float = _calibration_field(
        1.0, "1", "intensity of power 1 at 1 m (reflectivity 1, normal incidence)", 0, 100, True
    )
    intensity_exponent: float = _calibration_field(
        1.0, "1", "exponent of the intensity response to power", 0, 2, low_open=True
    )
    normalisation_range_m: float = _calibration_field(
        math.inf, "m", "intensity is range-compensated up to here", 0, math.inf, low_open=True
    )
    intensity_sigma: float = _calibration_field(
        0.0, "1", "std of ln(intensity) of a return (measurement noise)", 0, 3
    )
    intensity_floor: float = _calibration_field(0.0, "1", "intensities below this read 0", 0, 1)
    intensity_step: float = _calibration_field(
        0.01, "1", "resolution of the reported intensity (0: continuous)", 0, 0.1
    )

    def __post_init__(self):
        for f in fields(self):
            value, meta = getattr(self, f.name), f.metadata
            if isinstance(value, bool) or not isinstance(value, int | float) or math.isnan(value):
                raise InputError(f"sensor.{f.name}: expected a number, got {value!r}")
            above = value > meta["low"] if meta["low_open"] else value >= meta["low"]
            if not (above and value <= meta["high"]):
                left = "(" if meta["low_open"] else "["
                bounds = f"{left}{meta['low']:g}, {meta['high']:g}]"
                raise InputError(f"sensor.{f.name}: {value:g} is outside {bounds}")
            object.__setattr__(self, f.name, float(value))
        if self.min_range_m >= self.max_range_m:
            raise InputError("sensor.min_range_m: must be smaller than sensor.max_range_m")

    @property
    def threshold_power_m2(self) -> float:
        """``p_th``: the mean power detected half the time (reflectivity / m^2)."""
        return self.reference_reflectivity / self.reference_range_m**2

    def margin(self, power_m2):
        """Mean detection margin ``p / p_th`` of returns of mean power ``power_m2``."""
        return np.asarray(power_m2) / np.float32(self.threshold_power_m2)

    def detection_probability(self, margin, sigma: float | None = None) -> np.ndarray:
        """``Phi(ln q / sigma)`` for mean margins q (sigma: ``detection_sigma`` by default).

        Sigma 0 is the sharp threshold q >= 1.
        """
        sigma = self.detection_sigma if sigma is None else sigma
        q = np.asarray(margin, dtype=np.float64)
        if sigma == 0:
            return (q >= 1.0).astype(float)
        with np.errstate(divide="ignore"):
            return ndtr(np.log(q) / sigma)

    def realised_margin(self, margin, normal, sigma: float | None = None) -> np.ndarray:
        """Margins of single pulses: ``q exp(sigma z)`` for standard normal draws ``normal``."""
        sigma = self.detection_sigma if sigma is None else sigma
        return (margin * np.exp(np.float32(sigma) * normal)).astype(np.float32)

    def intensity(self, power_m2, range_m, normal=None) -> np.ndarray:
        """Reported intensity of returns of mean power ``power_m2`` at ``range_m`` (float32).

        ``normal``: standard normal draws for the measurement noise (None: none).
        """
        r = np.minimum(
            np.asarray(range_m, dtype=np.float32), np.float32(self.normalisation_range_m)
        )
        compensated = np.asarray(power_m2, dtype=np.float32) * r * r
        if self.intensity_exponent != 1.0:
            compensated = compensated ** np.float32(self.intensity_exponent)
        value = np.float32(self.intensity_scale) * compensated
        if normal is not None and self.intensity_sigma:
            value = value * np.exp(np.float32(self.intensity_sigma) * normal)
        return self.report(value)

    def attenuated_intensity(self, intensity, loss) -> np.ndarray:
        """Intensity of returns whose power is multiplied by ``loss`` (floored values stay 0)."""
        loss = np.asarray(loss, dtype=np.float32)
        if self.intensity_exponent != 1.0:  # x ** 1 is x: skip the pass
            loss = loss ** np.float32(self.intensity_exponent)
        return self.report(np.asarray(intensity, dtype=np.float32) * loss)

    def report(self, value) -> np.ndarray:
        """An intensity as the sensor reports it: saturated at 1, 0 below the floor, in steps.

        float32, shape of ``value``; in one compiled pass where numba is
        installed (numpy's minimum with a float32 scalar runs about 5x slower
        than with an array on the project's machine, and this runs on every
        sweep and after every weather effect).
        """
        value = np.asarray(value)
        if compiled.enabled() and value.ndim:
            value = np.ascontiguousarray(value, np.float32)
            out = np.empty_like(value)
            _report_kernel(
                value.reshape(-1),
                np.float32(self.intensity_floor),
                np.float32(self.intensity_step),
                out.reshape(-1),
            )
            return out
        return self._report_numpy(value)

    def _report_numpy(self, value) -> np.ndarray:
        """:meth:`report` in numpy (the kernel's twin)."""
        value = np.minimum(value, np.float32(1.0)).astype(np.float32, copy=False)
        if self.intensity_floor:
            value = np.where(value < np.float32(self.intensity_floor), np.float32(0.0), value)
        if self.intensity_step:
            step = np.float32(self.intensity_step)
            value = (np.rint(value / step) * step).astype(np.float32)
        return value

    def range_at_margin(self, signal, extinction_per_m: float, margin=1.0) -> np.ndarray:
        """Range where a target's mean margin falls to ``margin`` under extinction.

        Solves ``(s / rho_ref) (R_ref / R)^2 exp(-2 alpha R) = margin`` for the
        target's signal s (reflectivity x backscatter) in closed form:
        ``R = W(alpha R_ref sqrt(s / (rho_ref margin))) / alpha`` with the
        Lambert W function (``R_ref sqrt(s / (rho_ref margin))`` at alpha = 0).
        """
        clear = self.reference_range_m * np.sqrt(
            np.asarray(signal, dtype=float) / (self.reference_reflectivity * margin)
        )
        if extinction_per_m == 0:
            return clear
        return lambertw(extinction_per_m * clear).real / extinction_per_m

    def describe(self) -> list[tuple[str, str, str, str, str]]:
        """(name, unit, value, valid range, meaning) of every field, for ``weather --list``."""
        rows = []
        for f in fields(self):
            meta = f.metadata
            left = "(" if meta["low_open"] else "["
            unit = "" if meta["unit"] == "1" else meta["unit"]
            rows.append(
                (
                    f.name,
                    unit,
                    f"{getattr(self, f.name):g}",
                    f"{left}{meta['low']:g}, {meta['high']:g}]",
                    meta["doc"],
                )
            )
        return rows


def _source_array(value, name, shape):
    arr = frozen_array(value, name, np.uint8, shape)
    if arr.size and arr.max() > max(SOURCE_NAMES):
        raise _unknown_source(name, arr)
    return arr


def _unknown_source(name: str, source: np.ndarray) -> InputError:
    return InputError(f"{name}: unknown source code {int(source.max())}")


_PIXEL_ERRORS = {
    1: "range_m: must be > 0 or inf (no NaN)",
    2: "intensity: contains NaN or infinity",
    3: "intensity: must lie in [0, 1]",
    5: "azimuth_deg: contains NaN or infinity",
    6: "range_m: finite exactly where source is not NONE",
    7: "margin: contains NaN or infinity",
    8: "margin: every return needs a detection margin >= 1",
    9: "hard_range_m: must be >= 0 or inf (no NaN)",
}
"""A range image's per-pixel checks, by the code :func:`_pixel_violation` returns (4: source)."""


@compiled.jit
def _report_kernel(value, floor, step, out):
    """:meth:`SensorCalibration._report_numpy` value by value (the same float32 operations;
    NaN stays NaN, as through numpy's minimum)."""
    one = np.float32(1.0)
    for i in range(value.size):
        v = value[i]
        if v > one:
            v = one
        if floor and v < floor:
            v = np.float32(0.0)
        if step:
            v = np.rint(v / step) * step
        out[i] = v


def _pixel_violation(range_m, intensity, source, margin, hard_range_m, azimuth_deg, max_source):
    """The first of a range image's per-pixel checks that some pixel fails, 0 for none.

    In the order :meth:`RangeImage._check_numpy` makes them (the codes of
    :data:`_PIXEL_ERRORS`; 4: an unknown source code), over flat arrays.
    """
    bad_range = bad_intensity = out_of_unit = bad_source = bad_azimuth = False
    mismatch = bad_margin = low_margin = bad_hard = False
    for i in range(range_m.shape[0]):
        r, value, m = range_m[i], intensity[i], margin[i]
        has_return = source[i] != 0
        bad_range |= not r > 0
        bad_intensity |= not np.isfinite(value)
        out_of_unit |= (value < 0) | (value > 1)
        bad_source |= source[i] > max_source
        bad_azimuth |= not np.isfinite(azimuth_deg[i])
        mismatch |= has_return != np.isfinite(r)
        bad_margin |= not np.isfinite(m)
        low_margin |= has_return & (m < 1.0)
        bad_hard |= not hard_range_m[i] >= 0
    failed = (bad_range, bad_intensity, out_of_unit, bad_source, bad_azimuth, mismatch,
              bad_margin, low_margin, bad_hard)  # fmt: skip
    for code in range(9):
        if failed[code]:
            return code + 1
    return 0


_pixel_violation = compiled.jit(_pixel_violation)


# Ray directions per sensor (see RangeImage.directions), keyed by the azimuth array's id
# and the frame they are in.
_DIRECTIONS: dict = {}


@dataclass(frozen=True)
class RangeImage:
    """One sensor sweep: a (n_beams, n_azimuth) grid of rays.

    Attributes
    ----------
    range_m : ndarray, shape (B, A), float32
        Range along the ray in metres; ``inf`` where there is no return.
    intensity : ndarray, shape (B, A), float32
        Return intensity in [0, 1]; 0 where there is no return.
    source : ndarray, shape (B, A), uint8
        :class:`Source` code of each return (NONE where there is none).
    object_id : ndarray, shape (B, A), int32
        Id of the scene object hit, -1 for none.
    elevation_deg : ndarray, shape (B,)
        Elevation of each beam (ring), degrees above the sensor's xy plane.
    azimuth_deg : ndarray, shape (B, A)
        Azimuth of each ray, degrees from +x toward +y (per-laser azimuth
        offsets make it differ between beams).
    sensor_to_vehicle : ndarray, shape (4, 4)
        Mounting pose: sensor frame (x forward, y left, z up) to vehicle frame.
    time_s : float
        Time of the sweep.
    sensor_id : int
        Index of the sensor in its rig.
    margin : ndarray, shape (B, A), float32
        Realised detection margin of each return (>= 1; 0 where there is
        none), see :class:`SensorCalibration`. Default: the margin a return's
        intensity implies on a calibrated-reflectivity scale, at least 1.
    hard_range_m : ndarray, shape (B, A), float32
        Range of each ray's first hard surface within the sensor's reach,
        whether it returned or not; ``inf`` where the ray meets none, 0 where
        it is the carrying vehicle's own body (self-returns are cropped, as
        every real pipeline does: such a ray returns nothing in any weather).
        Particles, fog and vegetation act only on the open part of a ray,
        from ``min_range_m`` to ``min(hard_range_m, max_range_m)``. Default:
        the range of the returns from hard sources (:data:`HARD_SOURCES`).
    calibration : SensorCalibration
        The sensor's calibration.
    """

    range_m: np.ndarray
    intensity: np.ndarray
    source: np.ndarray
    object_id: np.ndarray
    elevation_deg: np.ndarray
    azimuth_deg: np.ndarray
    sensor_to_vehicle: np.ndarray = field(default_factory=lambda: np.eye(4))
    time_s: float = 0.0
    sensor_id: int = 0
    margin: np.ndarray | None = None
    hard_range_m: np.ndarray | None = None
    calibration: SensorCalibration = field(default_factory=SensorCalibration)

    def __post_init__(self):
        if (
            compiled.enabled()
            and self.margin is not None
            and self.hard_range_m is not None
            and isinstance(self.calibration, SensorCalibration)
        ):
            self._check_compiled()
        else:
            self._check_numpy()

    def _check_numpy(self):
        rng = frozen_array(self.range_m, "range_m", np.float32, (None, None), finite=False)
        if not (rng > 0).all():  # NaN fails the comparison too
            raise InputError(_PIXEL_ERRORS[1])
        shape = rng.shape
        intensity = frozen_array(self.intensity, "intensity", np.float32, shape)
        if intensity.size and (intensity.min() < 0 or intensity.max() > 1):
            raise InputError(_PIXEL_ERRORS[3])
        object.__setattr__(self, "range_m", rng)
        object.__setattr__(self, "intensity", intensity)
        object.__setattr__(self, "source", _source_array(self.source, "source", shape))
        self._set_geometry(shape)
        if not isinstance(self.calibration, SensorCalibration):
            raise InputError("calibration: expected a sim.lidar_data.SensorCalibration")
        has_return = self.source != int(Source.NONE)
        if not np.array_equal(has_return, np.isfinite(rng)):
            raise InputError(_PIXEL_ERRORS[6])
        margin = self.margin
        if margin is None:
            with np.errstate(divide="ignore"):
                implied = self.calibration.margin(intensity / (rng * rng))
            margin = np.where(has_return, np.maximum(implied, 1.0), 0.0)
        margin = frozen_array(margin, "margin", np.float32, shape)
        if ((margin < 1.0) & has_return).any():
            raise InputError(_PIXEL_ERRORS[8])
        object.__setattr__(self, "margin", margin)
        hard = self.hard_range_m
        if hard is None:
            hard = np.where(np.isin(self.source, HARD_SOURCES), rng, np.inf)
        hard = frozen_array(hard, "hard_range_m", np.float32, shape, finite=False)
        if not (hard >= 0).all():  # NaN fails the comparison too
            raise InputError(_PIXEL_ERRORS[9])
        object.__setattr__(self, "hard_range_m", hard)

    def _check_compiled(self):
        """The checks of :meth:`_check_numpy` in one compiled pass over the pixels."""
        rng = frozen_array(self.range_m, "range_m", np.float32, (None, None), finite=False)
        shape = rng.shape
        kinds = {"intensity": np.float32, "source": np.uint8, "margin": np.float32,
                 "hard_range_m": np.float32}  # fmt: skip
        arrays = {"range_m": rng} | {
            name: frozen_array(getattr(self, name), name, dtype, shape, finite=False)
            for name, dtype in kinds.items()
        }
        for name, array in arrays.items():
            object.__setattr__(self, name, array)
        self._set_geometry(shape, finite_azimuth=False)
        failed = _pixel_violation(
            *(a.reshape(-1) for a in arrays.values()),
            self.azimuth_deg.reshape(-1),
            max(SOURCE_NAMES),
        )
        if failed == 4:
            raise _unknown_source("source", self.source)
        if failed:
            raise InputError(_PIXEL_ERRORS[failed])

    def _set_geometry(self, shape, finite_azimuth: bool = True):
        """Object ids, beam elevations, ray azimuths, the mounting pose, time and sensor id."""
        object.__setattr__(
            self, "object_id", frozen_array(self.object_id, "object_id", np.int32, shape)
        )
        object.__setattr__(
            self,
            "elevation_deg",
            frozen_array(self.elevation_deg, "elevation_deg", np.float64, (shape[0],)),
        )
        object.__setattr__(
            self,
            "azimuth_deg",
            frozen_array(self.azimuth_deg, "azimuth_deg", np.float64, shape, finite_azimuth),
        )
        object.__setattr__(
            self,
            "sensor_to_vehicle",
            frozen_array(self.sensor_to_vehicle, "sensor_to_vehicle", np.float64, (4, 4)),
        )
        object.__setattr__(self, "time_s", float(self.time_s))
        object.__setattr__(self, "sensor_id", int(self.sensor_id))

    @property
    def shape(self) -> tuple[int, int]:
        return self.range_m.shape

    @property
    def hit(self) -> np.ndarray:
        """Boolean (B, A): rays with a return."""
        return np.isfinite(self.range_m)

    def directions(self) -> np.ndarray:
        """Unit ray directions in the sensor frame, shape (B, A, 3), read-only.

        Computed once per sensor: the sweeps of a sensor share its read-only
        azimuth array, by which the result is cached (checked against a weak
        reference to it and the elevations).
        """
        return self._cached("sensor", self._sensor_directions)

    def _sensor_directions(self) -> np.ndarray:
        el = np.radians(self.elevation_deg)[:, None]
        az = np.radians(self.azimuth_deg)
        return np.stack(
            [
                np.cos(el) * np.cos(az),
                np.cos(el) * np.sin(az),
                np.broadcast_to(np.sin(el), az.shape),
            ],
            axis=-1,
        )

    def _vehicle_directions(self) -> np.ndarray:
        """The ray directions rotated into the vehicle frame, shape (B * A, 3), read-only."""
        rotation = self.sensor_to_vehicle[:3, :3]
        return self._cached(
            rotation.tobytes(), lambda: self.directions().reshape(-1, 3) @ rotation.T
        )

    def _cached(self, key, compute) -> np.ndarray:
        """``compute()`` once per sensor (azimuth array, elevations) and ``key``, read-only."""
        slot = (id(self.azimuth_deg), key)
        cached = _DIRECTIONS.get(slot)
        if (
            cached is not None
            and cached[0]() is self.azimuth_deg
            and np.array_equal(cached[1], self.elevation_deg)
        ):
            return cached[2]
        out = compute()
        out.setflags(write=False)
        if len(_DIRECTIONS) >= 32:
            del _DIRECTIONS[next(iter(_DIRECTIONS))]
        _DIRECTIONS[slot] = (weakref.ref(self.azimuth_deg), self.elevation_deg, out)
        return out

    @property
    def open_end_m(self) -> np.ndarray:
        """Where each ray's open part ends: ``min(hard_range_m, max_range_m)``, shape (B, A)."""
        return np.minimum(self.hard_range_m, np.float32(self.calibration.max_range_m))

    def with_returns(self, **arrays) -> RangeImage:
        """A copy with some of the per-return arrays replaced (the rays' geometry is kept).

        The arrays are ``range_m``, ``intensity``, ``source``, ``object_id`` and ``margin``.
        """
        allowed = {"range_m", "intensity", "source", "object_id", "margin"}
        if unknown := set(arrays) - allowed:
            raise InputError(f"with_returns: unknown field(s) {sorted(unknown)}")
        return replace(self, **arrays)

    def source_counts(self) -> dict[str, int]:
        """Number of returns per source name (NONE counts the rays without one)."""
        counts = np.bincount(self.source.ravel(), minlength=len(SOURCE_NAMES))
        return {SOURCE_NAMES[i]: int(c) for i, c in enumerate(counts) if c}

    def to_points(self) -> PointCloud:
        """The returns as a point cloud in the vehicle frame."""
        ray = np.flatnonzero(self.hit.ravel())
        r = self.range_m.ravel()[ray].astype(np.float64)
        xyz = np.take(self._vehicle_directions(), ray, axis=0) * r[:, None]
        return PointCloud(
            xyz_m=(xyz + self.sensor_to_vehicle[:3, 3]).astype(np.float32),
            intensity=self.intensity.ravel()[ray],
            ring=(ray // self.shape[1]).astype(np.uint8),
            sensor_id=np.full(len(xyz), self.sensor_id, dtype=np.uint8),
            source=self.source.ravel()[ray],
            object_id=self.object_id.ravel()[ray],
        )


@dataclass(frozen=True)
class PointCloud:
    """Points with per-point ground truth, in one frame (usually the vehicle frame).

    Attributes
    ----------
    xyz_m : ndarray, shape (n, 3), float32
    intensity : ndarray, shape (n,), float32, in [0, 1]
    ring : ndarray, shape (n,), uint8
        Beam index within its sensor.
    sensor_id : ndarray, shape (n,), uint8
    source : ndarray, shape (n,), uint8
    object_id : ndarray, shape (n,), int32
    """

    xyz_m: np.ndarray
    intensity: np.ndarray
    ring: np.ndarray
    sensor_id: np.ndarray
    source: np.ndarray
    object_id: np.ndarray

    def __post_init__(self):
        xyz = frozen_array(self.xyz_m, "xyz_m", np.float32, (None, 3))
        n = len(xyz)
        object.__setattr__(self, "xyz_m", xyz)
        object.__setattr__(
            self, "intensity", frozen_array(self.intensity, "intensity", np.float32, (n,))
        )
        object.__setattr__(self, "ring", frozen_array(self.ring, "ring", np.uint8, (n,)))
        object.__setattr__(
            self, "sensor_id", frozen_array(self.sensor_id, "sensor_id", np.uint8, (n,))
        )
        object.__setattr__(self, "source", _source_array(self.source, "source", (n,)))
        object.__setattr__(
            self, "object_id", frozen_array(self.object_id, "object_id", np.int32, (n,))
        )

    def __len__(self) -> int:
        return len(self.xyz_m)

    def columns(self) -> dict[str, np.ndarray]:
        """The arrays by field name (the keys of a dataset's ``points/*.npz``)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def merge(cls, clouds: list[PointCloud]) -> PointCloud:
        """One cloud with the points of all (same frame assumed)."""
        if not clouds:
            return cls(
                np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0)
            )
        return cls(
            *(
                np.concatenate([getattr(c, f) for c in clouds])
                for f in ("xyz_m", "intensity", "ring", "sensor_id", "source", "object_id")
            )
        )

    def subset(self, index) -> PointCloud:
        return PointCloud(
            self.xyz_m[index],
            self.intensity[index],
            self.ring[index],
            self.sensor_id[index],
            self.source[index],
            self.object_id[index],
        )

    def source_counts(self) -> dict[str, int]:
        """Number of points per source name."""
        counts = np.bincount(self.source, minlength=len(SOURCE_NAMES))
        return {SOURCE_NAMES[i]: int(c) for i, c in enumerate(counts) if c}

    def observed(self, sensor_to_frame) -> SensorPoints:
        """What a detector may see of this cloud: everything but ``source`` and ``object_id``.

        Parameters
        ----------
        sensor_to_frame : array_like, shape (k, 4, 4)
            Pose of every sensor in this cloud's frame (``sensor_id`` indexes it).
        """
        return SensorPoints(self.xyz_m, self.intensity, self.ring, self.sensor_id, sensor_to_frame)


@dataclass(frozen=True)
class SensorPoints:
    """What a detector sees: points and sensor poses, no ground truth.

    The type has no ``source`` or ``object_id`` field, so a detector that
    takes it cannot read them (DESIGN.md section 3).

    Attributes
    ----------
    xyz_m : ndarray, shape (n, 3), float32
        Points in one frame (vehicle or exported Velodyne frame), metres.
    intensity : ndarray, shape (n,), float32, in [0, 1]
    ring : ndarray, shape (n,), uint8
        Beam index within its sensor (0 where unknown, e.g. read from a .bin).
    sensor_id : ndarray, shape (n,), uint8
        Index into ``sensor_to_frame``.
    sensor_to_frame : ndarray, shape (k, 4, 4), float64
        Pose of each sensor in the points' frame.
    """

    xyz_m: np.ndarray
    intensity: np.ndarray
    ring: np.ndarray
    sensor_id: np.ndarray
    sensor_to_frame: np.ndarray

    def __post_init__(self):
        xyz = frozen_array(self.xyz_m, "xyz_m", np.float32, (None, 3))
        n = len(xyz)
        poses = frozen_array(self.sensor_to_frame, "sensor_to_frame", np.float64, (None, 4, 4))
        if len(poses) == 0:
            raise InputError("sensor_to_frame: needs the pose of at least one sensor")
        sensor_id = frozen_array(self.sensor_id, "sensor_id", np.uint8, (n,))
        if n and int(sensor_id.max()) >= len(poses):
            raise InputError(
                f"sensor_id: {int(sensor_id.max())} has no pose ({len(poses)} sensor pose(s))"
            )
        intensity = frozen_array(self.intensity, "intensity", np.float32, (n,))
        if n and (intensity.min() < 0 or intensity.max() > 1):
            raise InputError("intensity: must lie in [0, 1]")
        object.__setattr__(self, "xyz_m", xyz)
        object.__setattr__(self, "intensity", intensity)
        object.__setattr__(self, "ring", frozen_array(self.ring, "ring", np.uint8, (n,)))
        object.__setattr__(self, "sensor_id", sensor_id)
        object.__setattr__(self, "sensor_to_frame", poses)

    def __len__(self) -> int:
        return len(self.xyz_m)

    @classmethod
    def from_scan(cls, scan, sensor_to_frame=None) -> SensorPoints:
        """Points read from a KITTI ``.bin`` scan (x, y, z, reflectance), one sensor.

        Parameters
        ----------
        scan : array_like, shape (n, 4)
        sensor_to_frame : array_like, shape (4, 4) or (k, 4, 4), optional
            The pose of the sensor (or of each sensor of a rig) in the scan's
            frame; default: one sensor at the scan's origin. A ``.bin`` does
            not say which sensor saw a point, so every ``sensor_id`` is 0.
        """
        scan = np.asarray(scan, dtype=np.float32)
        if scan.ndim != 2 or scan.shape[1] != 4:
            raise InputError(f"scan: expected shape (n, 4), got {scan.shape}")
        n = len(scan)
        poses = np.eye(4) if sensor_to_frame is None else np.asarray(sensor_to_frame, np.float64)
        return cls(
            scan[:, :3],
            np.clip(scan[:, 3], 0.0, 1.0),
            np.zeros(n, np.uint8),
            np.zeros(n, np.uint8),
            poses.reshape(-1, 4, 4),
        )
