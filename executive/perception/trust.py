"""Several frames' verdicts on a container fused into one trusted (or refused) estimate.

A container is ``located`` when it was seen in most frames, hardly any frame was rejected, the
frames agree (frames far from the median are outliers, and too many outliers is a rejection), and
the fused uncertainty is small. Otherwise it is ``not_seen`` or ``rejected``, with the reason of
the frames that decided it. The uncertainty is what one frame's fit claims (from its residuals,
with a floor) plus the spread between frames; it is not divided by the number of frames, because
the frames of a camera that stands still share their errors.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import Literal

import numpy as np

from handloop.executive import geometry as g
from handloop.executive.perception.checks import FrameVerdict
from handloop.executive.perception.estimate import Pose2
from handloop.executive.perception.limits import TrustLimits

Status = Literal["located", "not_seen", "rejected"]


@dataclass(frozen=True)
class ContainerEstimate:
    """Perception's answer for one container.

    ``pose`` is (x, y, yaw) in the world (metres, radians) when ``status`` is ``located``, else
    None; ``sigma`` is (position m, yaw rad), one standard deviation. ``reason`` says why a
    container is not located, or what a located one had to do without (a marker not seen).
    """

    id: str
    kind: str
    status: Status
    pose: Pose2 | None = None
    sigma: tuple[float, float] | None = None
    reason: str = ""
    frames: int = 0  # frames the pose rests on
    markers: tuple[int, ...] = ()  # marker ids the pose rests on

    @property
    def located(self) -> bool:
        return self.status == "located"

    @property
    def T_world(self) -> np.ndarray | None:
        return None if self.pose is None else g.planar(*self.pose)

    def to_json(self, truth: Pose2 | None = None) -> dict:
        """The CLI's JSON form: pose and truth as ``[x, y, yaw_deg]``."""
        def deg(p: Pose2 | None) -> list[float] | None:
            return None if p is None else [round(p[0], 5), round(p[1], 5), round(float(np.degrees(p[2])), 4)]

        d = {"id": self.id, "kind": self.kind, "status": self.status, "pose": deg(self.pose)}
        if truth is not None:
            d["truth"] = deg(truth)
        d["sigma"] = None if self.sigma is None else [round(self.sigma[0], 6), round(float(np.degrees(self.sigma[1])), 5)]
        d["reason"] = self.reason
        d["frames"] = self.frames
        d["markers"] = list(self.markers)
        return d


def fuse(verdicts: list[FrameVerdict], limits: TrustLimits) -> ContainerEstimate:
    """One container's estimate from its verdicts in several frames (at least one)."""
    if not verdicts:
        raise ValueError("fuse needs the verdicts of at least one frame")
    first = verdicts[0]
    n = len(verdicts)

    def answer(status: Status, reason: str, **kw) -> ContainerEstimate:
        return ContainerEstimate(first.container, first.kind, status, reason=reason, **kw)

    ok = [v for v in verdicts if v.status == "ok"]
    rejected = [v for v in verdicts if v.status == "rejected"]
    seen = len(ok) + len(rejected)
    if seen == 0 or seen < limits.min_seen_fraction * n:
        reason = _most_common([v.reason for v in verdicts if v.status == "not_seen"])
        return answer("not_seen", f"{reason} in {n - seen} of {n} frames" if n > 1 else reason)
    if len(rejected) > limits.max_rejected_fraction * seen:
        reason = _most_common([v.reason for v in rejected])
        return answer("rejected", f"{reason} ({len(rejected)} of {seen} frames)" if seen > 1 else reason)

    poses = np.array([v.pose for v in ok])
    centre = _median_pose(poses)
    dpos = np.hypot(poses[:, 0] - centre[0], poses[:, 1] - centre[1])
    dyaw = np.abs(_wrap(poses[:, 2] - centre[2]))
    inlier = (dpos <= limits.gate_pos_m) & (dyaw <= np.radians(limits.gate_yaw_deg))
    outliers = int(np.sum(~inlier))
    if outliers > limits.max_rejected_fraction * seen:
        return answer("rejected", f"the estimates jump between frames: {outliers} of {seen} frames lie more than "
                                  f"{limits.gate_pos_m * 1000:.0f} mm or {limits.gate_yaw_deg:g} deg from the median")
    good = [v for v, keep in zip(ok, inlier) if keep]
    P = poses[inlier]
    yaw = centre[2] + float(np.mean(_wrap(P[:, 2] - centre[2])))
    pose = (float(np.mean(P[:, 0])), float(np.mean(P[:, 1])), float(_wrap(np.array([yaw]))[0]))
    cov = np.mean([v.cov for v in good], axis=0)
    spread = np.var(np.column_stack([P[:, :2], _wrap(P[:, 2] - pose[2])]), axis=0)
    sigma_pos = float(np.sqrt(cov[0, 0] + cov[1, 1] + spread[0] + spread[1]))
    sigma_yaw = float(np.sqrt(cov[2, 2] + spread[2]))
    markers = tuple(sorted({i for v in good for i in v.used}))
    if sigma_pos > limits.max_sigma_pos_m or sigma_yaw > np.radians(limits.max_sigma_yaw_deg):
        return answer("rejected", f"too uncertain: sigma {sigma_pos * 1000:.1f} mm, {np.degrees(sigma_yaw):.2f} deg "
                                  f"(limits {limits.max_sigma_pos_m * 1000:.0f} mm, {limits.max_sigma_yaw_deg:g} deg)",
                      sigma=(sigma_pos, sigma_yaw), frames=len(good), markers=markers)
    notes = sorted({note for v in good for note in v.reason.split("; ") if note})
    if len(good) < n:
        notes.append(f"{len(good)} of {n} frames used")
    return ContainerEstimate(first.container, first.kind, "located", pose, (sigma_pos, sigma_yaw), "; ".join(notes), len(good), markers)


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.arctan2(np.sin(a), np.cos(a))


def _median_pose(poses: np.ndarray) -> tuple[float, float, float]:
    """Coordinate-wise median, yaw taken relative to the first frame so that +-pi does not split it."""
    ref = poses[0, 2]
    return float(np.median(poses[:, 0])), float(np.median(poses[:, 1])), float(ref + np.median(_wrap(poses[:, 2] - ref)))


def _most_common(reasons: list[str]) -> str:
    return Counter(reasons).most_common(1)[0][0] if reasons else ""
