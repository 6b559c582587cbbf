"""Calibrating the mock detector's scores to the paper's Table 1 (and, if asked, its curve).

The detector's geometry (clusters, boxes, features) has no free parameters
worth fitting; its *scores* do. :func:`fit_scores` chooses the score
function's level, trend, noise, gullibility and the second proposals' gap
(:data:`FITTED` of :class:`sim.detector.ScoreConfig`) on clear-weather boxes
so that single thresholds 0.3 / 0.5 / 0.7 and the paper's filter give the
recall and precision of the paper's Table 1 (PointPillars on KITTI, Car:
recall 0.895 / 0.807 / 0.655 / 0.786, precision 0.646 / 0.847 / 0.943 /
0.813), counted as KITTI's devkit counts them at moderate difficulty (the
paper's mAP column, 77.28, is OpenPCDet's PointPillars moderate 3D AP R40):
the scores of true and false positives, not only their means, behave like
a real detector's. Table 1's precision needs false positives on real
objects too: the detector's second proposals
(:attr:`sim.detector.ScoreConfig.duplicate_gap`).

With ``objective="curve+table1"`` the paper's own fitting procedure
(:func:`adathresh.fit.fit_paper`: pre-select at 0.5 below 40 m and 0.3
beyond, bin means in 10 m bins over 0-60 m, a quadratic through them within
one standard deviation) run on the Car output must also reproduce the
paper's thr(d) within ``tolerance`` (the shipped car_1x32 calibration).
No setting meets both: the bins below 40 m are pre-selected at 0.5, and
Table 1's ratio R(0.7) / R(0.5) = 0.81 with P(0.5) = 0.847 puts their mean
above (0.81 x 0.7 + 0.19 x 0.5 + 0.18 x 0.5) / 1.18 = 0.637, where thr(25)
and thr(35) are 0.518 and 0.445 (the paper set its parameters "through
iterative experimentation"). Surface, facing and floating weights stay as
configured.

The search is deterministic: the boxes' features are computed once, and
every trial re-scores them with the same standard normal draws (common
random numbers), so the objective is a smooth-enough function of the
parameters for Nelder-Mead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import optimize

from adathresh.fit import bin_statistics, fit_paper
from adathresh.thresholds import QuadraticThreshold
from adathresh.types import InputError, frozen_array
from sim.detector import FEATURES, ScoreConfig, score_features

#: The score parameters :func:`fit_scores` fits; the others stay as given.
FITTED = (
    "bias",
    "w_points",
    "w_range",
    "noise_sigma",
    "w_completeness",
    "w_shape",
    "duplicate_gap",
    "noise_sparse",
)

#: The paper's Table 1 (PointPillars, KITTI, Car): filter -> (recall, precision); the
#: single thresholds by value, the adaptive filter as "paper".
PAPER_TABLE1 = {
    0.3: (0.895, 0.646),
    0.5: (0.807, 0.847),
    0.7: (0.655, 0.943),
    "paper": (0.786, 0.813),
}

#: Bin centres at which the fitted curve is compared with the target (the paper's 0-60 m bins).
CENTRES_M = np.arange(5.0, 60.0, 10.0)


@dataclass(frozen=True)
class CalibrationSample:
    """Boxes of many frames with what the evaluation makes of them, for calibration.

    Attributes
    ----------
    features : ndarray, shape (n, len(FEATURES))
        Features of the boxes classified ``Car`` (the class the paper's
        statistics are over; :attr:`sim.detector.Candidates.features`; a
        second proposal has its candidate's).
    distance_m : ndarray, shape (n,)
        Horizontal distance of each box's centre from the sensor.
    true_positive : ndarray of bool, shape (n,)
        Whether the box is a true positive (KITTI's devkit at moderate, 3D
        IoU 0.7, every box kept).
    ignored : ndarray of bool, shape (n,)
        Boxes the evaluation neither counts nor blames (on a Van, on a car too
        small or hidden for the difficulty, too small in the image itself).
    n_gt : int
        Cars the evaluation counts (the denominator of recall).
    frames : int
        Number of frames the boxes come from.
    duplicate : ndarray of bool, shape (n,)
        Whether the box is a candidate's second proposal (scored
        ``duplicate_gap`` lower); default none.
    """

    features: np.ndarray
    distance_m: np.ndarray
    true_positive: np.ndarray
    ignored: np.ndarray
    n_gt: int
    frames: int
    duplicate: np.ndarray | None = None

    def __post_init__(self):
        f = frozen_array(self.features, "features", np.float64, (None, len(FEATURES)))
        n = len(f)
        object.__setattr__(self, "features", f)
        object.__setattr__(
            self, "distance_m", frozen_array(self.distance_m, "distance_m", np.float64, (n,))
        )
        object.__setattr__(
            self, "true_positive", frozen_array(self.true_positive, "true_positive", bool, (n,))
        )
        object.__setattr__(self, "ignored", frozen_array(self.ignored, "ignored", bool, (n,)))
        duplicate = np.zeros(n, bool) if self.duplicate is None else self.duplicate
        object.__setattr__(self, "duplicate", frozen_array(duplicate, "duplicate", bool, (n,)))
        if self.frames < 1:
            raise InputError("calibration sample: needs at least one frame")

    def __len__(self) -> int:
        return len(self.features)


@dataclass(frozen=True)
class CalibrationResult:
    """What :func:`fit_scores` found.

    Attributes
    ----------
    score : ScoreConfig
        The calibrated score parameters.
    fitted_curve : ndarray, shape (6,)
        The paper procedure's curve on the calibrated scores at 5, 15, ..., 55 m.
    target_curve : ndarray, shape (6,)
        The target at the same distances.
    tp_mean, tp_std : ndarray, shape (6,)
        Mean and standard deviation of true-positive scores per 10 m bin.
    tp_count : ndarray of int, shape (6,)
    table : dict of float or "paper" -> (recall, precision, target recall, target precision)
        Single thresholds 0.3, 0.5, 0.7 and the target curve on the sample.
    """

    score: ScoreConfig
    fitted_curve: np.ndarray
    target_curve: np.ndarray
    tp_mean: np.ndarray
    tp_std: np.ndarray
    tp_count: np.ndarray
    table: dict

    @property
    def max_error(self) -> float:
        """Largest |fitted - target| over the bin centres."""
        return float(np.max(np.abs(self.fitted_curve - self.target_curve)))

    def to_dict(self) -> dict:
        def rounded(a):
            return [None if not np.isfinite(v) else round(float(v), 4) for v in a]

        return {
            "centres_m": CENTRES_M.tolist(),
            "fitted_curve": rounded(self.fitted_curve),
            "target_curve": rounded(self.target_curve),
            "max_error": round(self.max_error, 4),
            "tp_mean": rounded(self.tp_mean),
            "tp_std": rounded(self.tp_std),
            "tp_count": self.tp_count.tolist(),
            "table1": {
                str(t): dict(
                    zip(
                        ("recall", "precision", "target_recall", "target_precision"),
                        (round(float(v), 4) for v in row),
                        strict=True,
                    )
                )
                for t, row in self.table.items()
            },  # fmt: skip
        }


def paper_curve(scores: np.ndarray, distance_m: np.ndarray) -> np.ndarray:
    """The paper procedure's fitted curve at :data:`CENTRES_M` (NaN where it cannot fit)."""
    try:
        fit = fit_paper(scores, distance_m)
    except InputError:
        return np.full(len(CENTRES_M), np.nan)
    return fit.model.quadratic(CENTRES_M)


