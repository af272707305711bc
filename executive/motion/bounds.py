"""Cheap, rigorous bounds for the collision check: distances from below, motion from above.

The collision check (:mod:`executive.motion.collision`) needs, for many configurations at once,
the distance of every robot body to every obstacle box, but only where it is small, and a bound
on how far a body can move between two configurations. Everything here is numpy over all
configurations and pairs at once (a numpy call costs 1-6 us on the target machine whatever its
size; a python-fcl query, about 20 us):

- :func:`box_gaps`: a point (a body's bounding-sphere centre) to every box, exact;
- :func:`separation`: a body's vertices projected onto an obstacle box's three axes (a
  separating-axis bound). For any set X and box Y and unit n,
  ``|x - y| >= min_X n.x - max_Y n.y``, so the largest gap along the box's axes is a lower bound
  on the distance, and it is the exact distance when the closest point of the box lies on one
  of its faces (a hand above a crate wall, a held block above the table);
- :func:`axis_distances` and :func:`motion_bound`: how far any point of a body can move when
  the joints travel ``TV_j``: ``sum_j TV_j (D_j + sum_(k>j) TV_k rho_k)``, with ``D_j`` the
  body's distance from joint j's axis at the start, and ``rho_k`` a bound on that distance
  over all configurations (only joints after j change a point's distance from axis j).
"""

from __future__ import annotations

import numpy as np


def box_gaps(P: np.ndarray, R_cols: np.ndarray, cR: np.ndarray, half: np.ndarray) -> np.ndarray:
    """(M, O) distance from points P (M, 3) to every box (0 inside).

    ``R_cols`` (3, 3 O) holds the boxes' rotations, x columns of all boxes first, then y, then
    z; ``cR`` (3, O) their centres times them; ``half`` (3, O). One matrix product takes every
    point into every box's frame: R^T (p - c) = p R - c R. (Coordinates stay in separate slabs:
    numpy sums over a trailing axis of length 3 are several times slower than three adds.)
    """
    local = (P @ R_cols).reshape(len(P), 3, -1) - cR
    g = np.maximum(np.abs(local) - half, 0.0)
    g *= g
    return np.sqrt(g[:, 0] + g[:, 1] + g[:, 2])


def separation(verts_t: np.ndarray, T: np.ndarray, R: np.ndarray, c: np.ndarray, half: np.ndarray) -> np.ndarray:
    """(K,) lower bounds on the distance between K bodies and K boxes (0 where not separated).

    ``verts_t`` (K, 3, V): each body's vertices (as columns) in its joint frame; ``T`` (K, 4, 4)
    the joint frames; ``R`` (K, 3, 3), ``c`` (K, 3), ``half`` (K, 3) the boxes.
    """
    Rt = R.transpose(0, 2, 1)
    A = Rt @ T[:, :3, :3]  # joint frame -> box frame
    b = Rt @ (T[:, :3, 3] - c)[:, :, None]  # (K, 3, 1)
    local = A @ verts_t + b  # (K, 3, V) in the box frame
    gap = np.maximum(local.min(axis=2) - half, -half - local.max(axis=2))
    return np.maximum(gap.max(axis=1), 0.0)


