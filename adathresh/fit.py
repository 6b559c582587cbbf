"""Fitting threshold models: the paper's procedure, and fits that use the ground truth.

The paper's procedure (section III): pre-select detections with a single
threshold (0.5 below 40 m, 0.3 beyond), bin them by distance (0-60 m in 10 m
bins), take each bin's score mean and standard deviation (eqs. 2, 3), and fit
the quadratic of eq. 1 to the bin means so that it stays within one standard
deviation of each mean. Here that is a constrained least-squares problem
solved with SLSQP; the result says which bins' constraints are active.

Beyond the paper, :func:`fit_to_ground_truth` chooses the parameters that
optimise a stated detection objective on labelled data (see
:class:`Objective`) with differential evolution, since rates are piecewise
constant in the parameters and have no useful gradient.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy import optimize

from adathresh.metrics import DEFAULT_BINS_M, MatchTable, Rates
from adathresh.thresholds import (
    CURVE_TOLERANCE,
    PAPER,
    BinnedThreshold,
    QuadraticThreshold,
    ThresholdModel,
    as_distances,
    bin_edges,
    quadratic_extremes,
)
from adathresh.types import InputError


@dataclass(frozen=True)
class PreselectRule:
    """Single thresholds that pick the detections whose scores are binned.

    A detection is used when ``score >= near_threshold`` below ``switch_m``
    and ``score >= far_threshold`` from ``switch_m`` on (paper: 0.5, 0.3, 40 m).
    """

    near_threshold: float = 0.5
    far_threshold: float = 0.3
    switch_m: float = 40.0

    def __post_init__(self):
        for name in ("near_threshold", "far_threshold"):
            value = getattr(self, name)
            if not 0 <= value <= 1:
                raise InputError(f"{name}: must lie in [0, 1], got {value}")
        if not np.isfinite(self.switch_m) or self.switch_m < 0:
            raise InputError(f"switch_m: must be a finite distance >= 0, got {self.switch_m}")

    def mask(self, scores, distance_m) -> np.ndarray:
        """Boolean mask of the pre-selected detections, shape (n,)."""
        d = as_distances(distance_m)
        return np.asarray(scores) >= np.where(
            d < self.switch_m, self.near_threshold, self.far_threshold
        )


@dataclass(frozen=True)
class BinStatistics:
    """Per-bin score statistics (the paper's eqs. 2 and 3).

    Attributes
    ----------
    edges_m : ndarray, shape (m + 1,)
    distance_m : ndarray, shape (m,)
        Mean distance of the bin's detections (the bin centre when empty).
    mean, std : ndarray, shape (m,)
        Score mean and population standard deviation (NaN when empty).
    count : ndarray of int, shape (m,)
    """

    edges_m: np.ndarray
    distance_m: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    count: np.ndarray

    def to_dict(self) -> list[dict]:
        return [
            {
                "bin_m": [float(lo), float(hi)],
                "distance_m": round(float(d), 4),
                "mean": None if n == 0 else round(float(m), 6),
                "std": None if n == 0 else round(float(s), 6),
                "count": int(n),
            }
            for lo, hi, d, m, s, n in zip(
                self.edges_m[:-1],
                self.edges_m[1:],
                self.distance_m,
                self.mean,
                self.std,
                self.count,
                strict=True,
            )
        ]


def bin_statistics(scores, distance_m, edges_m: Sequence[float] = DEFAULT_BINS_M) -> BinStatistics:
    """Score mean, standard deviation and count per distance bin.

    Parameters
    ----------
    scores : array_like, shape (n,)
    distance_m : array_like, shape (n,)
    edges_m : sequence of float
        Strictly increasing bin edges; detections outside are not counted.
    """
    edges = bin_edges(edges_m, "edges_m")
    d = as_distances(distance_m)
    s = np.asarray(scores, dtype=np.float64)
    if s.shape != d.shape:
        raise InputError(f"scores: shape {s.shape} does not match distance_m {d.shape}")
    m = len(edges) - 1
    inside = (d >= edges[0]) & (d < edges[-1])
    idx = np.searchsorted(edges, d[inside], side="right") - 1
    count = np.bincount(idx, minlength=m)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.bincount(idx, s[inside], minlength=m) / count
        sq = np.bincount(idx, s[inside] ** 2, minlength=m) / count
        dist = np.bincount(idx, d[inside], minlength=m) / count
    std = np.sqrt(np.maximum(sq - mean**2, 0.0))
    dist = np.where(count > 0, dist, 0.5 * (edges[:-1] + edges[1:]))
    return BinStatistics(edges, dist, mean, std, count)


@dataclass(frozen=True)
class PaperFit:
    """Result of :func:`fit_paper`.

    Attributes
    ----------
    model : QuadraticThreshold
    stats : BinStatistics
    residual : ndarray, shape (m,)
        Fitted curve minus bin mean at each bin's distance (NaN when empty).
    active : ndarray of bool, shape (m,)
        Bins whose one-standard-deviation constraint binds at the solution.
    constrained : bool
        Whether the plain least-squares fit left some band or [0, 1] (on
        [0, delta]), so that the constraints shaped the result.
    feasible : bool
        Whether a quadratic within every band exists (if not, the result is
        the constrained solver's best compromise and ``active`` marks the
        violated bands).
    """

    model: QuadraticThreshold
    stats: BinStatistics
    residual: np.ndarray
    active: np.ndarray
    constrained: bool
    feasible: bool

    def to_dict(self) -> dict:
        bins = self.stats.to_dict()
        for row, r, a in zip(bins, self.residual, self.active, strict=True):
            row["residual"] = None if np.isnan(r) else round(float(r), 6)
            row["constraint_active"] = bool(a)
        return {
            "method": "paper",
            "bins": bins,
            "constrained": self.constrained,
            "feasible": self.feasible,
        }


def fit_paper(
    scores,
    distance_m,
    rule: PreselectRule = PreselectRule(),
    edges_m: Sequence[float] = DEFAULT_BINS_M,
    delta_m: float | None = None,
    k: float | None = None,
    weighting: Literal["equal", "count"] = "equal",
) -> PaperFit:
    """The paper's fit: a quadratic through the bin means, within one std of each.

    Parameters
    ----------
    scores, distance_m : array_like, shape (n,)
        All detections (before any threshold) and their distances in metres.
    rule : PreselectRule
        Which detections enter the statistics.
    edges_m : sequence of float
        Distance bins (default 0-60 m in 10 m steps).
    delta_m : float, optional
        End of the quadratic's range; default the last bin edge.
    k : float, optional
        Plateau beyond ``delta_m``; default continuous (the curve's value at
        ``delta_m``).
    weighting : {"equal", "count"}
        Weight every bin equally (the paper) or by its number of detections.

    Returns
    -------
    PaperFit
    """
    if weighting not in ("equal", "count"):
        raise InputError(f"weighting: must be 'equal' or 'count', got {weighting!r}")
    scores = np.asarray(scores, dtype=np.float64)
    d = as_distances(distance_m)
    keep = rule.mask(scores, d)
    stats = bin_statistics(scores[keep], d[keep], edges_m)
    used = stats.count > 0
    if used.sum() < 3:
        raise InputError(
            f"fit: needs detections in at least 3 distance bins after pre-selection, got "
            f"{int(used.sum())} (counts per bin: {stats.count.tolist()})"
        )
    scale = float(stats.edges_m[-1])
    u = stats.distance_m[used] / scale
    design = np.column_stack([u**2, u, np.ones_like(u)])
    target = stats.mean[used]
    weight = np.ones_like(target) if weighting == "equal" else stats.count[used].astype(float)
    sw = np.sqrt(weight / weight.sum())
    band = np.where(stats.count[used] >= 2, stats.std[used], np.inf)

    delta = float(stats.edges_m[-1] if delta_m is None else delta_m)
    if not np.isfinite(delta) or delta <= 0:
        raise InputError(f"delta_m: must be a finite distance > 0, got {delta_m}")
    u_delta = delta / scale

    def unit_margins(c):
        """How far the curve stays inside [0, 1] on [0, delta] (both >= 0 when it does)."""
        (lo, _), (hi, _) = quadratic_extremes(c[0], c[1], c[2], u_delta)
        return np.array([lo, 1.0 - hi])

    def unit_margins_jac(c):
        # the extremes' locations move with c, but the value's derivative there is
        # the curve's own (the envelope theorem): [u^2, u, 1]
        (_, u_lo), (_, u_hi) = quadratic_extremes(c[0], c[1], c[2], u_delta)
        return np.array([[u_lo**2, u_lo, 1.0], [-(u_hi**2), -u_hi, -1.0]])

    plain = np.linalg.lstsq(design * sw[:, None], target * sw, rcond=None)[0]
    constrained = bool(
        np.any(np.abs(design @ plain - target) > band) or np.any(unit_margins(plain) < 0)
    )
    coef = plain
    if constrained:
        finite = np.isfinite(band)
        a, lo, hi = design[finite], target[finite] - band[finite], target[finite] + band[finite]
        result = optimize.minimize(
            lambda c: np.sum((sw * (design @ c - target)) ** 2),
            plain,
            jac=lambda c: 2 * design.T @ (sw**2 * (design @ c - target)),
            method="SLSQP",
            constraints=[
                {"type": "ineq", "fun": lambda c: a @ c - lo, "jac": lambda c: a},
                {"type": "ineq", "fun": lambda c: hi - a @ c, "jac": lambda c: -a},
                # a threshold is a score: the curve stays in [0, 1] up to delta
                {"type": "ineq", "fun": unit_margins, "jac": unit_margins_jac},
            ],
            options={"ftol": 1e-14, "maxiter": 500},
        )
        coef = result.x
        # The solver meets constraints to about its tolerance; a curve a hair
        # outside [0, 1] is moved in by that hair rather than rejected.
        margin_lo, margin_hi = unit_margins(coef)
        coef = coef + np.array([0.0, 0.0, max(0.0, -margin_lo) - max(0.0, -margin_hi)])
    residual_used = design @ coef - target
    tol = 1e-6
    feasible = bool(np.all(np.abs(residual_used) <= band + tol))
    residual = np.full(len(stats.count), np.nan)
    residual[used] = residual_used
    active = np.zeros(len(stats.count), bool)
    active[used] = constrained & (np.abs(residual_used) >= band - tol)
    alpha, beta, gamma = coef[0] / scale**2, coef[1] / scale, coef[2]
    model = QuadraticThreshold(float(alpha), float(beta), float(gamma), delta_m=delta, k=k)
    return PaperFit(model, stats, residual, active, constrained, feasible)


@dataclass(frozen=True)
class Objective:
    """What a ground-truth fit optimises.

    ``tradeoff``: minimise |recall - precision| (the paper's criterion);
    ``f1``: maximise F1; ``precision_at_recall``: maximise precision subject
    to recall >= ``recall_target``.
    """

    kind: Literal["tradeoff", "f1", "precision_at_recall"] = "tradeoff"
    recall_target: float = 0.8

    def __post_init__(self):
        if self.kind not in ("tradeoff", "f1", "precision_at_recall"):
            raise InputError(
                f"objective: unknown {self.kind!r}; valid: tradeoff, f1, precision_at_recall"
            )
        if not 0 < self.recall_target <= 1:
            raise InputError(f"recall_target: must lie in (0, 1], got {self.recall_target}")

    @classmethod
    def parse(cls, text: str) -> Objective:
        """``tradeoff``, ``f1`` or ``precision@recall=R``."""
        if text.startswith("precision@recall="):
            try:
                return cls("precision_at_recall", float(text.split("=", 1)[1]))
            except ValueError:
                raise InputError(f"objective: {text!r}: expected precision@recall=R") from None
        return cls(text)  # type: ignore[arg-type]

    def value(self, recall, precision):
        """The objective in its natural direction (lower is better only for tradeoff)."""
        recall, precision = np.asarray(recall, float), np.asarray(precision, float)
        if self.kind == "tradeoff":
            return np.abs(recall - precision)
        if self.kind == "f1":
            total = recall + precision
            return np.where(total > 0, 2 * recall * precision / np.where(total > 0, total, 1), 0.0)
        return precision

    def loss(self, recall, precision):
        """A quantity to minimise.

        Trade-off: |R - P| + 0.01 (1 - F1), so that among the many settings
        that balance recall and precision the better one wins (|R - P| = 0 is
        reached by arbitrarily poor settings too). Precision at a recall
        target: a penalty of 10 per unit of missed recall.
        """
        if self.kind == "tradeoff":
            f1 = Objective("f1").value(recall, precision)
            return self.value(recall, precision) + 0.01 * (1.0 - f1)
        loss = -self.value(recall, precision)
        if self.kind == "precision_at_recall":
            loss = loss + 10.0 * np.maximum(0.0, self.recall_target - np.asarray(recall))
        return loss

    def describe(self) -> str:
        if self.kind == "precision_at_recall":
            return f"precision@recall={self.recall_target:g}"
        return self.kind

    def met(self, recall: float) -> bool:
        """Whether a setting with this recall satisfies the objective's constraint, if any."""
        return self.kind != "precision_at_recall" or recall >= self.recall_target

    def rank(self, recall: float, precision: float) -> tuple:
        """A sort key, larger is better, by the objective *with* its constraint.

        Precision at a recall target: any setting that meets the target ranks
        above every one that misses it; among those that miss it, the higher
        recall ranks first (the closer to the target), among those that meet
        it the higher precision. Raw precision alone would rank a setting
        that gives up recall above one that keeps it.
        """
        value = float(self.value(recall, precision))
        if self.kind == "precision_at_recall":
            return (1, value) if self.met(recall) else (0, float(recall))
        return (-value,) if self.kind == "tradeoff" else (value,)


class _Scorer:
    """Recall and precision of many candidate threshold vectors at once."""

    def __init__(self, table: MatchTable):
        self.table = table
        self.n_gt = len(table.gt_label)
        matched = np.flatnonzero(table.det_gt >= 0)
        order = matched[np.argsort(table.det_gt[matched], kind="stable")]
        self.matched = order
        groups = table.det_gt[order]
        self.starts = np.flatnonzero(np.r_[True, groups[1:] != groups[:-1]]) if len(order) else []

    def rates(self, thresholds: np.ndarray):
        """Recall and precision for thresholds of shape (S, n_det), each shape (S,)."""
        kept = self.table.det_score[None, :] >= thresholds
        n_kept = kept.sum(axis=1)
        if len(self.matched):
            tp = np.logical_or.reduceat(kept[:, self.matched], self.starts, axis=1).sum(axis=1)
        else:
            tp = np.zeros(len(thresholds), np.int64)
        recall = tp / self.n_gt if self.n_gt else np.zeros(len(tp))
        precision = np.where(n_kept > 0, tp / np.maximum(n_kept, 1), 0.0)
        return recall, precision


def _quadratic_from_knots(t0, t_mid, t_end, delta):
    """Alpha, beta, gamma of the quadratic through (0, t0), (delta/2, t_mid), (delta, t_end)."""
    alpha = 2 * (t0 - 2 * t_mid + t_end) / delta**2
    beta = (4 * t_mid - 3 * t0 - t_end) / delta
    return alpha, beta, t0


@dataclass(frozen=True)
class GroundTruthFit:
    """Result of :func:`fit_to_ground_truth`: the model and how it compares to the paper's.

    Attributes
    ----------
    model : ThresholdModel
    objective : Objective
    value, paper_value : float
        The objective's raw value (e.g. precision) for the fit and the paper preset.
    rates, paper_rates : Rates
    reachable_recall : float
        Recall with every detection kept: no threshold can exceed it, so a
        recall target above it cannot be met.
    """

    model: ThresholdModel
    objective: Objective
    value: float
    rates: Rates
    paper_value: float
    paper_rates: Rates
    reachable_recall: float

    @property
    def met(self) -> bool:
        """Whether the fit satisfies the objective's constraint (always True without one)."""
        return self.objective.met(self.rates.recall)

    @property
    def reachable(self) -> bool:
        """Whether any threshold can satisfy the constraint."""
        return self.objective.met(self.reachable_recall)

    @property
    def beats_paper(self) -> bool:
        """Whether the fit ranks above the paper preset by the constrained objective."""
        fit = self.objective.rank(self.rates.recall, self.rates.precision)
        paper = self.objective.rank(self.paper_rates.recall, self.paper_rates.precision)
        return fit > paper

    def to_dict(self) -> dict:
        def entry(value, rates):
            return {
                "objective": round(value, 6),
                "constraint_met": self.objective.met(rates.recall),
                **rates.to_dict(),
            }

        return {
            "method": "ground_truth",
            "objective": self.objective.describe(),
            "reachable_recall": round(self.reachable_recall, 6),
            "fit": entry(self.value, self.rates),
            "paper": entry(self.paper_value, self.paper_rates),
            "fit_beats_paper": self.beats_paper,
        }


def fit_to_ground_truth(
    table: MatchTable,
    objective: Objective = Objective(),
    family: Literal["quadratic", "binned"] = "quadratic",
    rng: np.random.Generator | None = None,
    edges_m: Sequence[float] = DEFAULT_BINS_M,
    delta_bounds_m: tuple[float, float] = (10.0, 80.0),
    maxiter: int = 150,
) -> GroundTruthFit:
    """Choose threshold parameters that optimise ``objective`` on labelled detections.

    Parameters
    ----------
    table : MatchTable
        Detections matched with ``exclusive=False`` (see
        :func:`adathresh.metrics.match_dataset`), so that any subset can be
        scored without matching again.
    objective : Objective
    family : {"quadratic", "binned"}
        The paper's quadratic with delta and k (parametrised by its values
        at 0, delta/2 and delta, each in [0, 1]), or one threshold per bin
        of ``edges_m``.
    rng : numpy.random.Generator
        Required: seeds the differential evolution; same generator state,
        same result (no default: every stream belongs to its caller).
    edges_m : sequence of float
        Bins of the ``binned`` family.
    delta_bounds_m : (float, float)
        Search range of delta for the quadratic.
    maxiter : int
        Generations of differential evolution.
    """
    if len(table.det_score) == 0:
        raise InputError("fit: there are no detections to fit to")
    if len(table.gt_label) == 0:
        raise InputError("fit: there is no ground truth to fit to")
    if not isinstance(rng, np.random.Generator):
        raise InputError(
            "fit: rng must be a numpy.random.Generator (it seeds the search; "
            f"the caller owns the stream), got {type(rng).__name__}"
        )
    scorer = _Scorer(table)
    d = table.det_distance_m
    edges = bin_edges(edges_m, "edges_m")

    if family == "quadratic":
        lo, hi = delta_bounds_m
        if not 0 < lo < hi:
            raise InputError(f"delta_bounds_m: need 0 < low < high, got {delta_bounds_m}")
        bounds = [(0, 1), (0, 1), (0, 1), (lo, hi), (0, 1)]

        def thresholds(x):  # x: (5, S)
            alpha, beta, gamma = _quadratic_from_knots(x[0], x[1], x[2], x[3])
            q = np.clip((alpha[:, None] * d + beta[:, None]) * d + gamma[:, None], 0, 1)
            return np.where(d[None, :] <= x[3][:, None], q, x[4][:, None])

        def outside(x):  # how far each candidate curve leaves [0, 1] on [0, delta]
            (lo, _), (hi, _) = quadratic_extremes(*_quadratic_from_knots(*x[:4]), x[3])
            return np.maximum(0.0, -lo) + np.maximum(0.0, hi - 1.0)

        def build(x):
            alpha, beta, gamma = _quadratic_from_knots(*x[:4])
            return QuadraticThreshold(
                float(alpha), float(beta), float(gamma), float(x[3]), float(x[4])
            )
    elif family == "binned":
        bounds = [(0, 1)] * (len(edges) - 1)
        bin_index = np.clip(np.searchsorted(edges[1:-1], d, side="right"), 0, len(edges) - 2)

        def thresholds(x):  # x: (m, S)
            return x.T[:, bin_index]

        def outside(x):  # per-bin values are in [0, 1] by their bounds
            return np.zeros(x.shape[1])

        def build(x):
            return BinnedThreshold(edges, np.clip(x, 0, 1))
    else:
        raise InputError(f"family: must be 'quadratic' or 'binned', got {family!r}")

    def loss(x):
        x = np.atleast_2d(np.asarray(x).T).T
        recall, precision = scorer.rates(thresholds(x))
        # A curve that leaves [0, 1] is no valid threshold: walled off (the
        # loss of any valid setting is below 20), not clipped into range.
        invalid = outside(x) > CURVE_TOLERANCE
        return objective.loss(recall, precision) + np.where(invalid, 1e3 + outside(x), 0.0)

    result = optimize.differential_evolution(
        loss,
        bounds,
        rng=rng,
        maxiter=maxiter,
        popsize=15,
        tol=1e-6,
        polish=False,
        vectorized=True,
        updating="deferred",
    )
    model = build(result.x)

    def evaluate(m: ThresholdModel):
        keep = table.det_score >= m(d, table.det_label)
        rates = table.rates(keep)
        value = float(
            objective.value(
                rates.recall if rates.n_gt else 0.0, rates.precision if rates.n_det else 0.0
            )
        )
        return value, rates

    value, rates = evaluate(model)
    paper_value, paper_rates = evaluate(PAPER)
    reachable = float(scorer.rates(np.zeros((1, len(d))))[0][0])
    return GroundTruthFit(model, objective, value, rates, paper_value, paper_rates, reachable)
