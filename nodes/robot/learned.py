"""Model-free inverse kinematics: a polynomial regression from (yaw, pitch) to tendon length changes.

The data are the model-free-robotics samples (``nodes/robot/data/model_free_training.csv``; see
``nodes/robot/data/README.md``): 1000 rows of yaw ``alpha`` and pitch ``beta`` (degrees) with the tendon
length variations ``L1, L2, L3`` (data units) that produced them in the authors' Grasshopper
simulations.  :class:`PolynomialModel` fits ``(alpha, beta) -> (L1, L2, L3)`` with every bivariate
monomial ``x^i y^j, i + j <= degree`` of the inputs scaled to [-1, 1] (for conditioning), by least
squares with an optional ridge.  :meth:`PolynomialModel.train` holds out a seeded, shuffled
fraction of the rows and measures the root mean square error on both parts, against two
baselines on the same held-out rows: the repository's linear map (:func:`linear_map`) and a fitted
degree-1 model; :func:`select_degree` scans degrees by k-fold cross-validation.

Measured on the shipped data (RMSE over L1, L2, L3 in data units; the rows' own RMS is 34.6).
Held out: 200 of the 1000 rows (seed 0), fitted on the other 800.  Cross-validated: 5 folds
(seed 0), mean and standard error over the folds:

===============  =====  =====  =====  =====  =====  =====  =====  =====
degree           1      2      3      4      5      6      7      8
===============  =====  =====  =====  =====  =====  =====  =====  =====
terms            3      6      10     15     21     28     36     45
fitted rows      30.80  30.69  29.25  28.89  28.63  28.49  28.19  28.10
held out         30.59  30.52  29.18  29.14  29.02  29.23  29.03  29.29
5-fold CV        30.88  30.88  29.42  29.22  29.18  29.71  29.29  30.64
CV std. error    0.47   0.49   0.48   0.43   0.45   0.61   0.52   0.86
===============  =====  =====  =====  =====  =====  =====  =====  =====

On the same held-out rows the repository's linear map scores 43.70 and predicting zero 34.37: the
linear map is worse than no model: it is about three times too steep (the least squares scale of it
to the data is 0.32; its L1 = alpha / 1.5 reaches 120 where the data's L1 stays within 60). Degree 3
is the default: it is where the error drops (30.9 to 29.4 cross-validated); degrees 4 and 5 are
lower by 0.25 or less, within one standard error, and the one-standard-error rule picks 3 for seeds
0, 1 and 2 and for 10 folds. Degrees 9 and 10 overfit (held out 41.75 and 55.58). Most of the spread
is not explained by (alpha, beta) at all: a 20-nearest-neighbour regression (measured separately)
does no better on the held-out rows (29.4), so about 29 data units is what these two inputs
determine.
"""
from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["DATA_FILE", "TrainingData", "load_training", "linear_map", "monomial_exponents", "monomials",
           "split", "rmse", "PolynomialModel", "Evaluation", "DegreeScan", "select_degree"]

DATA_FILE = Path(__file__).resolve().parent / "data" / "model_free_training.csv"
COLUMNS = ("alpha", "beta", "L1", "L2", "L3")


# ------------------------------------------------------------------------------------------- data
@dataclass(frozen=True)
class TrainingData:
    """Samples of yaw ``alpha`` and pitch ``beta`` (deg, shape (n,)) and tendon changes ``L`` (n, 3)."""

    alpha: np.ndarray
    beta: np.ndarray
    L: np.ndarray
    columns: tuple[str, ...] = COLUMNS
    path: str = ""

    def __len__(self) -> int:
        return len(self.alpha)

    def subset(self, index: np.ndarray) -> "TrainingData":
        return TrainingData(self.alpha[index], self.beta[index], self.L[index], self.columns, self.path)


