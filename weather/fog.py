"""Fog: attenuation, soft-target backscatter and the strongest-return decision.

After Hahner et al., "Fog Simulation on Real LiDAR Point Clouds for 3D Object
Detection in Adverse Weather", ICCV 2021 (repository MartinHahner/LiDAR_fog_sim,
``theory.py``, ``fog_simulation.py``, ``generate_integral_lookup_table.py``),
with the physics of Rasshofer, Spies and Spies, "Influences of weather
phenomena on automotive laser radar systems", Adv. Radio Sci. 9, 2011.

Per ray whose first hard surface lies at R0 (the end of its open part, the
range image's ``hard_range_m`` within the rated range; see
:class:`sim.lidar_data.SensorCalibration` for the power convention and the
detection threshold ``P_min``):

* extinction from meteorological visibility V (Koschmieder, 5 % contrast):
  ``alpha = ln(20) / V``; backscatter ``beta = alpha / S`` with lidar ratio
  S = ln(20) / 0.046 = 65.1 sr (Hahner's ``beta = 0.046 / MOR``);
* hard target: its power is scaled by exactly ``exp(-2 alpha R0)``, and
  with it its realised margin and its intensity (by the sensor's response);
* soft target (the fog in front of the target): the peak of the received
  waveform ``P_soft(R) = C_A P0 beta * I(R; R0)`` with
  ``I = integral_0^{2 tau} sin^2(pi t / 2 tau) exp(-2 alpha r) xi(r) / r^2
  H(R0 - r) dt``, ``r = R - c t / 2``, a sin^2 pulse of half-power width tau
  and the linear overlap xi (0 before ``overlap_start_m``, 1 after
  ``overlap_full_m``). It is tabulated once per parameter set over R0 (it is
  flat beyond ~5 m), never per ray. In intensity / R^2 units the soft power is
  ``p_soft = g * pi * (c / 2) * beta * I``, where g = 1 is the textbook
  Rasshofer model and the default ``g = 2 / (c Gamma)`` with Hahner's
  Gamma = 1e-6 reproduces his calibration for a reflectivity-1 target;
* fluctuation: the soft power of one pulse is multiplied by a log-normal
  factor of median 1 (the sensor's detection curve) whose log has standard
  deviation
  ``hypot(fluctuation_sigma, SPECKLE_SIGMA)``: the fog's patchiness and
  the speckle of a single pulse, which a random medium shows as a rough
  surface does (fully developed speckle: the log of an exponential variate
  has standard deviation pi / sqrt(6) = 1.28, Goodman); the surfaces'
  texture, the rest of the sensor's ``detection_sigma``, does not apply.
  Sky rays return fog with a probability that rises smoothly with density
  instead of all at once;
* decision, as a strongest-return sensor: fog wins if its margin is >= 1
  and above the hard return's realised margin; else the hard return
  survives if its attenuated realised margin is still >= 1; else the ray is
  lost. Beyond the crossover range (closed form in :func:`crossover_range_m`)
  hard targets become fog returns or are lost, and rays without a hard
  surface (R0 = the rated range) return fog too. A ray that ends at the
  carrying vehicle's own body before the overlap starts returns nothing.

The fog return is reported at the waveform peak minus ``c tau / 2`` (the
offset that makes a hard target's peak read its true range; Hahner's code
loads the unshifted table, 3 m further out) plus Hahner's range noise
"v4", ``range_spread_m * Beta(2, 20)``, kept in front of the target (fog
closer than the sensor's minimum range is not reported). With the defaults
this is 1.5-1.7 m plus on average 0.91 m; 99 % of fog returns lie within
1.5-4.5 m of the sensor. Its intensity is the sensor's response to its power
(:meth:`sim.lidar_data.SensorCalibration.intensity`), on the scale of hard returns
(as Hahner et al. derive it with the hard targets' calibration).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.special import ndtr, ndtri

from sim import compiled
from sim.lidar_data import InputError, RangeImage, SensorCalibration, Source
from weather import draws
from weather.context import NEGLIGIBLE_PROBABILITY, WeatherContext
from weather.params import ModelParams, param
from weather.returns import Returns, on_image

SPEED_OF_LIGHT_M_S = 299_792_458.0
#: Koschmieder's constant: visibility is where transmittance falls to 5 %.
LN20 = math.log(20.0)
#: Lambertian reflectivity Hahner et al. give every hard target (fog_simulation.py).
HAHNER_GAMMA = 1e-6
#: Soft-target gain that reproduces Hahner's soft/hard ratio for intensity 1.
HAHNER_BACKSCATTER_GAIN = 2.0 / (SPEED_OF_LIGHT_M_S * HAHNER_GAMMA)
#: Lidar ratio alpha / beta implied by Hahner's beta = 0.046 / MOR.
HAHNER_LIDAR_RATIO_SR = LN20 / 0.046

#: Std of ln(power) of one pulse's fully developed speckle (ln of an exponential variate).
SPECKLE_SIGMA = math.pi / math.sqrt(6.0)

_TABLE_STEP_M = 0.01


@dataclass(frozen=True)
class FogParams(ModelParams):
    """Fog parameters (Hahner et al. 2021 defaults)."""

    model = "fog"
    summary = "attenuation, backscatter returns near the sensor (Hahner et al. ICCV 2021)"

    visibility_m: float = param(
        100.0,
        "m",
        "meteorological optical range (Koschmieder); inf = clear",
        low=0,
        low_open=True,
        aliases=("visibility", "mor_m"),
    )
    backscatter_gain: float = param(
        HAHNER_BACKSCATTER_GAIN,
        "1",
        "soft-target power relative to the Rasshofer model (default: Hahner's calibration)",
        low=0,
        high=100,
    )
    fluctuation_sigma: float = param(
        0.5, "1", "std of ln(backscatter power) besides speckle (patchy fog)", low=0, high=3
    )
    lidar_ratio_sr: float = param(
        HAHNER_LIDAR_RATIO_SR,
        "sr",
        "extinction / backscatter ratio alpha / beta",
        low=1,
        high=1000,
    )
    pulse_half_width_ns: float = param(
        20.0, "ns", "half-power width tau of the sin^2 pulse", low=1, high=200
    )
    overlap_start_m: float = param(
        0.9, "m", "range where the receiver starts to see the beam", low=0, high=50
    )
    overlap_full_m: float = param(
        1.0, "m", "range of full beam overlap", low=0, low_open=True, high=50
    )
    range_spread_m: float = param(
        10.0, "m", "scale of the fog return's range noise, times Beta(2, 20)", low=0, high=50
    )

    def check(self) -> None:
        if self.overlap_full_m <= self.overlap_start_m:
            raise InputError("fog.overlap_full_m: must be greater than fog.overlap_start_m")

    def is_identity(self) -> bool:
        return math.isinf(self.visibility_m)

    @property
    def extinction_per_m(self) -> float:
        return extinction_per_m(self.visibility_m)

    @property
    def backscatter_per_m_sr(self) -> float:
        return self.extinction_per_m / self.lidar_ratio_sr


def extinction_per_m(visibility_m: float) -> float:
    """Koschmieder extinction ``alpha = ln(20) / visibility`` (1/m); 0 for infinite visibility."""
    return 0.0 if math.isinf(visibility_m) else LN20 / visibility_m


def visibility_m(extinction_per_m: float) -> float:
    """Meteorological visibility of air with this extinction, the inverse of
    :func:`extinction_per_m` (Koschmieder, 5 % contrast), m; infinite in clear air."""
    return math.inf if extinction_per_m <= 0 else LN20 / extinction_per_m


@dataclass(frozen=True)
class SoftTargetTable:
    """The soft-target integral and its peak range as functions of the hard range.

    Attributes
    ----------
    hard_range_m : ndarray, shape (n,)
        Grid of hard-target ranges R0; beyond the last value both columns are flat.
    integral_s_m2 : ndarray, shape (n,)
        ``max_R I(R; R0)`` in s/m^2.
    peak_range_m : ndarray, shape (n,)
        Reported range of that maximum (waveform peak minus c tau / 2), <= R0.
    """

    hard_range_m: np.ndarray
    integral_s_m2: np.ndarray
    peak_range_m: np.ndarray

    @property
    def plateau_s_m2(self) -> float:
        """The integral for distant targets and sky rays."""
        return float(self.integral_s_m2[-1])

    @property
    def plateau_peak_m(self) -> float:
        return float(self.peak_range_m[-1])


@lru_cache(maxsize=64)
def soft_target_table(
    alpha_per_m: float,
    pulse_half_width_ns: float = 20.0,
    overlap_start_m: float = 0.9,
    overlap_full_m: float = 1.0,
) -> SoftTargetTable:
    """Tabulate the soft-target integral once per extinction and sensor pulse.

    Writing the time integral over the scatterer range r turns it into a
    convolution, ``I(R; R0) = (2 / c) sum_r k(R - r) g(r) [r < R0] dr`` with
    the pulse ``k(u) = sin^2(pi u / (c tau))`` on [0, c tau] and
    ``g(r) = exp(-2 alpha r) xi(r) / r^2``. Targets beyond the untruncated
    peak do not change the peak, so only R0 up to it needs the truncated sums
    (a cumulative sum over r for every R).

    Returns
    -------
    SoftTargetTable
    """
    dr = _TABLE_STEP_M
    pulse_m = SPEED_OF_LIGHT_M_S * pulse_half_width_ns * 1e-9
    r = (np.arange(int((overlap_full_m + pulse_m + 30.0) / dr)) + 0.5) * dr
    overlap = np.clip((r - overlap_start_m) / (overlap_full_m - overlap_start_m), 0.0, 1.0)
    g = np.exp(-2.0 * alpha_per_m * r) * overlap / r**2
    kernel = np.sin(np.pi * np.arange(int(pulse_m / dr) + 1) * dr / pulse_m) ** 2
    scale = 2.0 / SPEED_OF_LIGHT_M_S * dr
    waveform = np.convolve(g, kernel)[: len(r)] * scale
    peak = int(np.argmax(waveform))

    # Truncated targets R0 = r[j] + dr/2 < r[peak]: rows R, columns r.
    rows = np.arange(peak + len(kernel))
    lag = rows[:, None] - np.arange(peak)[None, :]
    inside = (lag >= 0) & (lag < len(kernel))
    terms = np.where(inside, kernel[np.clip(lag, 0, len(kernel) - 1)], 0.0) * g[None, :peak]
    truncated = np.cumsum(terms, axis=1) * scale  # [R, j]: scatterers r[0..j]
    hard = np.append(r[:peak] + dr / 2, r[peak])
    integral = np.append(truncated.max(axis=0), waveform[peak])
    peak_r = np.append(r[truncated.argmax(axis=0)], r[peak]) - pulse_m / 2
    return SoftTargetTable(hard, integral, np.clip(peak_r, 0.0, hard))


def _table(params: FogParams) -> SoftTargetTable:
    return soft_target_table(
        params.extinction_per_m,
        params.pulse_half_width_ns,
        params.overlap_start_m,
        params.overlap_full_m,
    )


def soft_power_scale(params: FogParams) -> float:
    """Factor turning the integral (s/m^2) into soft-target power (intensity / R^2 units)."""
    return (
        params.backscatter_gain * math.pi * SPEED_OF_LIGHT_M_S / 2.0 * params.backscatter_per_m_sr
    )


def median_fog_margin(params: FogParams, sensor: SensorCalibration) -> float:
    """Median margin of the fog return of a sky ray (or a target beyond ~5 m)."""
    if params.is_identity():
        return 0.0
    return soft_power_scale(params) * _table(params).plateau_s_m2 / sensor.threshold_power_m2


def crossover_range_m(signal, params: FogParams, sensor: SensorCalibration) -> np.ndarray:
    """Range beyond which fog outshines a hard target of ``signal`` (median margins).

    ``signal`` is reflectivity x backscatter (cos(incidence) for a
    Lambertian surface). Closed form: the hard target's mean margin
    ``(s / rho_ref)(R_ref / R)^2 exp(-2 alpha R)`` equals the median fog
    margin ``q_fog`` at ``R* = W(alpha R_ref sqrt(s / (rho_ref q_fog))) / alpha``
    (Lambert W).
    Whether the ray then returns fog or nothing depends on ``q_fog >= 1``;
    compare :meth:`SensorCalibration.range_at_margin` with margin 1 for the
    hard target's own detection limit.
    """
    q_fog = median_fog_margin(params, sensor)
    if q_fog == 0.0:
        return np.full(np.shape(signal), np.inf)
    return sensor.range_at_margin(signal, params.extinction_per_m, q_fog)


def pulse_sigma(params: FogParams) -> float:
    """Std of ln(power) of one pulse's fog return: patchiness and speckle (see above)."""
    return math.hypot(params.fluctuation_sigma, SPECKLE_SIGMA)