def axis_distances(P: np.ndarray, radii: np.ndarray, joints: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(N, B, 7) largest distance of each body from each joint's axis (0 for joints after its own).

    ``P`` (N, B, 3): bounding-sphere centres, ``radii`` (B,); ``joints`` (N, 8, 4, 4) the joint
    frames (the Panda's joints turn about their frame's z axis); ``mask`` (B, 7) whether joint
    j moves body b.
    """
    o = joints[:, None, 1:, :3, 3]  # (N, 1, 7, 3) a point on each axis
    z = joints[:, None, 1:, :3, 2]  # (N, 1, 7, 3) its direction
    d = [P[:, :, None, k] - o[..., k] for k in range(3)]  # (N, B, 7) per coordinate
    along = d[0] * z[..., 0] + d[1] * z[..., 1] + d[2] * z[..., 2]
    perp2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2] - along * along
    return (np.sqrt(np.maximum(perp2, 0.0)) + radii[None, :, None]) * mask


def reach(tv: np.ndarray, Da: np.ndarray, Db: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """(K, B, 7) bound on each body's distance from each joint axis during K motions.

    At either end the distance is ``Da`` or ``Db`` (K, B, 7); on the way only the joints after
    j change it, by at most ``sum_(k>j) TV_k rho_k`` (``tv`` (K, 7), ``rho`` (B, 7)).
    """
    tr = tv[:, None, :] * rho[None]  # (K, B, 7): TV_k rho_k
    later = np.cumsum(tr[..., ::-1], axis=-1)[..., ::-1] - tr  # sum over k > j
    return np.minimum(Da, Db) + later


def motion_bound(tv: np.ndarray, Da: np.ndarray, Db: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """(K, B) how far any point of each body can move on K motions with joint travel ``tv`` (K, 7).

    ``Da``, ``Db`` (K, B, 7): axis distances at the two ends, ``rho`` (B, 7): each body's
    distance bound from each axis over all configurations. The sum over joints of travel times
    lever arm (:func:`reach`), or of travel times the worst-case lever arm, whichever is smaller.
    """
    near = (reach(tv, Da, Db, rho) * tv[:, None, :]).sum(axis=-1)
    return np.minimum(near, tv @ rho.T)


def chord_bound(moved: np.ndarray, h: np.ndarray, speed: np.ndarray, accel: np.ndarray, D: np.ndarray,
                rho: np.ndarray) -> np.ndarray:
    """(K, B) bound on what a motion needs for ``L_a + L_b - 2 c >= bound`` to keep clearance c.

    For a point p of a body, ``|p(t) - chord(t)| <= h^2 / 8 max |p''|`` (linear interpolation
    error of a C2 curve over a time interval h), so on the way p stays within
    ``(|p(b) - p(a)|)/2 + h^2/8 max|p''|`` of the nearer end's distance reasoning: the motion
    keeps the clearance if ``L_a + L_b - 2 c >= |p(b) - p(a)| + h^2/4 max|p''|``. ``moved``
    (K, B) bounds ``|p(b) - p(a)|`` for every point of the body; ``speed``, ``accel`` (K, 7)
    bound the joints' |velocity| and |acceleration| on the way; ``D`` (K, B, 7) the body's
    distance from each axis on the way (:func:`reach`); ``rho`` (B, 7) its distance from each
    joint's origin. With W_(<j) the summed speed of the joints before j,
    ``|p''| <= sum_j |a_j| D_j + sum_j |v_j| (2 W_(<j) rho_j + sum_(k>=j) |v_k| D_k)``
    (the axes turn with the joints before them; p moves relative to axis j with the joints after).
    """
    VD = speed[:, None, :] * D  # (K, B, 7)
    from_j = np.cumsum(VD[..., ::-1], axis=-1)[..., ::-1]  # sum over k >= j
    before = (np.cumsum(speed, axis=1) - speed)[:, None, :]  # W_(<j)
    pdd = (accel[:, None, :] * D + speed[:, None, :] * (2.0 * before * rho[None] + from_j)).sum(axis=-1)
    return moved + (0.25 * h * h)[:, None] * pdd


def moved(Pa: np.ndarray, Pb: np.ndarray, Ra: np.ndarray, Rb: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """(K, B) bound on how far any point of each body is from itself between two configurations.

    ``Pa``, ``Pb`` (K, B, 3): bounding-sphere centres; ``Ra``, ``Rb`` (K, B, 3, 3): the bodies'
    rotations; a point r from the centre moves by at most |delta c| + angle * r.
    """
    dc = Pb - Pa
    cos = ((Ra * Rb).sum(axis=(-2, -1)) - 1.0) * 0.5
    angle = np.arccos(np.minimum(np.maximum(cos, -1.0), 1.0))
    return np.sqrt((dc * dc).sum(axis=-1)) + angle * radii
