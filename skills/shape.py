"""What of a recorded hand motion is shape and what is noise: a stated cut-off, not a fit.

A teleoperated demonstration carries the teacher's hand tremor (physiological and
enhanced tremor, 3-12 Hz; the sim's teachers tremble at 3-8 Hz). Voluntary reaching is much
slower: a point-to-point reach of duration D has its energy below about 1/D, and the quickest
deliberate corrections of a hand take about 0.2-0.3 s, i.e. below about 2 Hz. handloop learns
what lies below :data:`CUTOFF_HZ` and treats what lies above as noise.

The filter is a zero-phase Gaussian (no lag, so a motion is not shifted in time against the
gripper events, and no overshoot: every smoothed pose is a weighted mean of recorded ones, so
a path that stays inside a container stays inside it). Its gain is exp(-2 pi^2 sigma^2 f^2):
1/2 at the cut-off of 2 Hz, 0.84 at 1 Hz, 0.21 at 3 Hz, 0.013 at 5 Hz, below 1e-4 from 7 Hz.

Each motion is smoothed on its own, with its end poses held beyond its ends: a motion's start
and goal stay the recorded samples where the robot stood (at a grasp, the pose it grasped
from), and a quick descent before a short pause is not smeared into the grasp.
"""

from __future__ import annotations

import math

import numpy as np

from handloop.executive.geometry import continuous_quats

from .demonstration import gaussian_smooth

CUTOFF_HZ = 2.0
"""Frequency (Hz) at which the shape filter's gain is 1/2: human reaching lies below, tremor above."""

SIGMA_S = math.sqrt(math.log(2.0) / 2.0) / (math.pi * CUTOFF_HZ)
"""The Gaussian's standard deviation in seconds (0.094 s for a 2 Hz cut-off)."""


def gain(f_hz: float | np.ndarray, sigma_s: float = SIGMA_S) -> float | np.ndarray:
    """The shape filter's amplitude gain at frequency ``f_hz``."""
    return np.exp(-2.0 * (math.pi * sigma_s * np.asarray(f_hz, float)) ** 2)


def smooth_motion(t: np.ndarray, p: np.ndarray, q: np.ndarray, sigma_s: float = SIGMA_S) -> tuple[np.ndarray, np.ndarray]:
    """The shape of one motion: positions (N, 3) and unit quaternions (N, 4) low-passed.

    ``t`` may be unevenly spaced (time-stamp jitter): the kernel's width in samples comes from
    the median step. The first and last samples are kept exactly.
    """
    t = np.asarray(t, float)
    if len(t) < 3:
        return np.array(p, float), np.array(q, float)
    width = sigma_s / float(np.median(np.diff(t)))
    ps = gaussian_smooth(np.array(p, float), width)
    qc = continuous_quats(np.asarray(q, float))
    qs = np.array(gaussian_smooth(qc, width))
    qs /= np.linalg.norm(qs, axis=1, keepdims=True)
    ps[0], ps[-1] = p[0], p[-1]
    qs[0], qs[-1] = qc[0], qc[-1]
    return ps, qs