def load_training(path: str | os.PathLike[str] = DATA_FILE) -> TrainingData:
    """Read a CSV of a header and rows of 5 numbers: alpha, beta (deg), L1, L2, L3.

    A UTF-8 byte-order mark and blank lines are ignored; the header's names are kept as they are
    (the shipped file's is ``α,β,L1,L2,L3``).

    Raises
    ------
    FileNotFoundError
        If there is no such file (the message names it).
    ValueError
        ``FILE:LINE: message`` for a malformed row (wrong column count, a cell that is not a
        finite number), a missing header, or an empty file.

    Examples
    --------
    >>> data = load_training()
    >>> len(data), data.columns
    (1000, ('α', 'β', 'L1', 'L2', 'L3'))
    """
    name = os.fspath(path)
    if not os.path.exists(name):
        raise FileNotFoundError(f"training data not found: {name}")
    if os.path.isdir(name):
        raise ValueError(f"{name}: is a folder, not a CSV file")
    header: tuple[str, ...] | None = None
    rows: list[list[float]] = []
    with open(name, newline="", encoding="utf-8-sig") as fh:
        reader = csv.reader(fh)
        try:
            for row in reader:
                line = reader.line_num
                if not any(cell.strip() for cell in row):
                    continue
                if header is None:
                    header = _header(row, name, line)
                    continue
                rows.append(_numbers(row, header, name, line))
        except UnicodeDecodeError as exc:
            raise ValueError(f"{name}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
        except csv.Error as exc:
            raise ValueError(f"{name}:{reader.line_num}: {exc}") from None
    if header is None:
        raise ValueError(f"{name}: empty; expected a header (alpha, beta, L1, L2, L3) and rows of 5 numbers")
    if not rows:
        raise ValueError(f"{name}: a header but no data rows")
    values = np.array(rows)
    values.setflags(write=False)          # shared by every model that reads it
    return TrainingData(values[:, 0], values[:, 1], values[:, 2:], header, name)


def _header(row: list[str], name: str, line: int) -> tuple[str, ...]:
    if len(row) != 5:
        raise ValueError(f"{name}:{line}: expected a header of 5 columns (alpha, beta, L1, L2, L3), got {len(row)}")
    if all(_is_number(c) for c in row):
        raise ValueError(f"{name}:{line}: expected a header row (alpha, beta, L1, L2, L3), got numbers")
    return tuple(c.strip() for c in row)


def _numbers(row: list[str], header: tuple[str, ...], name: str, line: int) -> list[float]:
    if len(row) != 5:
        raise ValueError(f"{name}:{line}: expected 5 numbers, got {len(row)}")
    out = []
    for j, cell in enumerate(row):
        try:
            v = float(cell)
        except ValueError:
            raise ValueError(f"{name}:{line}: column {j + 1} ({header[j]}): {cell.strip()!r} is not a number") from None
        if not math.isfinite(v):
            raise ValueError(f"{name}:{line}: column {j + 1} ({header[j]}): {cell.strip()!r} is not finite")
        out.append(v)
    return out


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def linear_map(alpha: ArrayLike, beta: ArrayLike) -> np.ndarray:
    """The repository's original transfer functions (deg -> data units), shape (..., 3).

    ``L1 = a / 1.5, L2 = b / 1.732 - a / 3, L3 = -b / 1.732 - a / 3``.

    >>> linear_map(30.0, 0.0).round(6).tolist()
    [20.0, -10.0, -10.0]
    """
    a, b = np.broadcast_arrays(np.asarray(alpha, dtype=float), np.asarray(beta, dtype=float))
    return np.stack([a / 1.5, b / 1.732 - a / 3, -b / 1.732 - a / 3], axis=-1)


# ---------------------------------------------------------------------------------------- features
def monomial_exponents(degree: int) -> np.ndarray:
    """Exponents ``(i, j)`` of ``x^i y^j`` with ``i + j <= degree``, by total degree: (m, 2), m = (d+1)(d+2)/2.

    >>> monomial_exponents(2).tolist()
    [[0, 0], [1, 0], [0, 1], [2, 0], [1, 1], [0, 2]]
    """
    if degree < 0:
        raise ValueError(f"degree must be >= 0, got {degree}")
    return np.array([(k - j, j) for k in range(degree + 1) for j in range(k + 1)], dtype=np.int64)


def monomials(x: ArrayLike, y: ArrayLike, degree: int) -> np.ndarray:
    """Every monomial ``x^i y^j, i + j <= degree`` of the inputs: shape (..., m), order of :func:`monomial_exponents`."""
    x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
    e = monomial_exponents(degree)
    k = np.arange(degree + 1)
    xp, yp = x[..., None] ** k, y[..., None] ** k      # powers once, then gathered
    return xp[..., e[:, 0]] * yp[..., e[:, 1]]


def split(n: int, test_fraction: float = 0.2, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Shuffled ``(train, test)`` row indices; ``round(n * test_fraction)`` rows held out.

    >>> train, test = split(10, 0.2, seed=0)
    >>> len(train), len(test), sorted(np.concatenate([train, test]).tolist()) == list(range(10))
    (8, 2, True)
    """
    if not 0.0 <= test_fraction < 1.0:
        raise ValueError(f"test_fraction must be within [0, 1), got {test_fraction}")
    order = np.random.default_rng(seed).permutation(n)
    n_test = round(n * test_fraction)
    return np.sort(order[n_test:]), np.sort(order[:n_test])


def rmse(predicted: ArrayLike, actual: ArrayLike) -> tuple[np.ndarray, float]:
    """Root mean square error per output (last axis) and over all outputs; NaN for no rows."""
    d = np.asarray(predicted, dtype=float) - np.asarray(actual, dtype=float)
    if d.size == 0:
        return np.full(d.shape[-1], np.nan), math.nan
    return np.sqrt(np.mean(d * d, axis=0)), float(np.sqrt(np.mean(d * d)))


# ------------------------------------------------------------------------------------------ model
@dataclass(frozen=True)
class Evaluation:
    """Errors of a fitted model (data units): per output ``(3,)`` and over all (``*_all``)."""

    degree: int
    n_train: int
    n_test: int
    seed: int
    rmse_train: np.ndarray
    rmse_train_all: float
    rmse_test: np.ndarray
    rmse_test_all: float
    rmse_linear_map: np.ndarray
    rmse_linear_map_all: float
    rmse_degree1: np.ndarray
    rmse_degree1_all: float
    rmse_zero: np.ndarray
    rmse_zero_all: float
    outputs: tuple[str, ...] = ("L1", "L2", "L3")
    terms: int = 0
    ridge: float = 0.0
    source: str = ""

    @property
    def report(self) -> str:
        """A readable table of the numbers."""
        head = f"{'RMSE (data units)':<28}" + "".join(f"{o:>9}" for o in self.outputs) + f"{'all':>9}"

        def row(label: str, per: Sequence[float], total: float) -> str:
            return f"{label:<28}" + "".join(_cell(v) for v in per) + _cell(total)

        d = self.degree
        lines = [
            (f"polynomial model of degree {d} ({self.terms} terms, ridge {self.ridge:g}): "
             f"(alpha, beta) deg -> ({', '.join(self.outputs)})"),
            (f"data: {self.source or '(arrays)'}: {self.n_train + self.n_test} rows, {self.n_train} fitted, "
             f"{self.n_test} held out (shuffled, seed {self.seed})"),
            head,
            row(f"degree {d}, fitted rows", self.rmse_train, self.rmse_train_all),
            row(f"degree {d}, held out", self.rmse_test, self.rmse_test_all),
            row("fitted degree 1, held out", self.rmse_degree1, self.rmse_degree1_all),
            row("linear map, held out", self.rmse_linear_map, self.rmse_linear_map_all),
            row("predict 0, held out", self.rmse_zero, self.rmse_zero_all),
        ]
        return "\n".join(lines)


def _cell(v: float) -> str:
    return f"{v:9.3f}" if math.isfinite(v) else f"{'n/a':>9}"


class PolynomialModel:
    """Least squares polynomial ``(alpha, beta) -> (L1, L2, L3)`` of total degree ``degree``.

    The inputs are scaled to [-1, 1] over the fitted rows (the constant term is not penalised by
    ``ridge``, which multiplies the squared coefficients of the scaled monomials).

    Examples
    --------
    >>> a, b = np.meshgrid(np.linspace(-90, 90, 7), np.linspace(-90, 90, 7))
    >>> m = PolynomialModel(degree=1).fit(a.ravel(), b.ravel(), linear_map(a.ravel(), b.ravel()))
    >>> m.predict(30.0, 0.0).round(9).tolist()
    [20.0, -10.0, -10.0]
    """

    def __init__(self, degree: int = 3, ridge: float = 0.0):
        if isinstance(degree, bool) or not isinstance(degree, (int, np.integer)) or degree < 1:
            raise ValueError(f"degree must be a whole number >= 1, got {degree!r}")
        if not (math.isfinite(ridge) and ridge >= 0):
            raise ValueError(f"ridge must be >= 0, got {ridge!r}")
        self.degree = int(degree)
        self.ridge = float(ridge)
        self.exponents = monomial_exponents(self.degree)
        self.coef: np.ndarray | None = None          # (m, outputs), on scaled inputs
        self.center = np.zeros(2)
        self.half = np.ones(2)
        self.lo = np.zeros(2)                         # the fitted rows' input ranges, for warnings
        self.hi = np.zeros(2)
        self.evaluation: Evaluation | None = None

    @property
    def terms(self) -> int:
        return len(self.exponents)

    def _features(self, alpha: ArrayLike, beta: ArrayLike) -> np.ndarray:
        a, b = np.asarray(alpha, dtype=float), np.asarray(beta, dtype=float)
        return monomials((a - self.center[0]) / self.half[0], (b - self.center[1]) / self.half[1], self.degree)

    def fit(self, alpha: ArrayLike, beta: ArrayLike, L: ArrayLike) -> "PolynomialModel":
        """Fit to samples ``alpha, beta`` (n,) and ``L`` (n, k); returns ``self``.

        Raises
        ------
        ValueError
            Mismatched shapes, or fewer samples than terms.
        """
        a, b = np.asarray(alpha, dtype=float).ravel(), np.asarray(beta, dtype=float).ravel()
        Y = np.asarray(L, dtype=float)
        Y = Y[:, None] if Y.ndim == 1 else Y
        if a.shape != b.shape or Y.shape[0] != a.shape[0]:
            raise ValueError(f"alpha, beta and L need one row per sample, got {a.shape}, {b.shape}, {Y.shape}")
        if len(a) < self.terms:
            raise ValueError(f"degree {self.degree} has {self.terms} terms; it needs at least that many samples, "
                             f"got {len(a)}")
        self.lo, self.hi = np.array([a.min(), b.min()]), np.array([a.max(), b.max()])
        self.center = (self.lo + self.hi) / 2
        self.half = np.where(self.hi > self.lo, (self.hi - self.lo) / 2, 1.0)
        X = self._features(a, b)
        if self.ridge > 0:
            penalty = np.sqrt(self.ridge) * np.eye(self.terms)[1:]     # no penalty on the constant
            X = np.vstack([X, penalty])
            Y = np.vstack([Y, np.zeros((self.terms - 1, Y.shape[1]))])
        self.coef, *_ = np.linalg.lstsq(X, Y, rcond=None)
        return self

    def predict(self, alpha: ArrayLike, beta: ArrayLike) -> np.ndarray:
        """Predicted outputs, shape ``broadcast(alpha, beta).shape + (k,)``."""
        if self.coef is None:
            raise RuntimeError("the model is not fitted yet: call fit() or train()")
        return self._features(alpha, beta) @ self.coef

    def outside(self, alpha: ArrayLike, beta: ArrayLike) -> np.ndarray:
        """Where an input lies outside the fitted rows' ranges (an extrapolation)."""
        a, b = np.asarray(alpha, dtype=float), np.asarray(beta, dtype=float)
        return (a < self.lo[0]) | (a > self.hi[0]) | (b < self.lo[1]) | (b > self.hi[1])

    @property
    def report(self) -> str:
        if self.evaluation is None:
            return f"polynomial model of degree {self.degree} ({self.terms} terms); not evaluated (use train())"
        return self.evaluation.report

    @classmethod
    def train(cls, data: TrainingData, degree: int = 3, *, test_fraction: float = 0.2, seed: int = 0,
              ridge: float = 0.0) -> "PolynomialModel":
        """Fit on a shuffled ``1 - test_fraction`` of the rows; ``evaluation`` holds the errors.

        The held-out rows give ``rmse_test`` and the baselines on the same rows: the linear map,
        a fitted degree-1 model and predicting zero.  ``test_fraction = 0`` fits every row (held-out
        figures are then NaN).
        """
        train_idx, test_idx = split(len(data), test_fraction, seed)
        tr, te = data.subset(train_idx), data.subset(test_idx)
        model = cls(degree, ridge).fit(tr.alpha, tr.beta, tr.L)
        line = cls(1, ridge).fit(tr.alpha, tr.beta, tr.L)
        per_tr, all_tr = rmse(model.predict(tr.alpha, tr.beta), tr.L)
        per_te, all_te = rmse(model.predict(te.alpha, te.beta), te.L)
        per_lm, all_lm = rmse(linear_map(te.alpha, te.beta), te.L)
        per_d1, all_d1 = rmse(line.predict(te.alpha, te.beta), te.L)
        per_zero, all_zero = rmse(np.zeros_like(te.L), te.L)
        model.evaluation = Evaluation(
            degree=model.degree, n_train=len(tr), n_test=len(te), seed=seed, rmse_train=per_tr,
            rmse_train_all=all_tr, rmse_test=per_te, rmse_test_all=all_te, rmse_linear_map=per_lm,
            rmse_linear_map_all=all_lm, rmse_degree1=per_d1, rmse_degree1_all=all_d1, rmse_zero=per_zero,
            rmse_zero_all=all_zero,
            outputs=tuple(data.columns[2:]), terms=model.terms, ridge=model.ridge, source=data.path)
        return model


# ------------------------------------------------------------------------------- degree selection
@dataclass(frozen=True)
class DegreeScan:
    """Cross-validated RMSE per degree: mean over folds and its standard error."""

    degrees: tuple[int, ...]
    rmse: np.ndarray
    stderr: np.ndarray
    folds: int
    best: int = field(init=False)
    chosen: int = field(init=False)

    def __post_init__(self) -> None:
        i = int(np.argmin(self.rmse))
        object.__setattr__(self, "best", self.degrees[i])
        # the one-standard-error rule: the lowest degree within one standard error of the best
        ok = self.rmse <= self.rmse[i] + self.stderr[i]
        object.__setattr__(self, "chosen", self.degrees[int(np.argmax(ok))])

    @property
    def report(self) -> str:
        lines = [f"{self.folds}-fold cross-validated RMSE by degree (data units)"]
        lines += [f"  degree {d}: {r:8.3f} +- {s:.3f}" for d, r, s in zip(self.degrees, self.rmse, self.stderr)]
        lines.append(f"lowest: degree {self.best}; within one standard error of it: degree {self.chosen}")
        return "\n".join(lines)


def select_degree(data: TrainingData, degrees: Iterable[int] = range(1, 9), *, folds: int = 5, seed: int = 0,
                  ridge: float = 0.0) -> DegreeScan:
    """k-fold cross-validation of each degree on shuffled rows (the same folds for every degree).

    >>> scan = select_degree(load_training(), degrees=(1, 3), folds=5)
    >>> scan.best, bool(scan.rmse[1] < scan.rmse[0])
    (3, True)
    """
    degrees = tuple(int(d) for d in degrees)
    if folds < 2:
        raise ValueError(f"folds must be >= 2, got {folds}")
    fold_of = np.random.default_rng(seed).permutation(len(data)) % folds
    scores = np.empty((len(degrees), folds))
    for k in range(folds):
        tr, te = data.subset(fold_of != k), data.subset(fold_of == k)
        for i, d in enumerate(degrees):
            scores[i, k] = rmse(PolynomialModel(d, ridge).fit(tr.alpha, tr.beta, tr.L).predict(te.alpha, te.beta),
                                te.L)[1]
    return DegreeScan(degrees, scores.mean(axis=1), scores.std(axis=1, ddof=1) / math.sqrt(folds), folds)
