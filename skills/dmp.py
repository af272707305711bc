"""Dynamic Movement Primitives for TCP position and orientation (paper 2.3; docs/dmp.md).

Public API::

    dmp = PositionDMP.fit(t, y, n_basis=30, method="forcing")     # t (T,), y (T, d)
    t, y = dmp.rollout(start=None, goal=None, duration=None, dt=0.001)
    qdmp = QuaternionDMP.fit(t, q, n_basis=30, method="forcing")  # q (T, 4) unit quaternions w, x, y, z
    t, q = qdmp.rollout(start=None, goal=None, duration=None, dt=0.001)

Formulation (why: docs/dmp.md). Per degree of freedom, with ``tau`` the duration::

    tau * dv = K (g - x) - D v - K (g - x0) s + K f(s),     tau * dx = v,     D = 2 sqrt(K)

The phase ``s`` runs from 1 at the start to exactly 0 at ``t = tau``; the goal-approaching term
``-K (g - x0) s`` (Pastor et al. 2009) makes a new start or goal blend in smoothly, and the forcing
term ``f`` is in absolute units (not scaled by ``g - x0``), so a new start/goal moves the learned
shape instead of stretching or mirroring it. ``f`` is a weighted sum of compactly supported radial
basis functions (cubic B-spline kernels) placed uniformly in time. Its weights are fitted one of
two ways (:data:`FIT_METHODS`): from the demonstration's velocity and acceleration (``forcing``),
or as the weights whose rollout comes closest to the samples (``trajectory``).

The system is linear: ``x`` is a critically damped low-pass filter of the reference
``u = g - (g - x0) s + f(s)``. The rollout integrates it exactly (first-order-hold
discretisation) with two cumulative sums instead of a per-step Python loop.

Orientation uses the same linear system on the log-map error ``e = 2 log(conj(q) * g)`` (the
rotation from the current orientation to the goal, in the TCP's own axes), and maps back with
``q = g * exp(-e / 2)``, which is a unit quaternion by construction.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np

from handloop.executive.geometry import quat_conj, quat_exp, quat_log, quat_mul

Array = np.ndarray

K_DEFAULT = 400.0
"""Spring constant: ``sqrt(K)`` = 20 filter time constants per duration (tight tracking, small lag)."""

ALPHA_DEFAULT = 8.0
"""Decay rate of the canonical system: a new start/goal is 95 % blended in after 37 % of the duration."""

N_BASIS_DEFAULT = 30


class DMPError(ValueError):
    """Input a DMP cannot be fitted to or rolled out with (message names the argument)."""


# ---------------------------------------------------------------- canonical system and basis
# Internally every signal is laid out (d, N): one contiguous row per DoF, which numpy streams
# several times faster than (N, d) when per-DoF constants or per-sample rows are broadcast.


def phase(tn: Array, alpha: float) -> Array:
    """Canonical phase at normalised time ``tn = t / tau``: 1 at ``tn = 0``, exactly 0 at ``tn = 1``.

    It solves ``tau ds/dt = -alpha (s + c)`` with ``c = e^-alpha / (1 - e^-alpha)``, an exponential
    decay shifted so that it reaches zero at the nominal duration instead of only approaching it.
    """
    floor = np.exp(-alpha)
    return (np.exp(-alpha * np.minimum(np.maximum(tn, 0.0), 1.0)) - floor) / (1.0 - floor)


def _spline_design(tn: Array, n_basis: int) -> tuple[Array, Array]:
    """Index of the first active kernel ``j`` (N,) and the 4 active kernel values ``B`` (4, N).

    ``n_basis`` cubic B-spline kernels with centres ``(i - 1) h``, ``h = 1 / (n_basis - 3)``;
    at any time exactly 4 are non-zero and they sum to 1 (no normalisation needed).
    """
    intervals = n_basis - 3
    x = np.minimum(np.maximum(tn, 0.0), 1.0) * intervals
    j = np.minimum(x.astype(np.intp), intervals - 1)
    u = x - j
    v = 1.0 - u
    u2 = u * u
    B = np.empty((4, len(tn)))
    B[0] = v * v * v
    B[3] = u2 * u
    B[1] = 3.0 * B[3] - 6.0 * u2 + 4.0
    B[2] = 6.0 - B[0] - B[1] - B[3]  # partition of unity
    B *= 1.0 / 6.0
    return j, B


def _spline_eval(j: Array, B: Array, weights: Array) -> Array:
    """Forcing term (d, N) from a design (:func:`_spline_design`) and weights (d, n_basis)."""
    f = B[0] * np.take(weights, j, axis=1)
    for m in range(1, 4):
        f += B[m] * np.take(weights, j + m, axis=1)
    return f


def _spline_fit(j: Array, B: Array, target: Array, n_basis: int, ridge: float) -> Array:
    """Least-squares kernel weights (d, n_basis) for ``target`` (d, N), lightly ridge-regularised."""
    design = np.zeros((n_basis, len(j)))
    columns = np.arange(len(j))
    for m in range(4):
        design[j + m, columns] = B[m]
    A = design @ design.T
    # Ridge towards zero keeps kernels without samples (very short segments) at zero.
    A[np.diag_indices(n_basis)] += ridge * max(float(np.trace(A)) / n_basis, 1e-12)
    return np.linalg.solve(A, design @ target.T).T


# ---------------------------------------------------------------- numerics


def _derivatives(t: Array, y: Array, at: Array) -> tuple[Array, Array]:
    """First and second time derivatives (d, len(at)) of ``y`` (d, N) at sorted sample indices ``at``.

    Three-point formulas on the (possibly uneven) grid ``t``, second-order accurate; the two end
    samples of the recording take their neighbour's values.
    """
    c = at.copy()
    c[c < 1] = 1
    c[c > len(t) - 2] = len(t) - 2
    tc = np.take(t, c)
    h1 = tc - np.take(t, c - 1)
    h2 = np.take(t, c + 1) - tc
    yc = np.take(y, c, axis=1)
    d1 = yc - np.take(y, c - 1, axis=1)
    d2 = np.take(y, c + 1, axis=1) - yc
    den = 1.0 / (h1 * h2 * (h1 + h2))
    yd = (h1 * h1 * den) * d2 + (h2 * h2 * den) * d1
    ydd = (2.0 * h1 * den) * d2 - (2.0 * h2 * den) * d1
    return yd, ydd


SAMPLES_PER_INTERVAL = 12
"""The fit uses every k-th sample so that about this many fall between two kernel centres.

