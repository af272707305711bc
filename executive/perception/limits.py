"""The thresholds that decide when a container's estimate is trusted.

Each limit is set well above what a correct estimate shows and well below what a wrong one
does; the measured values behind each choice are in docs/perception.md ("Trust"). Edge-refined
corners on the sim's 640x480 renders fit the planar model to 0.01-0.02 px RMS, a free board
pose floats less than 1 mm above the table and tilts less than 0.4 deg, and the markers of one
container agree to a tenth of a millimetre and a few hundredths of a degree.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class TrustLimits:
    """When a frame's estimate is rejected, and when the fused estimate is trusted."""

    # One frame, one container.
    max_rms_px: float = 0.35  # reprojection RMS of the planar fit over all corners
    max_height_m: float = 0.006  # free 6-DoF board pose above/below the table plane ...
    corner_bias_px: float = 0.15  # ... or more where markers this small in the image cannot tell (one marker seen)
    height_sigmas: float = 4.0  # ... or more than this many standard deviations of a board's fitted height
    max_tilt_deg: float = 5.0  # free board pose of two or more markers
    max_tilt_shift_m: float = 0.004  # markers high up (a shelf's top) shifted sideways by that tilt
    max_marker_tilt_deg: float = 15.0  # a single marker's IPPE branch nearest the table's normal
    max_edge_shift_px: float = 1.0  # all markers' edges moved this far together (overexposure measured: 0.3-0.5 px)
    agree_pos_m: float = 0.008  # two markers of a container place it this close ...
    agree_yaw_deg: float = 2.0  # ... and turned this alike
    sigma_floor_px: float = 0.1  # corner noise assumed at least, for the covariance
    # Several frames.
    min_seen_fraction: float = 0.5  # seen in fewer frames than this: not seen
    max_rejected_fraction: float = 0.2  # more frames rejected than this: rejected
    gate_pos_m: float = 0.005  # a frame this far from the median of the others is an outlier
    gate_yaw_deg: float = 1.0
    max_sigma_pos_m: float = 0.003  # fused uncertainty above this: rejected as too uncertain
    max_sigma_yaw_deg: float = 0.5
    # The whole scene.
    max_camera_tilt_deg: float = 0.5  # the table plane tilted this much in every board: the camera's calibration is off
    # The surveyed reference markers (docs/perception.md, "The surveyed reference").
    max_reference_rms_px: float = 0.5  # a reference's corners miss the camera the others agree on
    max_camera_correction_m: float = 0.008  # the references put the camera this far from its calibration: it moved
    max_camera_correction_deg: float = 0.8  # (twice the harsh condition's calibration error)
