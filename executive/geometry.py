"""Rigid-body poses: the one place where frames, quaternions and transforms are defined.

Conventions (see docs/architecture.md):
- A pose is a 4x4 homogeneous transform ``T_a_b`` (numpy float64) that maps coordinates in
  frame b to frame a, so ``T_a_c = T_a_b @ T_b_c``.
- Quaternions are unit quaternions ``[w, x, y, z]``; arrays of them have shape (N, 4).
- A planar pose on the table is ``(x, y, yaw)``: metres in the world frame, yaw in radians
  about world z (the CLI speaks degrees and converts at its edge).
"""

from __future__ import annotations

import math

import numpy as np

Array = np.ndarray


def transform(R: Array | None = None, p: Array | None = None) -> Array:
    """A 4x4 transform from a rotation matrix and a translation (either may be omitted)."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if p is not None:
        T[:3, 3] = p
    return T


def rot_z(yaw: float) -> Array:
    """Rotation matrix about z by ``yaw`` radians."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def planar(x: float, y: float, yaw: float, z: float = 0.0) -> Array:
    """The transform of a frame standing on the table at ``(x, y)`` turned by ``yaw`` radians."""
    return transform(rot_z(yaw), np.array([x, y, z]))


def planar_of(T: Array) -> tuple[float, float, float]:
    """``(x, y, yaw)`` of a transform, yaw read from its x axis projected onto the table."""
    return float(T[0, 3]), float(T[1, 3]), float(np.arctan2(T[1, 0], T[0, 0]))


def wrap(a: float) -> float:
    """The angle ``a`` (rad) in (-pi, pi]."""
    return float(np.arctan2(np.sin(a), np.cos(a)))


def inverse(T: Array) -> Array:
    """Inverse of a rigid transform (cheaper and exacter than ``np.linalg.inv``)."""
    Ti = np.eye(4)
    R = T[:3, :3]
    Ti[:3, :3] = R.T
    Ti[:3, 3] = -R.T @ T[:3, 3]
    return Ti


def quat_to_matrix(q: Array) -> Array:
    """Rotation matrix (3, 3) of a unit quaternion ``[w, x, y, z]``, or (N, 3, 3) of (N, 4)."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    )
    return R.reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat(R: Array) -> Array:
    """Unit quaternion ``[w, x, y, z]`` (w >= 0) of a rotation matrix (3, 3) or (N, 3, 3)."""
    R = np.asarray(R, dtype=float)
    if R.ndim == 2:
        return _matrix_to_quat_one(R)
    m = R.reshape(-1, 3, 3)
    # Shepperd's method, vectorised: for each matrix use the largest of the four squared
    # components as the divisor, which keeps the result well conditioned.
    d = np.stack([
        1.0 + m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2],
        1.0 + m[:, 0, 0] - m[:, 1, 1] - m[:, 2, 2],
        1.0 - m[:, 0, 0] + m[:, 1, 1] - m[:, 2, 2],
        1.0 - m[:, 0, 0] - m[:, 1, 1] + m[:, 2, 2],
    ], axis=1)
    k = np.argmax(d, axis=1)
    s = 2.0 * np.sqrt(np.maximum(d[np.arange(len(m)), k], 1e-300))
    a21, a12 = m[:, 2, 1], m[:, 1, 2]
    a02, a20 = m[:, 0, 2], m[:, 2, 0]
    a10, a01 = m[:, 1, 0], m[:, 0, 1]
    cand = np.stack([
        np.stack([0.25 * s, (a21 - a12) / s, (a02 - a20) / s, (a10 - a01) / s], axis=1),
        np.stack([(a21 - a12) / s, 0.25 * s, (a01 + a10) / s, (a02 + a20) / s], axis=1),
        np.stack([(a02 - a20) / s, (a01 + a10) / s, 0.25 * s, (a12 + a21) / s], axis=1),
        np.stack([(a10 - a01) / s, (a02 + a20) / s, (a12 + a21) / s, 0.25 * s], axis=1),
    ], axis=0)
    out = cand[k, np.arange(len(m))]
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    out[out[:, 0] < 0] *= -1.0
    return out.reshape(R.shape[:-2] + (4,))


def _matrix_to_quat_one(m: Array) -> Array:
    """:func:`matrix_to_quat` of one matrix, in plain floats (single poses are the hot path)."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = m.tolist()
    d = (1.0 + a00 + a11 + a22, 1.0 + a00 - a11 - a22, 1.0 - a00 + a11 - a22, 1.0 - a00 - a11 + a22)
    k = max(range(4), key=d.__getitem__)
    s = 2.0 * math.sqrt(max(d[k], 1e-300))
    if k == 0:
        q = (0.25 * s, (a21 - a12) / s, (a02 - a20) / s, (a10 - a01) / s)
    elif k == 1:
        q = ((a21 - a12) / s, 0.25 * s, (a01 + a10) / s, (a02 + a20) / s)
    elif k == 2:
        q = ((a02 - a20) / s, (a01 + a10) / s, 0.25 * s, (a12 + a21) / s)
    else:
        q = ((a10 - a01) / s, (a02 + a20) / s, (a12 + a21) / s, 0.25 * s)
    out = np.array(q)
    out /= np.linalg.norm(out)
    return -out if out[0] < 0 else out


