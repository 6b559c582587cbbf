"""Precipitation particles in the beam: the strongest-return decision, analytically.

Shared by rain and snow. This is LISA's hybrid Monte Carlo (Kilic et al.
2021, repository velatkilic/LISA, ``pylisa/lisa.py::lisa_mc``) done in closed
form, so that no drops are sampled per ray:

* particles with diameter D >= ``min_diameter_mm`` fill space uniformly
  with number density n (m^-3); D - D_min is exponential with rate Lambda
  (the Marshall-Palmer / Gunn-Marshall / Sekhon-Srivastava shape);
* the beam is a cone of full divergence theta: at range r its diameter is
  ``D_b = theta r`` and a particle blocks the fraction ``min((D/D_b)^2, 1)``;
* a particle at r returns power ``rho exp(-2 alpha r) min((D/D_b)^2, 1) / r^2``
  (rho its effective reflectivity, alpha the medium's extinction), i.e. at
  least p when ``D >= D_p(r) = theta r^2 sqrt(p exp(2 alpha r) / rho)``;
* particles in front of the target at R0 (beyond the blind range) form a
  Poisson process, so the number that return at least p is Poisson with mean
  ``Lambda(p, R0) = integral n exp(-Lambda max(D_p - D_min, 0)) pi theta^2 r^2 / 4 dr``.

The sensor reports the strongest return: a particle wins if one returns more
than both the (attenuated) hard target and the threshold, ``p* = max(p_hard,
P_min)``, which happens with probability ``1 - exp(-Lambda(p*, R0))``. The
integral is tabulated once per population on a (log p, r) grid and
interpolated per ray. The winner's range is drawn from the normalised
integrand (the range of a particle above p*; exact when one exists, and the
nearest of several is favoured anyway by the r^-4 power law), its diameter
from the memoryless tail ``max(D_p, D_min) + Exp(Lambda)``.

Otherwise the hard target survives with power ``exp(-2 alpha R0)`` times its
clear-air value (gradually near the threshold) and gets extra range noise,
or the ray is lost.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from sim.scan import Source
from weather.context import SensorCalibration
from weather.returns import Returns

_LOG10_P_MIN, _LOG10_P_MAX, _P_PER_DECADE = -10.0, 0.0, 20
_R_RATIO = 1.02
_R_MAX_M = 400.0


@dataclass(frozen=True)
class Population:
    """A cloud of precipitation particles with an exponential size distribution.

    Attributes
    ----------
    number_density_m3 : float
        Particles per m^3 with D >= min_diameter_mm.
    min_diameter_mm : float
    slope_per_mm : float
        Rate Lambda of the exponential tail of D (1/mm).
    reflectivity : float
        Effective Lambertian reflectivity of one particle.
    extinction_per_m : float
        Extinction of the medium (attenuates hard targets and particle returns).
    """

    number_density_m3: float
    min_diameter_mm: float
    slope_per_mm: float
    reflectivity: float
    extinction_per_m: float


@dataclass(frozen=True)
class ScatterTable:
    """``Lambda(p, R0)`` on a grid: log10 p uniform, r geometric.

    Attributes
    ----------
    log10_power : ndarray, shape (P,)
    range_m : ndarray, shape (R,)
    expected : ndarray, shape (P, R)
        Expected number of particles returning at least p in front of R0.
    keys : ndarray, shape (P * R,)
        Each row of ``expected`` normalised to [0, 1], plus its row index:
        increasing overall, for inverting all rows with one binary search.
    """

    log10_power: np.ndarray
    range_m: np.ndarray
    expected: np.ndarray
    keys: np.ndarray

    def lookup(self, power_m2: np.ndarray, range_m: np.ndarray) -> np.ndarray:
        """Bilinear interpolation of ``Lambda`` (clamped to the grid), shape of the inputs."""
        n_p, n_r = self.expected.shape
        fp = (np.log10(power_m2) - self.log10_power[0]) * _P_PER_DECADE
        fp = np.clip(fp, 0.0, n_p - 1.000001)
        fr = np.log(np.maximum(range_m, self.range_m[0]) / self.range_m[0]) / math.log(_R_RATIO)
        fr = np.clip(fr, 0.0, n_r - 1.000001)
        ip, ir = fp.astype(np.intp), fr.astype(np.intp)
        wp, wr = fp - ip, fr - ir
        flat = self.expected.ravel()
        base = ip * n_r + ir
        low = flat[base] * (1 - wr) + flat[base + 1] * wr
        high = flat[base + n_r] * (1 - wr) + flat[base + n_r + 1] * wr
        return low * (1 - wp) + high * wp

    def sample_range(self, power_m2: np.ndarray, range_m: np.ndarray, u: np.ndarray):
        """Ranges of particles returning at least ``power_m2`` in front of ``range_m``.

        Inverts the cumulative integrand of the nearest power row at the
        fraction ``u`` of its value at ``range_m``.
        """
        n_p, n_r = self.expected.shape
        row = np.clip(
            np.rint((np.log10(power_m2) - self.log10_power[0]) * _P_PER_DECADE), 0, n_p - 1
        ).astype(np.intp)
        keys = self.keys
        fraction = np.interp(
            np.log(np.maximum(range_m, self.range_m[0])), np.log(self.range_m), np.arange(n_r)
        )
        col = np.minimum(fraction.astype(np.intp), n_r - 2)
        w = fraction - col
        at_r0 = keys[row * n_r + col] * (1 - w) + keys[row * n_r + col + 1] * w - row
        j = np.searchsorted(keys, row + u * at_r0)
        j = np.clip(j, row * n_r + 1, row * n_r + n_r - 1)
        lo, hi = keys[j - 1] - row, keys[j] - row
        t = np.where(hi > lo, (u * at_r0 - lo) / np.maximum(hi - lo, 1e-300), 0.0)
        r_lo, r_hi = self.range_m[j - 1 - row * n_r], self.range_m[j - row * n_r]
        return r_lo + np.clip(t, 0.0, 1.0) * (r_hi - r_lo)


def threshold_diameter_mm(population: Population, divergence_rad: float, power_m2, range_m):
    """Smallest diameter (mm) whose return reaches ``power_m2`` at ``range_m``."""
    return (
        1e3
        * divergence_rad
        * range_m**2
        * np.sqrt(
            power_m2 * np.exp(2.0 * population.extinction_per_m * range_m) / population.reflectivity
        )
    )


def particle_power_m2(population: Population, divergence_rad: float, diameter_mm, range_m):
    """Power returned by a particle of ``diameter_mm`` at ``range_m`` (intensity / R^2 units)."""
    blocked = np.minimum((diameter_mm / (1e3 * divergence_rad * range_m)) ** 2, 1.0)
    return (
        population.reflectivity
        * np.exp(-2.0 * population.extinction_per_m * range_m)
        * blocked
        / range_m**2
    )


@lru_cache(maxsize=64)
def scatter_table(
    population: Population, divergence_rad: float, blind_range_m: float
) -> ScatterTable:
    """Tabulate ``Lambda(p, R0)`` once per population and beam (see the module docstring)."""
    log10_p = np.arange(_LOG10_P_MIN, _LOG10_P_MAX + 0.5 / _P_PER_DECADE, 1.0 / _P_PER_DECADE)
    n_r = int(math.ceil(math.log(_R_MAX_M / blind_range_m) / math.log(_R_RATIO))) + 1
    r = blind_range_m * _R_RATIO ** np.arange(n_r)
    p = 10.0 ** log10_p[:, None]
    d_p = threshold_diameter_mm(population, divergence_rad, p, r[None, :])
    # No particle, however large, returns more than a fully blocked beam.
    reachable = p <= population.reflectivity * np.exp(-2 * population.extinction_per_m * r) / r**2
    tail = np.exp(-population.slope_per_mm * np.maximum(d_p - population.min_diameter_mm, 0.0))
    rate = population.number_density_m3 * tail * reachable * math.pi / 4 * divergence_rad**2 * r**2
    cumulative = np.concatenate(
        [
            np.zeros((len(log10_p), 1)),
            np.cumsum((rate[:, 1:] + rate[:, :-1]) / 2 * np.diff(r), axis=1),
        ],
        axis=1,
    )
    total = np.maximum(cumulative[:, -1:], 1e-300)
    keys = (cumulative / total + np.arange(len(log10_p))[:, None]).ravel()
    return ScatterTable(log10_p, r, cumulative, keys)


def scatter_probability(
    population: Population,
    sensor: SensorCalibration,
    blind_range_m: float,
    power_m2,
    range_m,
) -> np.ndarray:
    """Probability that a particle outshines ``power_m2`` (and the threshold) before ``range_m``."""
    table = scatter_table(population, sensor.beam_divergence_rad, blind_range_m)
    p = np.maximum(np.asarray(power_m2, dtype=float), sensor.threshold_power_m2)
    return -np.expm1(-table.lookup(p, np.asarray(range_m, dtype=float)))


def transform(
    returns: Returns,
    population: Population,
    source: Source,
    blind_range_m: float,
    extra_noise_m: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray],
    rng: np.random.Generator,
    sensor: SensorCalibration,
) -> Returns:
    """Strongest-return decision between each ray's target and the particles in front.

    Parameters
    ----------
    returns : Returns
        The sweep before this effect (not modified).
    population : Population
    source : Source
        Label of particle returns (RAIN, SNOW).
    blind_range_m : float
        Particles closer than this are not seen (bistatic overlap).
    extra_noise_m : callable
        ``(range_m, margin, clear_margin) -> sigma_m`` of the range noise added
        to surviving hard returns, shapes (n,).
    rng : numpy.random.Generator
        Draws B * A uniforms twice, then per particle return one uniform and
        one exponential, and per surviving return one normal.
    sensor : SensorCalibration

    Returns
    -------
    Returns
    """
    r0 = returns.range_m
    hit = returns.source != Source.NONE
    two_way = np.exp(np.float32(-2.0 * population.extinction_per_m) * r0)
    q_clear = sensor.clear_margin(returns.intensity, r0)
    q_hard = q_clear * two_way
    p_min = np.float32(sensor.threshold_power_m2)
    contest = np.maximum(q_hard, np.float32(1.0)) * p_min
    u_scatter = rng.random(r0.shape, dtype=np.float32)
    u_detect = rng.random(r0.shape, dtype=np.float32)

    table = scatter_table(population, sensor.beam_divergence_rad, blind_range_m)
    expected = table.lookup(contest, r0)
    scattered = u_scatter < -np.expm1(-expected)

    # The winning particle: range, diameter, power.
    p_win, r_lim = contest[scattered], r0[scattered]
    r_part = table.sample_range(p_win, r_lim, rng.random(len(p_win)))
    divergence = sensor.beam_divergence_rad
    diameter = (
        np.maximum(
            threshold_diameter_mm(population, divergence, p_win, r_part), population.min_diameter_mm
        )
        + rng.standard_exponential(len(p_win)) / population.slope_per_mm
    )
    power = particle_power_m2(population, divergence, diameter, r_part)
    r_part = r_part.astype(np.float32)

    hard = hit & ~scattered
    survive = sensor.survives(q_clear[hard], two_way[hard], u_detect[hard])
    kept = np.zeros_like(hit)
    kept[hard] = survive
    sigma = extra_noise_m(r0[kept], q_hard[kept], q_clear[kept])
    noisy = r0[kept] + sigma * rng.standard_normal(int(kept.sum()), dtype=np.float32)

    out = returns.copy()
    out.intensity[...] = returns.intensity * two_way
    out.range_m[kept] = np.maximum(noisy, np.float32(sensor.min_range_m))
    out.drop(hard & ~kept)
    out.set(scattered, r_part, sensor.intensity_of(power.astype(np.float32), r_part), source)
    return out


def snr_noise_m(sensor: SensorCalibration):
    """LISA's range noise ``dR / sqrt(2 SNR)``, minus what the clear-air return already had."""
    var = np.float32(sensor.range_accuracy_m**2 / 2)

    def sigma(range_m, margin, clear_margin):
        return np.sqrt(var * np.maximum(1.0 / margin - 1.0 / clear_margin, 0.0)).astype(np.float32)

    return sigma
