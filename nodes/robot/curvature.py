"""The constant-curvature model of a tendon-driven continuum segment (Webster and Jones 2010).

After R. J. Webster III and B. A. Jones, *Design and kinematic modeling of constant curvature
continuum robots: a review*, IJRR 29(13), 2010: the backbone bends as one circular arc, so a
segment's configuration is three numbers and every map between configuration, tendon lengths
and tip pose is in closed form.  This module is the one constant-curvature implementation of the
project (the mock board's :class:`flowgraph_nodes.live.mockboard.Kinematics` uses it); it is pure numpy, and every
function takes arrays of configurations (leading batch dimensions) as well as scalars.

Conventions (SI units, angles in radians)
-----------------------------------------
- **Base frame**: z along the unbent backbone, x toward tendon 0.  Tendon i runs parallel to the
  backbone at distance ``d`` (``tendon_radius``) and angle ``sigma_i`` from +x toward +y
  (default 0, 120, 240 deg; ``sigma_0 = 0``).
- **Configuration**: arc length ``s`` (m), bend angle ``theta >= 0`` (the tilt of the tip tangent
  from z) and bend direction ``phi`` (from +x toward +y): the tip moves toward ``phi``.  ``s0`` is
  the rest length (``length``); an inextensible segment has ``s = s0``.
- **Tip position**: ``p = (s / theta) (1 - cos theta) (cos phi, sin phi, 0) + (s / theta) sin theta e_z``.
  It is evaluated as ``s (theta / 2) sinc(theta / 2)^2`` and ``s sinc(theta)`` with
  ``sinc(x) = sin(x) / x`` taken from its series ``1 - x^2/6 + x^4/120`` for ``|x| < 1e-4``: smooth
  through ``theta = 0`` (a straight segment) with no division by zero.
- **Tip frame**: ``R = Rz(phi) Ry(theta) Rz(-phi)``, a 3 x 3 matrix whose columns are the tip's
  axes in base coordinates; its z column is the tip tangent ``(sin theta cos phi, sin theta sin phi, cos theta)``.
- **Tendon length changes**: ``dl_i = -d theta cos(phi - sigma_i) + (s - s0)``; negative is shorter.
  A pure bend toward tendon 0 shortens it by ``d theta`` and lengthens the other two by ``d theta / 2``.
- **Yaw and pitch**: ``alpha = theta cos phi`` and ``beta = theta sin phi``, the components of the
  bend vector: alpha tilts the tip toward +x, beta toward +y (yaw and pitch to first order).  Then
  ``dl_i = -d (alpha cos sigma_i + beta sin sigma_i) + (s - s0)``, exactly linear.  This is the
  structure of the linear map in ``../shared/data/model-free-robotics/README.md``:
  ``L1 = a / 1.5, L2 = b / 1.732 - a / 3, L3 = -b / 1.732 - a / 3`` is
  ``L_i = c (a cos sigma_i + b sin sigma_i)`` with ``c = 2/3`` at 0, 120, 240 deg; with the angles in
  degrees this model gives ``c = -d pi / 180`` per degree (the opposite sign: that data lengthens
  the tendon on the side the segment bends to).

Inverses
--------
- :func:`fit_tendons`: from any number >= 3 of tendon length changes at general angles, the least
  squares fit ``dl_i = -d (a cos sigma_i + b sin sigma_i) + e`` gives ``theta = hypot(a, b)``,
  ``phi = atan2(b, a)``, the arc extension ``e = s - s0`` and the fit residual.
- :func:`arc_through`: from a tip position, ``phi = atan2(py, px)``, ``theta = 2 atan2(r, pz)`` with
  ``r = hypot(px, py)`` (the circular arc from the origin tangent to z), and
  ``s = theta / kappa`` with ``kappa = 2 r / (r^2 + pz^2)``, i.e. ``s = |p| / sinc(theta / 2)``
  (``s = pz`` as ``theta -> 0``).
- :meth:`ConstantCurvature.from_target` adds reachability: a target on the backbone axis at or
  below the base (``r = 0, pz <= 0``), a bend beyond ``max_bend`` or, for an inextensible segment,
  an arc length off ``s0`` by more than ``tol`` is unreachable; the result is then the nearest
  reachable tip (same ``phi``: for an inextensible segment the point of the fixed-length arc family
  closest to the target, by a vectorised grid and golden-section search over ``theta`` in
  ``[0, max_bend]``; for an extensible one, in closed form) with ``reachable`` false, a ``reason``
  and the ``error`` (distance from target to tip).

Examples
--------
>>> cc = ConstantCurvature()
>>> c = cc.forward(np.pi / 2, 0.0)             # a quarter circle toward tendon 0
>>> (c.position * np.pi / (2 * cc.length)).round(12).tolist()
[1.0, 0.0, 1.0]
>>> (c.dL / (cc.tendon_radius * np.pi / 2)).round(12).tolist()
[-1.0, 0.5, 0.5]
>>> back = cc.from_target(c.position)
>>> bool(back.reachable), round(float(back.theta), 12), round(float(back.s), 12)
(True, 1.570796326795, 0.15)
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["ConstantCurvature", "Configuration", "arc_position", "arc_frame", "tendon_dL",
           "bend_to_angles", "angles_to_bend", "fit_tendons", "arc_through", "sinc"]

DEFAULT_TENDON_ANGLES = (0.0, 2 * math.pi / 3, 4 * math.pi / 3)
_SERIES_BELOW = 1e-4          # |x| below which sin(x)/x comes from its series (next term x^6/5040 < 1e-27)


# ------------------------------------------------------------------------------------ primitives
def sinc(x: ArrayLike) -> np.ndarray:
    """``sin(x) / x`` (unnormalised), 1 at 0, smooth: the series below ``1e-4``.

    >>> float(sinc(0.0)), float(sinc(np.pi / 2)) == 2 / np.pi
    (1.0, True)
    """
    x = np.asarray(x, dtype=float)
    small = np.abs(x) < _SERIES_BELOW
    safe = np.where(small, 1.0, x)
    x2 = x * x
    return np.where(small, 1.0 - x2 / 6.0 * (1.0 - x2 / 20.0), np.sin(safe) / safe)


def _versinc(x: np.ndarray) -> np.ndarray:
    """``(1 - cos x) / x`` without cancellation: ``(x / 2) sinc(x / 2)^2``."""
    h = sinc(0.5 * x)
    return 0.5 * x * h * h


def arc_position(theta: ArrayLike, phi: ArrayLike, s: ArrayLike) -> np.ndarray:
    """Tip position (..., 3) of an arc of length ``s`` bent by ``theta`` toward ``phi``.

    >>> arc_position(0.0, 0.3, 0.15).tolist()
    [0.0, 0.0, 0.15]
    """
    theta, phi, s = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (theta, phi, s)))
    rho = s * _versinc(theta)                   # distance from the backbone axis
    return np.stack([rho * np.cos(phi), rho * np.sin(phi), s * sinc(theta)], axis=-1)


def arc_frame(theta: ArrayLike, phi: ArrayLike) -> np.ndarray:
    """Tip frame ``Rz(phi) Ry(theta) Rz(-phi)`` (..., 3, 3); columns are the tip axes in base coordinates.

    >>> arc_frame(np.pi / 2, 0.0)[:, 2].round(12).tolist()     # the tip tangent
    [1.0, 0.0, 0.0]
    """
    theta, phi = np.broadcast_arrays(np.asarray(theta, dtype=float), np.asarray(phi, dtype=float))
    c, s = np.cos(phi), np.sin(phi)
    st, ct = np.sin(theta), np.cos(theta)
    v = 2.0 * np.sin(0.5 * theta) ** 2          # 1 - cos(theta), accurate for small bends
    rows = [[1.0 - v * c * c, -v * s * c, st * c],
            [-v * s * c, 1.0 - v * s * s, st * s],
            [-st * c, -st * s, ct]]
    return np.stack([np.stack(np.broadcast_arrays(*r), axis=-1) for r in rows], axis=-2)


def tendon_dL(theta: ArrayLike, phi: ArrayLike, s: ArrayLike, length: float, tendon_radius: float,
              tendon_angles: ArrayLike = DEFAULT_TENDON_ANGLES) -> np.ndarray:
    """Tendon length changes (..., n), metres: ``-d theta cos(phi - sigma_i) + (s - s0)``.

    >>> (tendon_dL(0.1, 0.0, 0.15, 0.15, 0.05) / 0.005).round(12).tolist()
    [-1.0, 0.5, 0.5]
    """
    theta, phi, s = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (theta, phi, s)))
    sigma = np.asarray(tendon_angles, dtype=float)
    return -tendon_radius * theta[..., None] * np.cos(phi[..., None] - sigma) + (s - length)[..., None]


def bend_to_angles(theta: ArrayLike, phi: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """``(alpha, beta) = theta (cos phi, sin phi)``: the bend vector (rad)."""
    theta, phi = np.asarray(theta, dtype=float), np.asarray(phi, dtype=float)
    return theta * np.cos(phi), theta * np.sin(phi)


def angles_to_bend(alpha: ArrayLike, beta: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """``(theta, phi) = (hypot(alpha, beta), atan2(beta, alpha))`` (rad); ``phi = 0`` when straight."""
    alpha, beta = np.asarray(alpha, dtype=float), np.asarray(beta, dtype=float)
    return np.hypot(alpha, beta), np.arctan2(beta, alpha)


@functools.lru_cache(maxsize=64)
def _tendon_fit(tendon_radius: float, tendon_angles: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    """The design matrix A (n, 3) of ``dl = A (a, b, e)`` and its pseudo-inverse (3, n), checked for rank."""
    sigma = np.asarray(tendon_angles, dtype=float)
    if sigma.size < 3:
        raise ValueError(f"tendon_angles: the inverse needs at least 3 tendons, got {sigma.size}")
    A = np.stack([-tendon_radius * np.cos(sigma), -tendon_radius * np.sin(sigma), np.ones_like(sigma)], axis=1)
    if np.linalg.matrix_rank(A) < 3:
        raise ValueError(f"tendon_angles {np.degrees(sigma).round(6).tolist()} deg cannot resolve a bend "
                         "direction (the tendons must not all lie on one line through the backbone)")
    A.setflags(write=False)
    P = np.linalg.pinv(A)
    P.setflags(write=False)
    return A, P


def fit_tendons(dL: ArrayLike, tendon_radius: float, tendon_angles: ArrayLike = DEFAULT_TENDON_ANGLES
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Bend from tendon length changes (..., n): ``(theta, phi, extension, residual)``.

    The least squares fit of ``dl_i = -d (a cos sigma_i + b sin sigma_i) + e``; ``extension`` is
    ``e = s - s0`` (the common-mode change) and ``residual`` the root sum of squares of what the
    fit leaves (m; zero for 3 tendons).

    Raises
    ------
    ValueError
        Fewer than 3 tendons, angles that cannot resolve a direction, or a last axis of ``dL``
        that is not one value per tendon.

    >>> theta, phi, e, res = fit_tendons([-0.005, 0.0025, 0.0025], 0.05)
    >>> round(float(theta), 12), abs(float(phi)) < 1e-15, abs(float(e)) < 1e-15, abs(float(res)) < 1e-15
    (0.1, True, True, True)
    """
    A, P = _tendon_fit(float(tendon_radius), tuple(float(a) for a in np.asarray(tendon_angles, float).ravel()))
    dl = np.asarray(dL, dtype=float)
    if dl.ndim == 0 or dl.shape[-1] != A.shape[0]:
        raise ValueError(f"dL: expected {A.shape[0]} tendon length changes (last axis), got shape {dl.shape}")
    coef = dl @ P.T
    residual = np.sqrt(np.sum((dl - coef @ A.T) ** 2, axis=-1))
    theta, phi = angles_to_bend(coef[..., 0], coef[..., 1])
    return theta, phi, coef[..., 2], residual