def quat_mul(a: Array, b: Array) -> Array:
    """Hamilton product ``a * b`` (broadcasts over leading axes)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_conj(q: Array) -> Array:
    """Conjugate (the inverse of a unit quaternion)."""
    q = np.array(q, dtype=float)
    q[..., 1:] *= -1.0
    return q


def quat_log(q: Array) -> Array:
    """Rotation vector (axis * angle, radians) of unit quaternions: the log map times two."""
    q = np.asarray(q, float)
    q = np.where(q[..., :1] < 0, -q, q)  # shortest rotation
    v = q[..., 1:]
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(n, q[..., :1])
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(n > 1e-12, angle / n, 2.0)
    return v * scale


def quat_exp(r: Array) -> Array:
    """Unit quaternion of a rotation vector (inverse of :func:`quat_log`)."""
    r = np.asarray(r, float)
    angle = np.linalg.norm(r, axis=-1, keepdims=True)
    half = 0.5 * angle
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(angle > 1e-12, np.sin(half) / angle, 0.5)
    return np.concatenate([np.cos(half), r * scale], axis=-1)


def quat_angle(a: Array, b: Array) -> Array:
    """Angle in radians between two orientations (shortest rotation)."""
    d = np.abs(np.sum(np.asarray(a, float) * np.asarray(b, float), axis=-1))
    return 2.0 * np.arccos(np.clip(d, -1.0, 1.0))


def pose_to_transform(p: Array, q: Array) -> Array:
    """4x4 transform(s) of position(s) (.., 3) and quaternion(s) (.., 4)."""
    p = np.asarray(p, float)
    R = quat_to_matrix(q)
    T = np.zeros(p.shape[:-1] + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = p
    T[..., 3, 3] = 1.0
    return T


def transform_to_pose(T: Array) -> tuple[Array, Array]:
    """Position(s) (.., 3) and quaternion(s) (.., 4) of 4x4 transform(s)."""
    T = np.asarray(T, float)
    return T[..., :3, 3].copy(), matrix_to_quat(T[..., :3, :3])


def continuous_quats(q: Array) -> Array:
    """Flip signs along a quaternion sequence (N, 4) so neighbours lie in the same hemisphere."""
    q = np.array(q, dtype=float)
    for i in range(1, len(q)):
        if np.dot(q[i], q[i - 1]) < 0:
            q[i] = -q[i]
    return q


def planar_error(a: tuple[float, float, float], b: tuple[float, float, float]) -> tuple[float, float]:
    """(position distance m, |yaw difference| deg) between two planar poses (x, y, yaw rad)."""
    dyaw = np.arctan2(np.sin(a[2] - b[2]), np.cos(a[2] - b[2]))
    return float(np.hypot(a[0] - b[0], a[1] - b[1])), float(abs(np.degrees(dyaw)))


def convex_apart(a: Array, b: Array, gap: float = 0.0) -> bool:
    """Whether two convex polygons (corners (N, 2) in order) are separated by more than ``gap``
    metres: the separating axis test over both polygons' edge normals (touching is apart only
    for ``gap`` < 0)."""
    for poly in (a, b):
        for k in range(len(poly)):
            edge = poly[(k + 1) % len(poly)] - poly[k]
            n = np.array([-edge[1], edge[0]]) / np.linalg.norm(edge)
            sa, sb = a @ n, b @ n
            if sa.max() + gap < sb.min() or sb.max() + gap < sa.min():
                return True
    return False


def rectangle(x: float, y: float, yaw: float, half: tuple[float, float]) -> Array:
    """The four corners (4, 2), counter-clockwise, of a ``2 half[0]`` by ``2 half[1]`` rectangle
    centred at ``(x, y)`` and turned by ``yaw`` radians."""
    hx, hy = half
    corners = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    c, s = np.cos(yaw), np.sin(yaw)
    return corners @ np.array([[c, s], [-s, c]]) + [x, y]
