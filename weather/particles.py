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
* particles on the open part of the ray, from the blind range to R0 (the
  ray's first hard surface, its current return, or the rated range,
  whichever comes first) form a Poisson process, so the number that return
  at least p is Poisson with mean
  ``Lambda(p, R0) = integral n exp(-Lambda max(D_p - D_min, 0)) pi theta^2 r^2 / 4 dr``.

The sensor reports the strongest return: a particle wins if one returns more
than both the ray's attenuated return (its realised power) and the
threshold, ``p* = max(p_hard, P_min)``, which happens with probability
``1 - exp(-Lambda(p*, R0))``. A drop is a single, nearly specular scatterer
whose power the beam geometry fixes, so the sensor's surface fluctuation
(``detection_sigma``) does not apply to it. The
integral is tabulated once per population on a (log p, r) grid and
interpolated per ray. The winner's range is drawn from the normalised
integrand (the range of a particle above p*; exact when one exists, and the
nearest of several is favoured anyway by the r^-4 power law), its diameter
from the memoryless tail ``max(D_p, D_min) + Exp(Lambda)``.

A winner is reported only where it really outshines the contest inside the
open part (the tables' interpolation can place one slightly beyond). Its
intensity is the sensor's response to its power, on the scale of hard returns.

Otherwise the ray's return survives if its realised margin times the
two-way loss ``exp(-2 alpha R)`` is still >= 1, with its intensity scaled by
the sensor's response, and gets extra range noise; else the ray is lost.

The quantile inversion of the winners' ranges runs as a numba kernel where
numba is installed (:mod:`sim.compiled`; :meth:`ScatterTable.sample_range`),
otherwise as its numpy twin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from sim import compiled
from sim.lidar_data import RangeImage, SensorCalibration, Source
from weather import draws
from weather.returns import Returns

_LOG10_P_MIN, _LOG10_P_MAX, _P_PER_DECADE = -10.0, 0.0, 20
_R_RATIO = 1.02
_R_MAX_M = 400.0
_QUANTILES = 256
#: Range noise below half the 2 mm resolution of Velodyne packets is not drawn.
_NOISE_FLOOR_M = 1e-3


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
    fraction : ndarray, shape (P, R)
        Each row of ``expected`` over its last value (the cumulative
        distribution of a particle's range above p, for an endless ray).
    quantile_m : ndarray, shape (P, Q + 1)
        Ranges at the fractions 0, 1/Q, ..., 1 of each row.
    endless_probability : ndarray, shape (P,), float32
        ``1 - exp(-Lambda(p, inf))``: the scatter probability of a ray
        without a target, an upper bound for any target range.
    """

    log10_power: np.ndarray
    range_m: np.ndarray
    expected: np.ndarray
    fraction: np.ndarray
    quantile_m: np.ndarray
    endless_probability: np.ndarray

    def _row(self, power_m2: np.ndarray) -> np.ndarray:
        """Fractional row index of ``power_m2`` in the log-power grid."""
        return (np.log10(power_m2) - np.float32(self.log10_power[0])) * np.float32(_P_PER_DECADE)

    def _column(self, range_m: np.ndarray) -> np.ndarray:
        """Fractional column index of ``range_m`` in the geometric range grid (clamped)."""
        fr = np.log(np.maximum(range_m, self.range_m[0]) / self.range_m[0]) / math.log(_R_RATIO)
        return np.minimum(fr, len(self.range_m) - 1.000001)

    def _bound(self, row: np.ndarray) -> np.ndarray:
        """Upper bound of the scatter probability at any range, given :meth:`_row` of p.

        The endless ray's probability in the grid row at or below p.
        """
        return self.endless_probability[np.clip(row, 0, len(self.log10_power) - 1).astype(np.intp)]

    def endless_scatter(self, power_m2: float) -> float:
        """Scatter probability of a ray without a target against ``power_m2``."""
        return float(-np.expm1(-self.lookup(np.array([power_m2]), np.array([np.inf]))[0]))

    def lookup(self, power_m2: np.ndarray, range_m: np.ndarray) -> np.ndarray:
        """Bilinear interpolation of ``Lambda`` (clamped to the grid), shape of the inputs."""
        return self._interpolate(self._row(power_m2), range_m)

    def _interpolate(self, row: np.ndarray, range_m: np.ndarray) -> np.ndarray:
        """:meth:`lookup` given the fractional rows of :meth:`_row`."""
        n_p, n_r = self.expected.shape
        fp = np.clip(row, 0.0, n_p - 1)
        fr = self._column(range_m)
        ip, ir = np.minimum(fp.astype(np.intp), n_p - 2), fr.astype(np.intp)
        wp, wr = fp - ip, fr - ir
        flat = self.expected.ravel()
        base = ip * n_r + ir
        low = flat[base] * (1 - wr) + flat[base + 1] * wr
        high = flat[base + n_r] * (1 - wr) + flat[base + n_r + 1] * wr
        return low * (1 - wp) + high * wp

    def sample_range(self, power_m2: np.ndarray, range_m: np.ndarray, u: np.ndarray):
        """Ranges of particles returning at least ``power_m2`` in front of ``range_m``.

        In the nearest power row, the fraction ``u`` of the cumulative
        integrand up to ``range_m`` is inverted with the row's quantile table.
        """
        row, column = self._row(power_m2), self._column(range_m)
        if compiled.enabled():
            return _sample_range_kernel(row, column, u, self.fraction, self.quantile_m)
        return self._sample_range(row, column, u)

    def _sample_range(self, row: np.ndarray, column: np.ndarray, u: np.ndarray) -> np.ndarray:
        """:meth:`sample_range` given :meth:`_row` and :meth:`_column` (the kernel's twin)."""
        n_p, n_r = self.expected.shape
        row = np.clip(np.rint(row), 0, n_p - 1).astype(np.intp)
        col = column.astype(np.intp)
        w = column - col
        fraction = self.fraction.ravel()
        at_r0 = fraction[row * n_r + col] * (1 - w) + fraction[row * n_r + col + 1] * w
        n_q = self.quantile_m.shape[1] - 1
        fq = u * at_r0 * n_q
        iq = np.minimum(fq.astype(np.intp), n_q - 1)
        wq = fq - iq
        quantiles = self.quantile_m.ravel()
        base = row * (n_q + 1) + iq
        return quantiles[base] * (1 - wq) + quantiles[base + 1] * wq


@compiled.jit
def _sample_range_kernel(row, column, u, fraction, quantile):
    """:meth:`ScatterTable._sample_range`, one particle at a time (the same float64 operations)."""
    n_p = fraction.shape[0]
    n_q = quantile.shape[1] - 1
    out = np.empty(u.size)
    for i in range(u.size):
        r = int(min(max(np.rint(row[i]), 0.0), n_p - 1))
        col = int(column[i])
        w = column[i] - col
        at_r0 = fraction[r, col] * (1 - w) + fraction[r, col + 1] * w
        fq = u[i] * at_r0 * n_q
        iq = min(int(fq), n_q - 1)
        wq = fq - iq
        out[i] = quantile[r, iq] * (1 - wq) + quantile[r, iq + 1] * wq
    return out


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
    fraction = cumulative / np.maximum(cumulative[:, -1:], 1e-300)
    levels = np.linspace(0.0, 1.0, _QUANTILES + 1)
    quantile = np.array([np.interp(levels, row, r) for row in fraction])
    endless = (-np.expm1(-cumulative[:, -1])).astype(np.float32)
    return ScatterTable(log10_p, r, cumulative, fraction, quantile, endless)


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


class RangeNoise(NamedTuple):
    """Extra range noise of surviving hard returns (beyond their clear-air noise).

    ``sigma = per_metre * R0 + sqrt(snr_variance_m2 * max(1 / q - 1 / q0, 0))`` in
    metres for a return at range R0 with margin q (q0 in clear air): Goodin's
    proportional noise, LISA's SNR noise ``dR / sqrt(2 SNR)``, or both.
    """

    per_metre: float = 0.0
    snr_variance_m2: float = 0.0

    def sigma_m(self, range_m, margin, clear_margin) -> np.ndarray:
        """Sigma (m), float32, shape of the inputs (margins > 0)."""
        excess = np.maximum(1.0 / margin - 1.0 / clear_margin, 0.0)
        return np.float32(self.per_metre) * range_m + np.sqrt(
            np.float32(self.snr_variance_m2) * excess
        )


class _Rays(NamedTuple):
    """What the decision needs per ray, flat, shape (n,) each (float32 unless noted)."""

    u: np.ndarray  # one uniform: the scatter decision
    end_m: np.ndarray  # where the open part of the ray ends (particles lie before it)
    range_m: np.ndarray  # range of the ray's return (inf: none)
    source: np.ndarray  # uint8
    q_clear: np.ndarray  # realised margin of the return before this effect (0: none)
    q_hard: np.ndarray  # after the medium's two-way loss
    contest: np.ndarray  # power a particle must beat, max(q_hard, 1) * P_min
    row: np.ndarray  # table._row(contest)
    endless: np.ndarray  # bool: nothing to beat before the rated range (a shared lookup)


class _Contests(NamedTuple):
    """Per ray, flat, shape (n,) each (float32 unless noted): what a particle must beat."""

    end_m: np.ndarray  # where the ray's open part ends: min(hard range, rated range, return)
    q_hard: np.ndarray  # the return's margin after the two-way loss (0: none)
    contest: np.ndarray  # max(q_hard, 1) * P_min
    endless: np.ndarray  # bool: end_m at the rated range and no return
    above: np.ndarray  # intp, ascending: the rays whose contest is not P_min itself


def _contests(margin, range_m, hard_range_m, two_way, p_min, reach) -> _Contests:
    """The rays' contests, in one compiled pass where numba is installed (the same float32s).

    Parameters
    ----------
    margin, range_m : ndarray, shape (n,), float32
        Realised margins (0 where there is no return) and ranges (inf).
    hard_range_m : ndarray, shape (n,), float32
        Range of each ray's first hard surface (inf: none).
    two_way : ndarray, shape (n,), float32
        ``exp(-2 alpha R)`` of each return (0 where there is none).
    p_min, reach : numpy.float32
        The sensor's threshold power and rated range.
    """
    if not compiled.enabled():
        end = np.minimum(np.minimum(hard_range_m, reach), range_m)
        q_hard = margin * two_way
        contest = np.maximum(q_hard, np.float32(1.0)) * p_min
        endless = (end >= reach) & (q_hard == 0)
        return _Contests(end, q_hard, contest, endless, np.flatnonzero(contest != p_min))
    n = len(margin)
    out = _Contests(*(np.empty(n, np.float32) for _ in range(3)), np.empty(n, bool),
                    np.empty(n, np.intp))  # fmt: skip
    k = _contests_kernel(margin, range_m, hard_range_m, two_way, p_min, reach, *out)
    return out._replace(above=out.above[:k])


@compiled.jit
def _contests_kernel(margin, range_m, hard_range_m, two_way, p_min, reach,
                     end, q_hard, contest, endless, above):  # fmt: skip
    """:func:`_contests` ray by ray; returns how many rays contest more than ``p_min``."""
    one = np.float32(1.0)
    k = 0
    for i in range(margin.size):
        e = min(min(hard_range_m[i], reach), range_m[i])
        q = margin[i] * two_way[i]
        c = max(q, one) * p_min
        end[i], q_hard[i], contest[i] = e, q, c
        endless[i] = (e >= reach) & (q == 0)
        above[k] = i
        k += c != p_min
    return k


def _contest_rows(table: ScatterTable, contests: _Contests, p_min: np.float32) -> np.ndarray:
    """``table._row(contest)``, with one logarithm for the rays that contest P_min itself.

    Every ray without a return stronger than P_min (the sky, weak returns:
    about half of a sweep) contests exactly ``p_min``; its row is that of
    ``p_min``, computed once (numpy's float32 logarithm gives the same value
    for one element as inside an array).
    """
    contest = contests.contest
    rows = np.full(contest.shape, table._row(np.array([p_min], np.float32))[0], np.float32)
    rows[contests.above] = table._row(contest[contests.above])
    return rows


def _below_bound(table: ScatterTable, u: np.ndarray, row: np.ndarray) -> np.ndarray:
    """Indices (ascending) of the rays whose uniform lies under :meth:`ScatterTable._bound`.

    Parameters
    ----------
    table : ScatterTable
    u : ndarray, shape (n,), float32
        Each ray's uniform draw.
    row : ndarray, shape (n,), float32
        :meth:`ScatterTable._row` of each ray's contest.

    Returns
    -------
    ndarray of intp, shape (k,)
    """
    if compiled.enabled():
        return _below_bound_kernel(u, row, table.endless_probability)
    return np.flatnonzero(u < table._bound(row))


@compiled.jit
def _below_bound_kernel(u, row, bound):
    """:func:`_below_bound` in one pass (the row clipped and truncated as ``_bound`` does).

    Every index is written and kept only if its ray qualifies: no branch to
    mispredict on rays that qualify about half the time (twice numpy's speed).
    """
    top = len(bound) - 1
    out = np.empty(u.size, np.intp)
    k = 0
    for i in range(u.size):
        r = row[i]
        j = 0 if r < 0 else (top if r > top else int(r))
        out[k] = i
        k += u[i] < bound[j]
    return out[:k]


class _Decision(NamedTuple):
    """Outcome of the strongest-return decision (indices ascending)."""

    win: np.ndarray  # rays whose strongest return is a particle
    lost: np.ndarray  # returns no longer detected
    noisy: np.ndarray  # surviving returns with range noise
    sigma_m: np.ndarray  # float32: its standard deviation


def _decide(rays: _Rays, table: ScatterTable, sky: np.float32, noise) -> _Decision:
    """The decision of every ray.

    Parameters
    ----------
    rays : _Rays
    table : ScatterTable
    sky : numpy.float32
        Scatter probability of an endless ray (against P_min, up to the rated range).
    noise : RangeNoise

    Returns
    -------
    _Decision
    """
    u = rays.u
    # Lambda grows with the range, so its value for an endless ray bounds
    # it: only rays under that bound need the two-dimensional lookup.
    maybe = _below_bound(table, u, rays.row)
    p_scatter = np.full(len(maybe), sky, dtype=np.float32)
    aimed = ~rays.endless[maybe]
    p_scatter[aimed] = -np.expm1(
        -table._interpolate(rays.row[maybe[aimed]], rays.end_m[maybe[aimed]])
    )
    win = maybe[u[maybe] < p_scatter]
    return _Decision(win, *_survivors(rays, win, noise))


def _survivors(rays: _Rays, win: np.ndarray, noise) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The returns no particle outshines: those lost, and those with range noise.

    Parameters
    ----------
    rays : _Rays
    win : ndarray of intp, ascending
        The rays whose strongest return is a particle.
    noise : RangeNoise

    Returns
    -------
    lost, noisy : ndarray of intp, ascending
        Returns whose attenuated margin fell below 1; surviving returns with
        range noise of at least :data:`_NOISE_FLOOR_M`.
    sigma_m : ndarray, shape (len(noisy),), float32
        Their noise (:meth:`RangeNoise.sigma_m`), in one compiled pass where
        numba is installed (the same float32 operations).
    """
    floor = np.float32(_NOISE_FLOOR_M)
    if compiled.enabled():
        n = len(rays.q_hard)
        lost, noisy, sigma = np.empty(n, np.intp), np.empty(n, np.intp), np.empty(n, np.float32)
        n_lost, n_noisy = _survivors_kernel(
            rays.source, win, rays.q_hard, rays.q_clear, rays.range_m,
            np.float32(noise.per_metre), np.float32(noise.snr_variance_m2), floor,
            lost, noisy, sigma,
        )  # fmt: skip
        return lost[:n_lost], noisy[:n_noisy], sigma[:n_noisy]
    hard = rays.source != int(Source.NONE)
    hard[win] = False
    lost = np.flatnonzero(hard & (rays.q_hard < 1.0))
    survive = np.flatnonzero(hard & (rays.q_hard >= 1.0))
    sigma = noise.sigma_m(rays.range_m[survive], rays.q_hard[survive], rays.q_clear[survive])
    keep = sigma >= floor
    return lost, survive[keep], sigma[keep]


@compiled.jit
def _survivors_kernel(source, win, q_hard, q_clear, range_m, per_metre, snr_variance, floor,
                      lost, noisy, sigma):  # fmt: skip
    """:func:`_survivors` ray by ray; returns how many are lost and how many noisy."""
    one, zero = np.float32(1.0), np.float32(0.0)
    w = n_lost = n_noisy = 0
    for i in range(len(q_hard)):
        if w < len(win) and win[w] == i:
            w += 1
            continue
        if source[i] == 0:  # Source.NONE
            continue
        q = q_hard[i]
        if q < one:
            lost[n_lost] = i
            n_lost += 1
        elif q >= one:
            x = one / q - one / q_clear[i]
            s = per_metre * range_m[i] + np.sqrt(snr_variance * (x if x > zero else zero))
            if s >= floor:
                noisy[n_noisy], sigma[n_noisy] = i, s
                n_noisy += 1
    return n_lost, n_noisy


@lru_cache(maxsize=64)
def _sky_scatter(population, divergence_rad, blind_range_m, power_m2, range_m) -> np.float32:
    """Scatter probability against ``power_m2`` up to ``range_m`` (cached)."""
    table = scatter_table(population, divergence_rad, blind_range_m)
    return np.float32(-np.expm1(-table.lookup(np.array([power_m2]), np.array([range_m]))[0]))


def transform(
    returns: Returns,
    population: Population,
    source: Source,
    blind_range_m: float,
    noise: RangeNoise,
    rng: np.random.Generator,
    image: RangeImage,
) -> Returns:
    """Strongest-return decision between each ray's return and the particles in front.

    Particles lie on the open part of each ray, from ``blind_range_m`` to
    where it meets its first hard surface or the rated range (the range
    image's :attr:`~sim.lidar_data.RangeImage.open_end_m`), and in front of the
    ray's current return.

    Parameters
    ----------
    returns : Returns
        The sweep before this effect (not modified).
    population : Population
    source : Source
        Label of particle returns (RAIN, SNOW).
    blind_range_m : float
        Particles closer than this are not seen (bistatic overlap).
    noise : RangeNoise
        Range noise added to surviving returns. Noise below 1 mm (half the 2 mm
        range resolution of Velodyne packets) is not drawn.
    rng : numpy.random.Generator
        Draws one uniform per ray (the scatter decision), then per particle
        return a uniform, an exponential and a normal (intensity noise), and
        per noisy return a normal.
    image : RangeImage
        Supplies the calibration and the rays' open parts.

    Returns
    -------
    Returns
    """
    cal = image.calibration
    flat = returns.flat()
    u = draws.uniform(rng, flat.range_m.size)
    divergence = cal.beam_divergence_rad
    table = scatter_table(population, divergence, blind_range_m)
    p_min = np.float32(cal.threshold_power_m2)
    reach = np.float32(cal.max_range_m)
    sky = _sky_scatter(population, divergence, blind_range_m, float(p_min), float(reach))

    two_way = np.exp(np.float32(-2.0 * population.extinction_per_m) * flat.range_m)
    contests = _contests(
        flat.margin, flat.range_m, image.hard_range_m.reshape(-1), two_way, p_min, reach
    )
    end, q_hard, contest = contests.end_m, contests.q_hard, contests.contest
    rays = _Rays(
        u,
        end,
        flat.range_m,
        flat.source,
        flat.margin,
        q_hard,
        contest,
        _contest_rows(table, contests, p_min),
        contests.endless,
    )
    decision = _decide(rays, table, sky, noise)

    # The winning particles: range, diameter, power.
    win = decision.win
    p_win, r_lim = contest[win].astype(np.float64), end[win]
    r_part = table.sample_range(p_win, r_lim, rng.random(len(win)))
    diameter = (
        np.maximum(
            threshold_diameter_mm(population, divergence, p_win, r_part),
            population.min_diameter_mm,
        )
        + draws.exponential(rng, len(win)) / population.slope_per_mm
    )
    power = particle_power_m2(population, divergence, diameter, r_part).astype(np.float32)
    r_part = r_part.astype(np.float32)
    intensity = draws.intensity(cal, rng, power, r_part)
    # A particle is reported only if it outshines the contest inside the open part
    # (the tables' interpolation can place one just beyond where it could).
    real = (power >= contest[win]) & (r_part >= blind_range_m) & (r_part < r_lim)
    fake = win[~real]
    win, r_part, power, intensity = win[real], r_part[real], power[real], intensity[real]

    out = Returns(
        flat.range_m.copy(),
        cal.attenuated_intensity(flat.intensity, two_way),
        flat.source.copy(),
        flat.object_id.copy(),
        q_hard,
    )
    noisy = decision.noisy
    out.range_m[noisy] = np.maximum(
        flat.range_m[noisy] + decision.sigma_m * draws.normal(rng, len(noisy)),
        np.float32(cal.min_range_m),
    )
    out.drop(decision.lost)
    out.drop(fake[q_hard[fake] < 1.0])  # without its particle, a return too weak is lost
    out.set(win, r_part, intensity, power / p_min, source)
    return Returns(*(a.reshape(returns.range_m.shape) for a in out))


def snr_noise_m(sensor: SensorCalibration) -> RangeNoise:
    """LISA's range noise ``dR / sqrt(2 SNR)``, minus what the clear-air return already had."""
    return RangeNoise(snr_variance_m2=sensor.range_noise_m**2 / 2)
