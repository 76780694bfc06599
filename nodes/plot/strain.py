"""The strain figure: tendon strain eps = dL / L against configuration (alpha, beta), and its data layout.

As in the paper's "Cable strain by configurations" figure, strain is drawn against the spine's
configuration (alpha, beta) = (yaw, pitch) in degrees.  The design is two steps:

1. **Checking and laying out the data** (no matplotlib): :func:`strain_table` turns the inputs into
   (alpha (K,), beta (K,), strains (K, C), labels (C,)) with errors that name the port;
   :func:`sample_layout` decides how K samples are drawn: a full :func:`regular_grid` in any order
   (``'grid'``), only one angle varying (``'alpha'``, ``'beta'``: lines against it) or anything
   else (``'scatter'``, e.g. a path); :func:`select_columns` picks columns by label or pattern.
2. **Drawing** (:func:`strain_figure`): colour maps with the zero-strain contour for a grid, one
   line per column against the varying angle, or coloured samples; panels in one row up to 3,
   then square-ish; one colour scale each or one shared.

The figure is a plain :class:`matplotlib.figure.Figure` (:func:`flowgraph_nodes.plot.output.new_figure`);
saving it is :mod:`flowgraph_nodes.plot.output`'s job, and the ``plot.strain`` node is in
:mod:`flowgraph_nodes.plot.nodes`.
"""
from __future__ import annotations

import fnmatch
import math
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from .output import brief, new_figure

if TYPE_CHECKING:  # typing only: importing matplotlib costs a few hundred ms
    from matplotlib.figure import Figure

__all__ = ["ALPHA_LABEL", "BETA_LABEL", "sample_layout", "regular_grid", "strain_figure"]

ALPHA_LABEL = "yaw alpha (deg)"
BETA_LABEL = "pitch beta (deg)"

_ANGLE_DECIMALS = 6        # angles equal to 1e-6 deg are the same grid line (float noise of linspace)
_PANEL_SIZE = (4.3, 3.5)   # inches per strain panel