A cubic piece is fixed by 4 samples; 12 keep the least-squares fit as good as with every sample of
a 1 kHz recording (tested) at a fraction of the work.
"""


@dataclass(frozen=True)
class _Grid:
    """Everything about an even rollout grid that does not depend on the weights (cached)."""

    j: Array  # first active kernel per sample (N,)
    B: Array  # active kernel values (4, N)
    s: Array  # phase (N,)
    grow: Array  # a^-k for the filter (N,)
    shrink: Array  # a^k (N,)
    first: Array  # response correction for the first input sample (N,), see _filter
    h0: float
    c1: float
    c2: float


@functools.lru_cache(maxsize=64)
def _grid(n_samples: int, n_basis: int, alpha: float, K: float) -> _Grid:
    """The even grid of ``n_samples`` over one duration (rollouts with equal sizes share it).

    ``omega dt = sqrt(K) / (n_samples - 1)`` does not depend on the duration, so the filter's
    constants are part of the grid too.
    """
    tn = np.linspace(0.0, 1.0, n_samples)
    j, B = _spline_design(tn, n_basis)
    x = np.sqrt(K) / (n_samples - 1)
    k = np.arange(n_samples, dtype=float)
    c2 = 4.0 * np.sinh(0.5 * x) ** 2  # a - 2 + 1/a, without cancellation
    if x < 0.05:  # series: both closed forms cancel to O(x^2) and O(x^3) for small steps
        c1 = -(x**3) / 6.0 - x**5 / 90.0 - x**7 / 3360.0
        h0 = x * x * (1.0 / 6.0 - x / 12.0 + x * x / 40.0 - x**3 / 180.0 + x**4 / 1008.0)
    else:
        c1 = 2.0 * c2 / x - 2.0 * np.sinh(x)
        h0 = (2.0 * x + (2.0 + x) * np.expm1(-x)) / x
    shrink = np.exp(-x * k)
    # The input is 0 before t = 0 and linear between samples after it; the convolution with
    # h treats the first sample as a full hat (ramping up before t = 0). ``first`` is the
    # response to a half hat minus the response to a full one, so x(0) is exactly the start.
    xk = x * k
    first = -shrink * (1.0 + xk + (2.0 + xk) * np.expm1(-x) / x + np.exp(-x))
    grid = _Grid(j, B, phase(tn, alpha), np.exp(xk), shrink, first, float(h0), float(c1), float(c2))
    for a in (grid.j, grid.B, grid.s, grid.grow, grid.shrink, grid.first):
        a.flags.writeable = False
    return grid


def _filter(u: Array, g: _Grid) -> Array:
    """Response (d, N) of ``x'' = omega^2 (u - x) - 2 omega x'`` from rest at 0 to ``u`` (d, N).

    Exact for ``u`` linear between samples (first-order hold) and 0 before ``t = 0``. The
    impulse response of the double pole is ``h[m] = (c1 + c2 m) a^m`` with ``a = e^(-omega dt)``,
    so the convolution is two cumulative sums of ``a^-j u[j]``; they stay finite because
    ``a^-N = e^(omega T) = e^sqrt(K)``.
    """
    P = np.cumsum(u * g.grow, axis=1)  # sum_{j<=k} a^-j u_j
    R = np.cumsum(P[:, :-1], axis=1)  # R[k+1] = sum_{j<=k} (k + 1 - j) a^-j u_j
    R *= g.c2
    R += g.c1 * P[:, :-1]
    R *= g.shrink[1:]
    out = g.h0 * u
    out[:, 1:] += R
    out += u[:, :1] * g.first
    return out


def _time_grid(duration: float, dt: float) -> Array:
    """Sample times from 0 to exactly ``duration`` with a step as close to ``dt`` as fits."""
    steps = max(1, int(round(duration / dt)))
    return np.linspace(0.0, duration, steps + 1)


def _check_times(t: Any) -> Array:
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or len(t) < 4:
        raise DMPError(f"t must have shape (T,) with T >= 4, got {t.shape}")
    step = np.diff(t)
    if not (step.min() > 0 and np.isfinite(t[0]) and np.isfinite(t[-1])):  # NaN fails too
        bad = np.flatnonzero(~(step > 0))
        where = f"at sample {bad[0] + 1}" if len(bad) else "(not finite)"
        raise DMPError(f"t must be finite and increase strictly; it does not {where}")
    return t


def _check_rollout(duration: float, dt: float) -> None:
    if not (np.isfinite(duration) and duration > 0):
        raise DMPError(f"duration must be > 0, got {duration}")
    if not (np.isfinite(dt) and 0 < dt <= duration):
        raise DMPError(f"dt must be in (0, duration], got {dt}")
    if duration / dt > 10_000_000:
        raise DMPError(f"duration / dt = {duration / dt:.0f} samples is too many")


# ---------------------------------------------------------------- fitting

FIT_METHODS = ("forcing", "trajectory")
"""``forcing``: the classic fit of the forcing term computed from the demonstration's velocity and
acceleration (fast; exact for clean data). ``trajectory``: the weights whose rollout from rest
comes closest to the samples (no derivatives, so tremor and noise are not amplified, and the
start at rest is part of the fit; costs O(n_basis * N))."""


def _fit_forcing(t: Array, y: Array, n_basis: int, K: float, alpha: float) -> Array:
    duration = float(t[-1] - t[0])
    start, goal = y[:, 0], y[:, -1]
    stride = max(1, len(t) // (SAMPLES_PER_INTERVAL * (n_basis - 3)))
    at = np.arange(0, len(t), stride)
    if at[-1] != len(t) - 1:
        at = np.append(at, len(t) - 1)
    tn = (np.take(t, at) - t[0]) / duration
    yd, ydd = _derivatives(t, y, at)
    D = 2.0 * np.sqrt(K)
    # f such that the demonstration solves the transformation system exactly.
    target = (duration**2 / K) * ydd
    target += (D * duration / K) * yd
    target += np.take(y, at, axis=1)
    target -= goal[:, None]
    target += (goal - start)[:, None] * phase(tn, alpha)
    j, B = _spline_design(tn, n_basis)
    return _spline_fit(j, B, target, n_basis, ridge=1e-9)


@functools.lru_cache(maxsize=8)
def _responses(n_samples: int, n_basis: int, alpha: float, K: float) -> tuple[Array, Array, Array]:
    """Filter responses on an even grid: to each kernel (n_basis, N), to the blend 1 - s (N,), and
    their ridge-regularised Gram matrix (position and orientation of a segment share them)."""
    g = _grid(n_samples, n_basis, alpha, K)
    design = np.zeros((n_basis, n_samples))
    columns = np.arange(n_samples)
    for m in range(4):
        design[g.j + m, columns] = g.B[m]
    response = _filter(design, g)
    blend = _filter((1.0 - g.s)[None, :], g)[0]
    A = response @ response.T
    # A little ridge: the filter damps short kernels, so wiggles (tremor) would need huge weights.
    A[np.diag_indices(n_basis)] += 1e-6 * float(np.trace(A)) / n_basis
    for a in (response, blend, A):
        a.flags.writeable = False
    return response, blend, A


TRAJECTORY_SAMPLES_PER_INTERVAL = 25
"""The trajectory fit works on an even grid of at most this many samples per kernel interval:
the filter is exact for input linear between samples, and at 25 per interval a cubic kernel is
that to 1e-4 of its height (finer recordings are resampled)."""


def _fit_trajectory(t: Array, y: Array, n_basis: int, K: float, alpha: float) -> Array:
    n = min(len(t), TRAJECTORY_SAMPLES_PER_INTERVAL * (n_basis - 3) + 1)
    even = np.linspace(t[0], t[-1], n)
    if n != len(t) or np.abs(t - even).max() > 1e-9 * (t[-1] - t[0]):  # the filter needs an even grid
        y = np.stack([np.interp(even, t, row) for row in y])
    # The rollout is start + F(kernels) w + (goal - start) F(1 - s), F the filter: linear in w.
    response, blend, A = _responses(n, n_basis, alpha, K)
    start, goal = y[:, 0], y[:, -1]
    residual = y - start[:, None] - (goal - start)[:, None] * blend
    return np.linalg.solve(A, response @ residual.T).T


# ---------------------------------------------------------------- the linear transformation system


@dataclass
class _LinearDMP:
    """The DMP of :mod:`skills.dmp` on R^d: the shared core of position and orientation."""

    weights: Array  # (d, n_basis)
    start: Array  # (d,)
    goal: Array  # (d,)
    duration: float
    K: float = K_DEFAULT
    alpha: float = ALPHA_DEFAULT

    @property
    def n_basis(self) -> int:
        return int(self.weights.shape[1])

    @classmethod
    def fit(cls, t: Array, y: Array, n_basis: int, K: float, alpha: float, method: str = "forcing") -> _LinearDMP:
        """Fit to ``y`` (d, N) at times ``t`` (N,) by ``method`` (see :data:`FIT_METHODS`)."""
        if not 4 <= n_basis <= 10_000:
            raise DMPError(f"n_basis must be in [4, 10000], got {n_basis}")
        if not 0 < K <= 10_000:  # e^sqrt(K) must stay far from float overflow in _filter
            raise DMPError(f"K must be in (0, 10000], got {K}")
        if not 0 < alpha <= 50:
            raise DMPError(f"alpha must be in (0, 50], got {alpha}")
        if method not in FIT_METHODS:
            raise DMPError(f"method must be one of {', '.join(FIT_METHODS)}, got {method!r}")
        duration = float(t[-1] - t[0])
        start, goal = y[:, 0].copy(), y[:, -1].copy()
        fit = _fit_forcing if method == "forcing" else _fit_trajectory
        weights = fit(t, y, n_basis, float(K), float(alpha))
        return cls(weights, start, goal, duration, float(K), float(alpha))

    def rollout(self, start: Array, goal: Array, duration: float, dt: float) -> tuple[Array, Array]:
        """Times (N,) and the rolled-out signal (d, N)."""
        _check_rollout(duration, dt)
        t = _time_grid(duration, dt)
        g = _grid(len(t), self.n_basis, self.alpha, self.K)
        # u - start = f + (goal - start) (1 - s); the filter starts from rest at 0.
        u = _spline_eval(g.j, g.B, self.weights)
        u += (goal - start)[:, None] * (1.0 - g.s)
        x = _filter(u, g)
        x += start[:, None]
        return t, x

    def to_dict(self) -> dict[str, Any]:
        return {
            "K": self.K, "alpha": self.alpha, "duration": self.duration,
            "start": self.start.tolist(), "goal": self.goal.tolist(), "weights": self.weights.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any], dim: int) -> _LinearDMP:
        try:
            weights = np.asarray(d["weights"], dtype=float)
            start = np.asarray(d["start"], dtype=float)
            goal = np.asarray(d["goal"], dtype=float)
            out = cls(weights, start, goal, float(d["duration"]), float(d["K"]), float(d["alpha"]))
        except KeyError as e:
            raise DMPError(f"DMP parameters lack {e.args[0]!r}") from None
        except (TypeError, ValueError) as e:
            raise DMPError(f"DMP parameters malformed: {e}") from None
        if weights.ndim != 2 or weights.shape[0] != dim or weights.shape[1] < 4:
            raise DMPError(f"DMP weights must have shape ({dim}, n_basis >= 4), got {weights.shape}")
        if start.shape != (dim,) or goal.shape != (dim,):
            raise DMPError(f"DMP start/goal must have shape ({dim},), got {start.shape} and {goal.shape}")
        if not (out.duration > 0 and 0 < out.K <= 10_000 and 0 < out.alpha <= 50):
            raise DMPError(f"DMP parameters out of range: duration {out.duration}, K {out.K}, alpha {out.alpha}")
        return out


# ---------------------------------------------------------------- public primitives


class _Primitive:
    """What both public primitives share: the linear core with its duration and kernel count."""

    _core: _LinearDMP

    @property
    def duration(self) -> float:
        """The demonstration's duration (s), the default of ``rollout``."""
        return self._core.duration

    @property
    def n_basis(self) -> int:
        return self._core.n_basis