def arc_through(position: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The arc from the origin, tangent to z, that ends at ``position`` (..., 3): ``(theta, phi, s)``.

    ``theta`` is in ``[0, 2 pi]``; a point on the axis below the base has ``theta = 2 pi`` and an
    infinite ``s`` (no arc reaches it), the origin itself ``s = 0``.

    >>> theta, phi, s = arc_through([0.0, 0.0, 0.2])
    >>> float(theta), float(phi), float(s)
    (0.0, 0.0, 0.2)
    """
    p = np.asarray(position, dtype=float)
    if p.ndim == 0 or p.shape[-1] != 3:
        raise ValueError(f"position: expected 3 coordinates (last axis), got shape {p.shape}")
    r = np.hypot(p[..., 0], p[..., 1])
    psi = np.arctan2(r, p[..., 2])              # half the bend
    rho = np.linalg.norm(p, axis=-1)
    h = sinc(psi)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(h > 1e-12, rho / np.where(h > 1e-12, h, 1.0), np.where(rho > 0, np.inf, 0.0))
    return 2.0 * psi, np.arctan2(p[..., 1], p[..., 0]), s


def _golden_min(f: Any, n: int, lo: float, hi: float, grid: int = 65, iters: int = 50) -> np.ndarray:
    """``n`` minimisers of ``f`` on ``[lo, hi]``: a shared grid picks each basin, then golden section.

    ``f`` maps ``t`` of shape ``(k,)`` (the grid, shared) or ``(n, 1)`` to values of shape ``(n, k)``.
    """
    ts = np.linspace(lo, hi, grid)
    k = np.argmin(f(ts), axis=-1)
    a, b = ts[np.maximum(k - 1, 0)], ts[np.minimum(k + 1, grid - 1)]
    g = (math.sqrt(5.0) - 1.0) / 2.0

    def f1(x: np.ndarray) -> np.ndarray:
        return f(x[:, None])[:, 0]

    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = f1(c), f1(d)
    for _ in range(iters):                      # fixed count: every element shrinks alike
        left = fc < fd
        a, b = np.where(left, a, c), np.where(left, d, b)
        x = np.where(left, b - g * (b - a), a + g * (b - a))
        fx = f1(x)
        c, d, fc, fd = (np.where(left, x, d), np.where(left, c, x),
                        np.where(left, fx, fd), np.where(left, fc, fx))
    best = 0.5 * (a + b)
    # golden section only approaches a bound: take the bound itself when it is no worse
    for edge in (np.full(n, lo), np.full(n, hi)):
        best = np.where(f1(edge) <= f1(best), edge, best)
    return best


# --------------------------------------------------------------------------------------- the model
class Configuration(NamedTuple):
    """A segment configuration with its tip pose and tendon lengths (leading batch dims on every field).

    ``position`` (..., 3) m, ``frame`` (..., 3, 3), ``dL`` (..., n) m, ``alpha``, ``beta``,
    ``theta``, ``phi`` (rad), ``s`` (m, arc length), ``reachable`` (bool), ``reason`` (``""`` when
    reachable), ``error`` (m: for :meth:`~ConstantCurvature.from_target` the distance from the
    target to the tip, for :meth:`~ConstantCurvature.from_tendons` the fit residual, else 0).
    """

    position: np.ndarray
    frame: np.ndarray
    dL: np.ndarray
    alpha: Any
    beta: Any
    theta: Any
    phi: Any
    s: Any
    reachable: Any
    reason: Any
    error: Any


def _scalar(x: np.ndarray) -> Any:
    """0-d arrays to numpy scalars (a scalar call gives scalars); batches unchanged."""
    x = np.asarray(x)
    return x[()] if x.ndim == 0 else x


@dataclass(frozen=True)
class ConstantCurvature:
    """A constant-curvature segment with tendons parallel to its backbone (see the module docstring).

    Parameters
    ----------
    length
        Rest arc length ``s0`` (m).
    tendon_radius
        Distance ``d`` of the tendons from the backbone (m).
    tendon_angles
        Tendon angles ``sigma_i`` (rad; default 0, 120, 240 deg); at least 3, not all on one line.
    extensible
        Whether the arc length can change; if not, the common mode of the tendons (all pulled
        together: pretension) does not move the tip and targets must lie on the ``s0`` surface.
    max_bend
        Largest reachable bend ``theta`` (rad), in ``(0, 2 pi]``.

    Raises
    ------
    ValueError
        A non-positive length or radius, a ``max_bend`` outside ``(0, 2 pi]``, fewer than 3 tendons
        or angles that cannot resolve a bend direction.

    Examples
    --------
    >>> cc = ConstantCurvature()
    >>> c = cc.from_tendons([-0.005, 0.0025, 0.0025])    # shorten tendon 0: bend toward +x
    >>> round(float(c.theta), 12), (c.position.round(6) + 0.0).tolist()
    (0.1, [0.007494, 0.0, 0.14975])
    """

    length: float = 0.15
    tendon_radius: float = 0.05
    tendon_angles: tuple[float, ...] = DEFAULT_TENDON_ANGLES
    extensible: bool = False
    max_bend: float = math.pi

    def __post_init__(self) -> None:
        object.__setattr__(self, "tendon_angles", tuple(float(a) for a in np.asarray(self.tendon_angles, float).ravel()))
        if not (math.isfinite(self.length) and self.length > 0):
            raise ValueError(f"length must be > 0 (m), got {self.length}")
        if not (math.isfinite(self.tendon_radius) and self.tendon_radius > 0):
            raise ValueError(f"tendon_radius must be > 0 (m), got {self.tendon_radius}")
        if not 0 < self.max_bend <= 2 * math.pi:
            raise ValueError(f"max_bend must be within (0, 2 pi] rad, got {self.max_bend}")
        _tendon_fit(float(self.tendon_radius), self.tendon_angles)      # checks count and rank

    # -- forward --------------------------------------------------------------------------------
    def forward(self, theta: ArrayLike, phi: ArrayLike, s: ArrayLike | None = None) -> Configuration:
        """Pose and tendon length changes of bend ``theta`` toward ``phi`` at arc length ``s`` (default ``length``).

        ``reachable`` is false (reason given) where ``theta`` exceeds ``max_bend`` or ``s <= 0``.
        """
        return self._configuration(theta, phi, self.length if s is None else s)

    def from_angles(self, alpha: ArrayLike, beta: ArrayLike) -> Configuration:
        """The configuration of yaw ``alpha`` and pitch ``beta`` (rad) at the rest length."""
        theta, phi = angles_to_bend(alpha, beta)
        return self._configuration(theta, phi, self.length)

    def from_tendons(self, dL: ArrayLike) -> Configuration:
        """The configuration that best explains tendon length changes ``dL`` (..., n), m.

        The fit residual is ``error``.  For an inextensible segment the common-mode part is
        dropped (it tensions the tendons without moving the tip), so ``dL`` of the result lacks it.
        """
        theta, phi, e, residual = fit_tendons(dL, self.tendon_radius, self.tendon_angles)
        s = self.length + e if self.extensible else np.full_like(theta, self.length)
        return self._configuration(theta, phi, s, error=residual)

    def from_target(self, position: ArrayLike, tol: float = 1e-6) -> Configuration:
        """The configuration whose tip is at ``position`` (..., 3), m, or the nearest reachable one.

        Unreachable: on the axis at or below the base, a bend beyond ``max_bend``, or (inextensible)
        an arc length that differs from ``length`` by more than ``tol`` (m).  ``error`` is the
        distance from the target to the returned tip.
        """
        p = np.asarray(position, dtype=float)
        theta, phi, s = arc_through(p)
        r = np.hypot(p[..., 0], p[..., 1])
        below = (r == 0) & (p[..., 2] <= 0)
        too_bent = ~below & (theta > self.max_bend)
        off = np.zeros_like(below) if self.extensible else ~below & ~too_bent & (np.abs(s - self.length) > tol)
        reachable = ~(below | too_bent | off)
        reason = np.where(below, "target on the backbone axis at or below the base: no arc reaches it", "")
        reason = np.where(too_bent, np.char.add("needs a bend of ",
                                                np.char.add(np.char.mod("%.4g", np.degrees(theta)),
                                                            f" deg, beyond max_bend {math.degrees(self.max_bend):.4g} deg")),
                          reason)
        if not self.extensible:
            reason = np.where(off, np.char.add("needs an arc length of ",
                                               np.char.add(np.char.mod("%.6g", s),
                                                           f" m; the segment is inextensible at {self.length:.6g} m")),
                              reason)
        theta_n, s_n = self._nearest(r, p[..., 2], theta, s, reachable)
        theta_n = np.where(reachable, theta, theta_n)
        s_n = np.where(reachable, s if self.extensible else self.length, s_n)
        out = self._configuration(theta_n, phi, s_n)
        error = np.linalg.norm(out.position - p, axis=-1)
        return out._replace(reachable=_scalar(reachable), reason=_scalar(reason), error=_scalar(error))

    # -- internals ------------------------------------------------------------------------------
    def _nearest(self, r: np.ndarray, z: np.ndarray, theta: np.ndarray, s: np.ndarray,
                 reachable: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nearest reachable ``(theta, s)`` in the target's bending half-plane (r >= 0 coordinates)."""
        hi = np.full(np.shape(r), self.max_bend)
        if self.extensible:
            # reachable tips fill the sector of polar angle theta / 2 <= max_bend / 2 from z: the
            # nearest point of an outside target lies on the boundary ray u(max_bend), or at the base
            u_r, u_z = _versinc(hi), sinc(hi)
            s_n = np.maximum(0.0, (r * u_r + z * u_z) / (u_r * u_r + u_z * u_z))
            return np.minimum(theta, hi), s_n
        s0 = self.length
        out = np.array(theta, dtype=float, copy=True)
        todo = ~reachable                        # search only where needed
        if np.any(todo):
            rt, zt = r[todo][:, None], z[todo][:, None]

            def dist2(t: np.ndarray) -> np.ndarray:
                return (rt - s0 * _versinc(t)) ** 2 + (zt - s0 * sinc(t)) ** 2

            out[todo] = _golden_min(dist2, rt.shape[0], 0.0, self.max_bend)
        return out, np.full_like(hi, s0)

    def _configuration(self, theta: ArrayLike, phi: ArrayLike, s: ArrayLike,
                       error: ArrayLike | None = None) -> Configuration:
        theta, phi, s = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (theta, phi, s)))
        alpha, beta = bend_to_angles(theta, phi)
        too_bent = np.abs(theta) > self.max_bend
        reason = np.where(too_bent, "bend beyond max_bend", np.where(s <= 0, "arc length must be > 0", ""))
        return Configuration(
            position=arc_position(theta, phi, s), frame=arc_frame(theta, phi),
            dL=tendon_dL(theta, phi, s, self.length, self.tendon_radius, self.tendon_angles),
            alpha=_scalar(alpha), beta=_scalar(beta), theta=_scalar(theta), phi=_scalar(phi), s=_scalar(s),
            reachable=_scalar(~too_bent & (s > 0)), reason=_scalar(reason),
            error=_scalar(np.zeros_like(theta) if error is None else np.asarray(error, float)))