def _no_fog_probability(q_median, contest, sigma):
    """P(fog does not outshine ``contest``): the log-normal CDF at ``contest / q_median``."""
    with np.errstate(divide="ignore"):
        return ndtr(np.log(contest / q_median) / np.float32(sigma)).astype(np.float32)


def _no_fog_probabilities(q_median, contest, sigma, plateau) -> np.ndarray:
    """:func:`_no_fog_probability` per candidate, once for the many that share one value.

    The open rays beyond the fog's depth with nothing to beat but the
    threshold (contest 1, median margin the plateau: the sky, weak returns;
    about 60 % of a car sweep's candidates in fog 50 m) share one
    probability; numpy's float32 logarithm gives it for one element as
    inside an array.
    """
    one = np.ones(1, np.float32)
    shared = _no_fog_probability(plateau * one, one, sigma)[0]
    p = np.full(len(contest), shared, np.float32)
    other = np.flatnonzero((contest != one[0]) | (q_median != plateau))
    p[other] = _no_fog_probability(q_median[other], contest[other], sigma)
    return p


def _candidates(margin, two_way, hard_range_m, max_range_m, reach, overlap_start_m):
    """The rays fog could outshine, with their attenuated margins, contests and open ends.

    Parameters
    ----------
    margin, two_way, hard_range_m : ndarray, shape (n,), float32
        Each ray's realised margin (0: no return), ``exp(-2 alpha R)`` and
        first hard surface's range (inf: none).
    max_range_m, reach, overlap_start_m : numpy.float32
        The rated range; the contest beyond which fog is negligible; where
        the beam's overlap with the receiver begins.

    Returns
    -------
    q_hard : ndarray, shape (n,), float32
        ``margin * two_way``.
    candidate : ndarray of intp, shape (k,), ascending
        The rays with ``max(q_hard, 1) < reach`` whose open part ends beyond
        the overlap's start.
    contest, end_m : ndarray, shape (k,), float32
        Their ``max(q_hard, 1)`` and ``min(hard_range_m, max_range_m)``.
    """
    if not compiled.enabled():
        q_hard = margin * two_way
        contest = np.maximum(q_hard, np.float32(1.0))
        end = np.minimum(hard_range_m, max_range_m)
        candidate = np.flatnonzero((contest < reach) & (end > overlap_start_m))
        return q_hard, candidate, contest[candidate], end[candidate]
    n = len(margin)
    q_hard, contest, end = (np.empty(n, np.float32) for _ in range(3))
    candidate = np.empty(n, np.intp)
    k = _candidates_kernel(margin, two_way, hard_range_m, max_range_m, reach, overlap_start_m,
                           q_hard, candidate, contest, end)  # fmt: skip
    return q_hard, candidate[:k], contest[:k], end[:k]