def sample_scores(sample: CalibrationSample, config: ScoreConfig, noise: np.ndarray) -> np.ndarray:
    """The sample's scores under ``config``: second proposals ``duplicate_gap`` lower."""
    shift = np.where(sample.duplicate, config.duplicate_gap, 0.0)
    return score_features(sample.features, config, noise, shift=shift)


def rates(sample: CalibrationSample, scores: np.ndarray, threshold) -> tuple[float, float]:
    """Recall and precision of the sample's Car boxes kept at ``threshold`` (a score, or an
    array of one per box: a distance-dependent filter)."""
    kept = scores >= threshold
    tp = np.count_nonzero(kept & sample.true_positive)
    fp = np.count_nonzero(kept & ~sample.true_positive & ~sample.ignored)
    return tp / max(sample.n_gt, 1), tp / (tp + fp) if tp + fp else 1.0


#: What :func:`fit_scores` can be asked to meet.
OBJECTIVES = ("table1", "curve+table1", "curve+tp-means")


def fit_scores(
    sample: CalibrationSample,
    base: ScoreConfig,
    target: QuadraticThreshold,
    rng: np.random.Generator,
    tolerance: float = 0.04,
    objective: str = "table1",
    iterations: int = 4000,
) -> CalibrationResult:
    """Score parameters that give Table 1's rates, or the target curve as well.

    Parameters
    ----------
    sample : CalibrationSample
        Clear-weather boxes (clutter included: the paper's statistics are
        over all pre-selected detections).
    base : ScoreConfig
        Starting point; its non-fitted weights are kept.
    target : QuadraticThreshold
        The paper's filter (``adathresh.thresholds.PAPER``): Table 1's last row
        applies it, and the curve objectives ask the paper's procedure to
        reproduce it.
    rng : numpy.random.Generator
        Draws the fixed score noise.
    tolerance : float
        With a curve objective: the largest |fitted - target| at a bin centre
        before the stiff penalty.
    objective : {"table1", "curve+table1", "curve+tp-means"}
        ``table1`` (default): the four rows of the paper's Table 1, what the
        paper measured on KITTI; the curve the paper's procedure gives on the
        result is reported, not imposed (the paper set its thr(d) "through
        iterative experimentation", and no detector meets both: see the
        issue's note). ``curve+table1``: the curve within ``tolerance``, Table
        1 deciding among the settings that meet it (the shipped car_1x32
        calibration). ``curve+tp-means``: the curve, and the true positives'
        per-bin means on it.
    iterations : int
        Iterations of each Nelder-Mead search (a curve objective's evaluation
        runs the paper's fit, about 12 ms; Table 1's alone about 2 ms).

    Returns
    -------
    CalibrationResult
    """
    if objective not in OBJECTIVES:
        raise InputError(f"objective: must be one of {', '.join(OBJECTIVES)}, got {objective!r}")
    if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 1:
        raise InputError(f"iterations: must be a positive integer, got {iterations!r}")
    if len(sample) == 0 or not sample.true_positive.any():
        raise InputError("calibrate: the sample has no true-positive candidates")
    noise = rng.standard_normal(len(sample))
    want = target.quadratic(CENTRES_M)
    # the target curve as a filter, box by box
    adaptive = target(sample.distance_m)

    def config(x) -> ScoreConfig:
        values = dict(zip(FITTED, x, strict=True))
        for name in FITTED[1:]:
            values[name] = abs(values[name])
        return base.replace(**values)

    def table(scores):
        return {
            t: (*rates(sample, scores, adaptive if t == "paper" else t), *PAPER_TABLE1[t])
            for t in PAPER_TABLE1
        }

    def table_error(scores) -> float:
        rows = np.array(list(table(scores).values()))
        return float(np.sum((rows[:, 0] - rows[:, 2]) ** 2 + (rows[:, 1] - rows[:, 3]) ** 2))

    def loss(x) -> float:
        try:
            cfg = config(x)
        except InputError:
            return 1e3
        scores = sample_scores(sample, cfg, noise)
        if objective == "table1":
            return table_error(scores)
        curve = paper_curve(scores, sample.distance_m)
        if not np.all(np.isfinite(curve)):
            return 1e3
        beyond = np.maximum(0.0, np.abs(curve - want) - tolerance)
        if objective == "curve+table1":
            chosen = table_error(scores)
        else:
            tp = bin_statistics(
                scores[sample.true_positive], sample.distance_m[sample.true_positive]
            )
            used = tp.count > 0
            chosen = np.sum((tp.mean[used] - want[used]) ** 2)
        return float(np.sum((curve - want) ** 2) + chosen + 1e3 * np.sum(beyond**2))

    # Nelder-Mead (adaptive to the dimension) from the given setting with steeper and
    # flatter trends and a nearer and a farther second proposal (the objective has
    # local minima, and far duplicates make it flat): the best of the searches wins.
    x0 = np.array([getattr(base, name) for name in FITTED])
    starts = []
    for factor in (0.5, 1.0, 2.0):
        for gap in (0.8, 1.5):
            x = x0.copy()
            x[FITTED.index("w_points")] *= factor
            x[FITTED.index("duplicate_gap")] = gap
            x[FITTED.index("noise_sigma")] = max(x[FITTED.index("noise_sigma")], 0.5)
            starts.append(x)
    searches = [
        optimize.minimize(
            loss,
            x,
            method="Nelder-Mead",
            options={"xatol": 1e-5, "fatol": 1e-9, "maxiter": iterations, "adaptive": True},
        )
        for x in starts
    ]
    best = min(searches, key=lambda r: r.fun)
    score = config(best.x)
    scores = sample_scores(sample, score, noise)
    tp = sample.true_positive
    all_tp = bin_statistics(scores[tp], sample.distance_m[tp])
    return CalibrationResult(
        score,
        paper_curve(scores, sample.distance_m),
        want,
        all_tp.mean,
        all_tp.std,
        all_tp.count,
        table(scores),
    )