class PositionDMP(_Primitive):
    """A discrete DMP over d position DoFs (d = 3 for a TCP path), learned from one demonstration."""

    def __init__(self, core: _LinearDMP) -> None:
        self._core = core

    @classmethod
    def fit(cls, t: Any, y: Any, n_basis: int = N_BASIS_DEFAULT, K: float = K_DEFAULT,
            alpha: float = ALPHA_DEFAULT, method: str = "forcing") -> PositionDMP:
        """Learn from samples ``y`` (T, d) at times ``t`` (T,) (any uneven, increasing grid).

        The demonstration should start and end at rest; its first and last samples become the
        default start and goal, ``t[-1] - t[0]`` the default duration. ``method`` is
        ``"forcing"`` (default, fast) or ``"trajectory"`` (for recordings with tremor or noise),
        see :data:`FIT_METHODS`.
        """
        t = _check_times(t)
        y = np.asarray(y, dtype=float)
        if y.ndim == 1:
            y = y[:, None]
        if y.ndim != 2 or len(y) != len(t):
            raise DMPError(f"y must have shape ({len(t)}, d), got {y.shape}")
        if not np.all(np.isfinite(y)):
            raise DMPError("y contains NaN or inf")
        return cls(_LinearDMP.fit(t, np.ascontiguousarray(y.T), int(n_basis), K, alpha, method))

    @property
    def start(self) -> Array:
        """The demonstration's start, the default of :meth:`rollout`."""
        return self._core.start.copy()

    @property
    def goal(self) -> Array:
        """The demonstration's goal, the default of :meth:`rollout`."""
        return self._core.goal.copy()

    @property
    def dim(self) -> int:
        return int(self._core.weights.shape[0])

    def rollout(self, start: Any = None, goal: Any = None, duration: float | None = None,
                dt: float = 0.001) -> tuple[Array, Array]:
        """Times (N,) from 0 to ``duration`` and positions (N, d), starting and ending at rest."""
        start = self.start if start is None else self._vector(start, "start")
        goal = self.goal if goal is None else self._vector(goal, "goal")
        t, y = self._core.rollout(start, goal, self.duration if duration is None else float(duration), dt)
        return t, np.ascontiguousarray(y.T)

    def _vector(self, v: Any, name: str) -> Array:
        v = np.asarray(v, dtype=float).reshape(-1)
        if v.shape != (self.dim,) or not np.all(np.isfinite(v)):
            raise DMPError(f"{name} must be {self.dim} finite numbers, got {v}")
        return v

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON parameters; :meth:`from_dict` restores an identical primitive."""
        return {"type": "position", **self._core.to_dict()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PositionDMP:
        if d.get("type") != "position":
            raise DMPError(f"not position DMP parameters (type {d.get('type')!r})")
        dim = len(d.get("start", ()))
        return cls(_LinearDMP.from_dict(d, dim))


def _unit_quats(q: Any, name: str) -> Array:
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (4,) or not np.all(np.isfinite(q)):
        raise DMPError(f"{name} must be unit quaternions [w, x, y, z] of shape (..., 4), got {q.shape}")
    n = np.sqrt(np.einsum("...i,...i->...", q, q))
    bad = np.flatnonzero(np.abs(np.atleast_1d(n) - 1.0) > 1e-3)
    if len(bad):
        raise DMPError(f"{name}: quaternion {bad[0]} has norm {np.atleast_1d(n)[bad[0]]:.4f}, expected 1")
    return q / n[..., None]


def _unit_quat(v: Any, name: str) -> Array:
    try:
        q = np.asarray(v, dtype=float).reshape(4)
    except (TypeError, ValueError):
        raise DMPError(f"{name} must be one unit quaternion [w, x, y, z], got {v!r}") from None
    return _unit_quats(q, name)


def _unwrap(e: Array) -> Array:
    """Rotation vectors (N, 3) to a goal made continuous along a turn, from the goal backwards.

    Near a half turn the log map's shortest rotation flips to the other way round; a hand that
    turned 180 deg or a little more is then read as turning back. Each vector is replaced by the
    same rotation the other way round (``e - 2 pi e / |e|``) where that is closer to its
    successor's, so the error keeps the direction the teacher turned (and may exceed pi).
    """
    e = np.array(e, float)
    if len(e) < 2 or float(np.max(np.linalg.norm(e, axis=1))) < np.pi / 2:
        return e  # far from a half turn: the shortest rotation is continuous
    for i in range(len(e) - 2, -1, -1):
        n = float(np.linalg.norm(e[i]))
        if n > 1e-9:
            other = e[i] * (1.0 - 2.0 * np.pi / n)
            if np.linalg.norm(other - e[i + 1]) < np.linalg.norm(e[i] - e[i + 1]):
                e[i] = other
    return e


def _same_way(e0: Array, taught: Array) -> Array:
    """``e0`` or the same rotation the other way round, whichever is nearer the taught start."""
    n = float(np.linalg.norm(e0))
    if n < 1e-9:
        return e0
    other = e0 * (1.0 - 2.0 * np.pi / n)
    return other if np.linalg.norm(other - taught) < np.linalg.norm(e0 - taught) else e0


class QuaternionDMP(_Primitive):
    """An orientation DMP (Ude et al. 2014 log-map error, integrated in the log space).

    The error to the goal is unwrapped along the demonstration (:func:`_unwrap`), so a turn of
    180 deg or more is learned the way the teacher turned; a new start turns the way nearer to
    the taught one.
    """

    def __init__(self, core: _LinearDMP, start: Array, goal: Array) -> None:
        self._core = core
        self._start = start
        self._goal = goal

    @staticmethod
    def _error(q: Array, goal: Array) -> Array:
        """Rotation vectors ``2 log(conj(q) * goal)`` (N, 3): from ``q`` to the goal, in ``q``'s axes.

        ``q -> conj(q) * goal`` is linear in ``q``; applying its 4x4 matrix (built from
        :func:`quat_mul` on the unit quaternions) is one matrix product instead of N products.
        """
        basis = np.eye(4)
        to_goal = quat_mul(quat_conj(basis), goal)  # row i: image of basis quaternion i
        return quat_log(np.atleast_2d(q) @ to_goal)

    @classmethod
    def fit(cls, t: Any, q: Any, n_basis: int = N_BASIS_DEFAULT, K: float = K_DEFAULT,
            alpha: float = ALPHA_DEFAULT, method: str = "forcing") -> QuaternionDMP:
        """Learn from unit quaternions ``q`` (T, 4) ``[w, x, y, z]`` at times ``t`` (T,).

        ``method`` as for :meth:`PositionDMP.fit`.
        """
        t = _check_times(t)
        q = _unit_quats(q, "q")
        if q.ndim != 2 or len(q) != len(t):
            raise DMPError(f"q must have shape ({len(t)}, 4), got {q.shape}")
        start, goal = q[0].copy(), q[-1].copy()
        core = _LinearDMP.fit(t, np.ascontiguousarray(_unwrap(cls._error(q, goal)).T), int(n_basis), K, alpha, method)
        return cls(core, start, goal)

    @property
    def start(self) -> Array:
        return self._start.copy()

    @property
    def goal(self) -> Array:
        return self._goal.copy()

    def rollout(self, start: Any = None, goal: Any = None, duration: float | None = None,
                dt: float = 0.001) -> tuple[Array, Array]:
        """Times (N,) and unit quaternions (N, 4), sign-continuous, from ``start`` to ``goal``."""
        start = self._start if start is None else _unit_quat(start, "start")
        goal = self._goal if goal is None else _unit_quat(goal, "goal")
        e0 = _same_way(self._error(start, goal)[0], self._core.start)
        duration = self.duration if duration is None else float(duration)
        t, e = self._core.rollout(e0, np.zeros(3), duration, dt)
        from_goal = quat_mul(goal, np.eye(4))  # row i: goal * basis quaternion i (linear map)
        return t, quat_exp(-e.T) @ from_goal

    def to_dict(self) -> dict[str, Any]:
        return {"type": "quaternion", "q_start": self._start.tolist(), "q_goal": self._goal.tolist(),
                **self._core.to_dict()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> QuaternionDMP:
        if d.get("type") != "quaternion":
            raise DMPError(f"not quaternion DMP parameters (type {d.get('type')!r})")
        try:
            start = _unit_quat(d["q_start"], "q_start")
            goal = _unit_quat(d["q_goal"], "q_goal")
        except KeyError as e:
            raise DMPError(f"DMP parameters lack {e.args[0]!r}") from None
        return cls(_LinearDMP.from_dict(d, 3), start, goal)