@compiled.jit
def _candidates_kernel(margin, two_way, hard_range_m, max_range_m, reach, overlap_start_m,
                       q_hard, candidate, contest, end):  # fmt: skip
    """:func:`_candidates` ray by ray (float32 throughout); returns how many are candidates."""
    one = np.float32(1.0)
    k = 0
    for i in range(margin.size):
        q = margin[i] * two_way[i]
        q_hard[i] = q
        c = max(q, one)
        e = min(hard_range_m[i], max_range_m)
        candidate[k], contest[k], end[k] = i, c, e
        k += (c < reach) & (e > overlap_start_m)
    return k


def transform(
    returns: Returns,
    image: RangeImage,
    params: FogParams,
    rng: np.random.Generator,
    context: WeatherContext,
) -> Returns:
    """Array-level fog (see the module docstring); the input arrays are not modified."""
    if params.is_identity():
        return returns
    cal = image.calibration
    table = _table(params)
    flat = returns.flat()
    n = flat.range_m.size
    # One uniform per ray whatever the parameters (common random numbers across
    # visibilities) decides whether fog outshines the ray's return.
    u = draws.uniform(rng, n)
    sigma = pulse_sigma(params)
    plateau = np.float32(median_fog_margin(params, cal))

    is_hit = flat.source != int(Source.NONE)
    two_way = np.exp(np.float32(-2.0 * params.extinction_per_m) * flat.range_m)  # 0 for sky
    # The fog lies on the open part of the ray, in front of its first hard surface;
    # beyond the margin ``reach`` it beats the target with a negligible probability.
    reach = plateau * np.float32(math.exp(-sigma * ndtri(NEGLIGIBLE_PROBABILITY)))
    q_hard, candidate, contest, r_end = _candidates(
        flat.margin,
        two_way,
        image.hard_range_m.reshape(-1),
        np.float32(cal.max_range_m),
        reach,
        np.float32(params.overlap_start_m),
    )
    q_median = np.full(len(candidate), plateau, dtype=np.float32)
    near = np.flatnonzero(r_end < table.hard_range_m[-1])
    q_median[near] *= (
        np.interp(r_end[near], table.hard_range_m, table.integral_s_m2) / table.plateau_s_m2
    ).astype(np.float32)
    u_cand = u[candidate]
    no_fog = _no_fog_probabilities(q_median, contest, sigma, plateau)
    wins = np.flatnonzero(u_cand >= no_fog)
    fog_rays, fog_end, u_win = candidate[wins], r_end[wins], u_cand[wins]
    # The pulse's power given that fog won: the log-normal quantile of u, which is at least
    # the contest it won exactly (float32 rounding can put it a few ulps under).
    q_fog = q_median[wins] * np.exp(np.float32(sigma) * ndtri(u_win).astype(np.float32))
    q_fog = np.maximum(q_fog, contest[wins])
    peak = np.full(len(fog_rays), table.plateau_peak_m, dtype=np.float32)
    near = np.flatnonzero(fog_end < table.hard_range_m[-1])
    peak[near] = np.interp(fog_end[near], table.hard_range_m, table.peak_range_m)
    spread = np.minimum(np.float32(params.range_spread_m), fog_end - peak)
    fog_range = (peak + spread * draws.beta_2(rng, 20.0, len(fog_rays))).astype(np.float32)
    # Closer than the sensor's minimum range, the fog is not reported (the ray keeps its return).
    seen = np.flatnonzero((fog_range >= cal.min_range_m) & (fog_range < fog_end))
    fog_rays, fog_range, q_fog = fog_rays[seen], fog_range[seen], q_fog[seen]
    won = np.zeros(n, dtype=bool)
    won[fog_rays] = True
    lost = np.flatnonzero(is_hit & ~won & (q_hard < 1.0))
    fog_power = q_fog * np.float32(cal.threshold_power_m2)
    fog_intensity = draws.intensity(cal, rng, fog_power, fog_range)

    out = returns.copy()
    o = out.flat()
    o.intensity[...] = cal.attenuated_intensity(flat.intensity, two_way)
    o.margin[...] = q_hard
    o.set(fog_rays, fog_range, fog_intensity, q_fog, Source.FOG)
    o.drop(lost)
    return out


def fog(
    image: RangeImage, params: FogParams, rng: np.random.Generator, context: WeatherContext
) -> RangeImage:
    """Fog on one sweep; returns a new range image (the input is untouched).

    Parameters
    ----------
    image : RangeImage
        Shape (B, A); misses (range inf) can return fog.
    params : FogParams
    rng : numpy.random.Generator
        Draws B * A uniforms (the fog decisions), then one Beta and one
        normal (intensity noise) per fog return.
    context : WeatherContext
        Not used (the range image carries the calibration).
    """
    return on_image(transform, image, params, rng, context)