def regular_grid(alpha: Any, beta: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The full regular grid the samples form, in any order, or None.

    A grid is every combination of at least 2 alpha values with at least 2 beta values, each
    exactly once (uneven spacing is fine).

    Returns
    -------
    (alphas, betas, index)
        The sorted distinct angles and an int array of shape ``(len(betas), len(alphas))``:
        ``index[j, i]`` is the sample at ``(alphas[i], betas[j])``.

    Examples
    --------
    >>> a, b, index = regular_grid([10, 0, 10, 0], [5, 5, 0, 0])
    >>> a.tolist(), b.tolist(), index.tolist()
    ([0.0, 10.0], [0.0, 5.0], [[3, 2], [1, 0]])
    >>> regular_grid([0, 10, 20], [0, 5, 0]) is None
    True
    """
    a = np.round(np.asarray(alpha, dtype=float).ravel(), _ANGLE_DECIMALS)
    b = np.round(np.asarray(beta, dtype=float).ravel(), _ANGLE_DECIMALS)
    if a.size != b.size or a.size < 4:
        return None
    alphas, ai = np.unique(a, return_inverse=True)
    betas, bi = np.unique(b, return_inverse=True)
    if len(alphas) < 2 or len(betas) < 2 or len(alphas) * len(betas) != a.size:
        return None
    index = np.full((len(betas), len(alphas)), -1, dtype=int)
    index[bi.ravel(), ai.ravel()] = np.arange(a.size)
    if (index < 0).any():   # as many samples as cells, so a hole means a duplicate
        return None
    return alphas, betas, index


def sample_layout(alpha: Any, beta: Any) -> str:
    """How samples of (alpha, beta) are drawn: ``'grid'``, ``'alpha'``, ``'beta'`` or ``'scatter'``.

    ``'alpha'`` (``'beta'``): only that angle varies, so strain is a line plot against it.

    Examples
    --------
    >>> sample_layout([0, 10, 0, 10], [0, 0, 5, 5])
    'grid'
    >>> sample_layout([0, 10, 20], [5, 5, 5]), sample_layout([0, 0], [1, 2])
    ('alpha', 'beta')
    >>> sample_layout([0, 10, 20], [0, 5, 0])
    'scatter'
    """
    if regular_grid(alpha, beta) is not None:
        return "grid"
    a = np.round(np.asarray(alpha, dtype=float).ravel(), _ANGLE_DECIMALS)
    b = np.round(np.asarray(beta, dtype=float).ravel(), _ANGLE_DECIMALS)
    a_varies = a.size > 1 and np.ptp(a) > 0
    b_varies = b.size > 1 and np.ptp(b) > 0
    if a_varies and not b_varies:
        return "alpha"
    if b_varies and not a_varies:
        return "beta"
    return "scatter"


def angles(value: Any, port: str) -> np.ndarray:
    """Input ``port`` as a (K,) array of finite angles in degrees (a row or column vector is fine)."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"input {port!r}: expected a list of angles in degrees, got {brief(value)}") from None
    if arr.ndim > 1 and arr.size == max(arr.shape):
        arr = arr.ravel()   # a row or column vector
    if arr.ndim > 1:
        raise ValueError(f"input {port!r}: expected a list of angles in degrees, got an array of shape {arr.shape}")
    arr = np.atleast_1d(arr)
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise ValueError(f"input {port!r}: angle {arr[bad[0]]} at sample {bad[0]} is not finite")
    return arr


def label_names(labels: Any, count: int) -> list[str]:
    """Column names as strings; None gives ``strain 1`` ... ``strain <count>``."""
    if labels is None:
        return [f"strain {k + 1}" for k in range(count)]
    if isinstance(labels, str):
        labels = [labels]
    return [str(x) for x in labels]


def strain_table(alpha: Any, beta: Any, strains: Any, labels: Any
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """Checked (alpha (K,), beta (K,), strains (K, C), labels (C,)); errors name the port."""
    a, b = angles(alpha, "alpha"), angles(beta, "beta")
    if a.size != b.size:
        raise ValueError(f"input 'beta': {b.size} angles, but 'alpha' has {a.size}; they must have one per sample")
    try:
        s = np.asarray(strains, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"input 'strains': expected a K x C array of numbers, got {brief(strains)}") from None
    n_labels = None if labels is None else len(label_names(labels, 0))
    if s.ndim == 1:
        # one column of K samples, or one sample of C columns
        if s.size == a.size and n_labels in (None, 1):
            s = s[:, None]
        elif a.size == 1:
            s = s[None, :]
    if s.ndim != 2:
        raise ValueError(f"input 'strains': expected shape (K, C) = ({a.size}, C), got {s.shape}")
    if s.shape[0] != a.size:
        raise ValueError(f"input 'strains': shape {s.shape} has {s.shape[0]} rows, but 'alpha' and 'beta' "
                         f"have {a.size} samples (expected shape ({a.size}, C))")
    names = label_names(labels, s.shape[1])
    if len(names) != s.shape[1]:
        raise ValueError(f"input 'labels': {len(names)} labels for {s.shape[1]} strain columns "
                         f"(strains has shape {s.shape})")
    return a, b, s, names


def select_columns(labels: list[str], select: Any) -> list[int]:
    """Column indices chosen by labels or fnmatch patterns, in the order of ``select``."""
    if select is None:
        return list(range(len(labels)))
    patterns = [select] if isinstance(select, str) else [str(p) for p in select]
    chosen: list[int] = []
    for pattern in patterns:
        for k, name in enumerate(labels):
            if k not in chosen and (name == pattern or fnmatch.fnmatchcase(name, pattern)):
                chosen.append(k)
    if not chosen:
        raise ValueError(f"input 'select': {patterns} matches none of the labels; "
                         f"available: {', '.join(labels) or '(none)'}")
    return chosen


def _colour_scale(values: np.ndarray) -> tuple[str, float, float]:
    """(colormap, vmin, vmax): diverging and centred on zero when the values change sign."""
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return "RdBu_r", -1.0, 1.0
    lo, hi = float(finite.min()), float(finite.max())
    if lo < 0.0 < hi:
        m = max(-lo, hi)
        return "RdBu_r", -m, m
    if lo == hi:
        pad = abs(lo) * 0.05 or 1e-12
        lo, hi = lo - pad, hi + pad
    return "viridis", lo, hi


def strain_figure(alpha: Any, beta: Any, strains: Any, labels: Sequence[str] | None, *,
                  title: str | None = None, units: str = "%", shared: bool = False,
                  current: bool = False) -> "Figure":
    """A figure of strain against configuration (alpha, beta) = (yaw, pitch) in degrees.

    * Samples on a full regular grid (in any order): one panel per column, a colour map of strain
      over (alpha, beta) with its colour bar and the zero-strain contour in black.
    * Only one of alpha and beta varies: one panel with a line per column against that angle.
    * Otherwise (a path, scattered samples): one panel per column, the samples coloured by strain.

    Panels are laid out in one row up to 3, then square-ish (2x2, 2x3, 3x3, 3x4, ...).  NaN
    strains are gaps (hollow grey markers in scatter panels).

    Parameters
    ----------
    alpha, beta
        (K,) yaw and pitch of each sample, degrees.
    strains
        (K, C) strain eps = dL / L of each of C tendons or cable groups.
    labels
        (C,) column names; None gives ``strain 1``, ``strain 2``, ...
    title
        Figure title.
    units
        ``'%'`` draws strain in percent, ``''`` as a plain ratio.
    shared
        One colour scale (and one colour bar) for all panels, to compare tendons; else one each.
    current
        Mark the last sample (in live plots: the configuration now).

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ValueError
        Shapes that do not match (the message names the argument), or unknown ``units``.

    Examples
    --------
    >>> grid = [(a, b) for a in (-10, 0, 10) for b in (-5, 5)]
    >>> alpha, beta = zip(*grid)
    >>> fig = strain_figure(alpha, beta, [[a * 1e-3, -a * 1e-3] for a, b in grid], ["L1", "L2"])
    >>> len(fig.axes)          # two maps and their colour bars
    4
    """
    if units not in ("%", ""):
        raise ValueError(f"units must be '%' or '', got {units!r}")
    a, b, s, names = strain_table(alpha, beta, strains, labels)
    s = s * 100.0 if units == "%" else s
    quantity = "strain (%)" if units == "%" else "strain"
    layout = sample_layout(a, b)
    if layout in ("alpha", "beta"):
        fig = _strain_lines(a, b, s, names, layout, quantity, current)
    else:
        fig = _strain_panels(a, b, s, names, layout, quantity, shared, current)
    if title:
        fig.suptitle(title)
    return fig


def _strain_lines(a: np.ndarray, b: np.ndarray, s: np.ndarray, names: list[str], layout: str,
                  quantity: str, current: bool) -> "Figure":
    fig = new_figure(7.0, 4.2)
    ax = fig.add_subplot()
    x, fixed = (a, b) if layout == "alpha" else (b, a)
    order = np.argsort(x, kind="stable")   # a function of the angle, whatever the sample order
    marker = "o" if len(x) <= 60 else None
    for k, name in enumerate(names):
        ax.plot(x[order], s[order, k], marker=marker, markersize=3, label=name)
    ax.axhline(0.0, color="0.3", linewidth=0.8, zorder=0)
    if current:
        ax.axvline(x[-1], color="k", linestyle=":", linewidth=1.0, label="now")
    ax.set_xlabel(ALPHA_LABEL if layout == "alpha" else BETA_LABEL)
    ax.set_ylabel(quantity)
    other = "pitch beta" if layout == "alpha" else "yaw alpha"
    ax.set_title(f"{other} = {fixed[0]:g} deg", fontsize="medium")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small", ncols=1 if len(names) <= 5 else 2)
    return fig


def _panel_grid(count: int) -> tuple[int, int]:
    """(rows, columns) of panels: one row up to 3 (the tendons), then square-ish: 2x2, 2x3, 3x3, ..."""
    ncols = max(1, count if count <= 3 else math.ceil(math.sqrt(count)))
    return max(1, math.ceil(count / ncols)), ncols


def _strain_panels(a: np.ndarray, b: np.ndarray, s: np.ndarray, names: list[str], layout: str,
                   quantity: str, shared: bool, current: bool) -> "Figure":
    nrows, ncols = _panel_grid(len(names))
    fig = new_figure(_PANEL_SIZE[0] * ncols, _PANEL_SIZE[1] * nrows)
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    for ax in axes[len(names):]:
        ax.remove()
    axes = axes[:len(names)]
    grid = regular_grid(a, b) if layout == "grid" else None
    scale = _colour_scale(s) if shared else None
    mappable = None
    for k, (ax, name) in enumerate(zip(axes, names)):
        cmap, vmin, vmax = scale or _colour_scale(s[:, k])
        if grid is not None:
            alphas, betas, index = grid
            z = np.ma.masked_invalid(s[index, k])
            mappable = ax.pcolormesh(alphas, betas, z, shading="nearest", cmap=cmap, vmin=vmin, vmax=vmax)
            zero = None
            finite = z.compressed()
            if finite.size and finite.min() < 0.0 < finite.max():
                zero = ax.contour(alphas, betas, z, levels=[0.0], colors="k", linewidths=1.2)
        else:
            ok = np.isfinite(s[:, k])
            size = float(np.clip(4000.0 / max(len(a), 1), 6.0, 40.0))
            mappable = ax.scatter(a[ok], b[ok], c=s[ok, k], s=size, cmap=cmap, vmin=vmin, vmax=vmax,
                                  edgecolors="none")
            if not ok.all():
                ax.scatter(a[~ok], b[~ok], s=size, facecolors="none", edgecolors="0.6", linewidths=0.6)
            zero = None
        if current and len(a):
            ax.plot(a[-1], b[-1], marker="o", markersize=9, markerfacecolor="none", markeredgecolor="k")
        ax.set_title(name)
        ax.set_xlabel(ALPHA_LABEL)
        ax.set_ylabel(BETA_LABEL)
        if not shared:
            bar = fig.colorbar(mappable, ax=ax, label=quantity)
            if zero is not None:
                bar.add_lines(zero)   # the zero contour's place on the colour bar
    if shared and mappable is not None:
        fig.colorbar(mappable, ax=list(axes), label=quantity)
    return fig
