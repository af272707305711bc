"""Teacher styles: how different people demonstrate the same task (docs/teacher.md).

A :class:`Style` is the part of a teacher that varies between people and between teleoperation
drivers: how fast the hand moves and turns, how much it trembles and at which frequencies, how
long it pauses, whether it enters a container straight down or at a slant, how it turns the
grasp on a block, how precisely it grasps and lets go, how high it carries the block, whether it
overshoots and corrects, how the recorder samples, and whether the teacher presses the
segment marks at all. The scripted teacher (:mod:`sim.teacher`) reads every choice from here.

Named styles are fixed points of that space; ``random`` draws every parameter from its range
(:data:`RANGES`) with the seed, so one seed gives one teacher. ``scripted`` is the teacher of
the paper's experiment series (the default): its seed-for-seed demonstrations are those handloop
has always recorded.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np


@dataclass(frozen=True)
class Style:
    """One teacher's way of demonstrating (units in the field comments)."""

    name: str = "scripted"
    peak_speed: float = 0.35  # m/s: the hand's minimum-jerk peak speed is never above this
    peak_turn_deg: float = 60.0  # deg/s: ... nor its turning rate
    tempo: float = 1.0  # nominal durations of the reaches are multiplied by this
    joint_pace: float = 0.4  # fraction of the joints' speed limits the teacher's pace stays under
    skew: tuple[float, float] = (0.8, 1.25)  # range of the speed profile's time warp (above 1: slow start)
    tremor_mm: float = 0.4  # RMS translation per axis
    tremor_deg: float = 0.05  # RMS rotation per axis
    tremor_hz: tuple[float, float] = (3.0, 9.0)
    pause_scale: float = 1.0  # pauses are their nominal length times this (times 0.7-1.4) ...
    pause_limits: tuple[float, float] = (0.0, 10.0)  # ... kept within these bounds (s)
    entry_deg: float = 0.0  # the descent into a container leans this far from vertical
    grasp_yaw_deg: float = 0.0  # the hand is turned this far about the vertical on the block (0, 90, 180)
    grasp_offset_mm: float = 0.0  # the grasp misses the block's centre by up to this, in the plane
    lift_clearance: float = 0.03  # m: a lifted block's underside clears the walls of a crate by this
    overshoot: float = 0.0  # free moves overshoot by this fraction of their length (at most 4 cm) and come back
    release_drop: float = 0.002  # m: the block is let go this far above the sink's floor
    rate_hz: float = 250.0  # recorder sampling rate
    jitter: float = 0.0  # each sampling interval is the period times 1 +- this (uneven time stamps)
    marks: bool = True  # whether the teacher presses the segment-mark button

    def parameters(self) -> dict[str, object]:
        """Every parameter, JSON-ready (for a demonstration's metadata)."""
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v) for f in fields(self)}


SCRIPTED = Style()

STYLES: dict[str, Style] = {
    s.name: s for s in (
        SCRIPTED,
        Style("careful", peak_speed=0.15, peak_turn_deg=30.0, tempo=1.6, joint_pace=0.3, skew=(1.15, 1.4),
              tremor_mm=0.3, pause_scale=2.0, pause_limits=(0.4, 1.0), lift_clearance=0.05,
              release_drop=0.001, rate_hz=1000.0, jitter=0.3),
        Style("fast_tremor", peak_speed=0.95, peak_turn_deg=150.0, tempo=0.4, joint_pace=0.6, skew=(0.7, 1.1),
              tremor_mm=1.2, tremor_deg=0.15, tremor_hz=(3.0, 7.0), pause_scale=0.5, pause_limits=(0.1, 0.5),
              entry_deg=30.0, grasp_yaw_deg=90.0, rate_hz=500.0, jitter=0.2),
        Style("diagonal", peak_speed=0.5, peak_turn_deg=90.0, tempo=0.8, entry_deg=40.0, grasp_offset_mm=3.0,
              lift_clearance=0.06),
        Style("no_marks", marks=False, tremor_mm=0.6, rate_hz=200.0, jitter=0.1),
        Style("sloppy", peak_speed=0.6, peak_turn_deg=120.0, tempo=0.7, joint_pace=0.45, tremor_mm=0.8,
              tremor_hz=(4.0, 8.0), grasp_offset_mm=5.0, overshoot=0.1, release_drop=0.01,
              lift_clearance=0.08, rate_hz=120.0, jitter=0.3, pause_limits=(0.1, 1.0)),
        Style("turned", peak_speed=0.4, peak_turn_deg=180.0, grasp_yaw_deg=180.0, tremor_mm=0.5,
              rate_hz=100.0, jitter=0.2),
    )
}
"""The named styles (``handloop teach --style NAME``)."""

RANGES: dict[str, tuple[float, float]] = {
    "peak_speed": (0.1, 1.0),
    "peak_turn_deg": (20.0, 180.0),
    "tremor_mm": (0.0, 2.0),
    "pause_lo": (0.1, 0.5),
    "entry_deg": (0.0, 40.0),
    "grasp_offset_mm": (0.0, 5.0),
    "lift_clearance": (0.02, 0.10),
    "overshoot": (0.0, 0.15),
    "release_drop": (0.001, 0.01),
    "rate_hz": (100.0, 1000.0),
    "jitter": (0.0, 0.3),
}
"""What ``random`` draws from (uniformly; grasp yaw from 0/90/180 deg, marks with probability 1/2)."""


def random_style(seed: int) -> Style:
    """A teacher with every parameter drawn from :data:`RANGES` by ``seed``."""
    rng = np.random.default_rng([seed, 0x5717])  # not the stream of the teacher's human timing
    u = {k: float(rng.uniform(*r)) for k, r in RANGES.items()}
    f_lo = float(rng.uniform(3.0, 6.0))
    pause_lo = u.pop("pause_lo")
    speed = u["peak_speed"]
    return Style(
        name="random", tempo=float(np.clip(0.35 / speed, 0.4, 3.0)), joint_pace=float(np.clip(0.4 * speed / 0.35, 0.3, 0.6)),
        skew=(float(rng.uniform(0.7, 1.0)), float(rng.uniform(1.0, 1.4))),
        tremor_deg=0.1 * u["tremor_mm"], tremor_hz=(f_lo, float(rng.uniform(f_lo + 1.0, 8.0))),
        pause_scale=float(rng.uniform(0.5, 2.0)), pause_limits=(pause_lo, 1.0),
        grasp_yaw_deg=float(rng.choice([0.0, 90.0, 180.0])), marks=bool(rng.random() < 0.5), **u,
    )


def style(name: str, seed: int = 0) -> Style:
    """The style called ``name`` (one of :data:`STYLES`, or ``random`` drawn with ``seed``)."""
    if name == "random":
        return random_style(seed)
    if name not in STYLES:
        raise KeyError(f"no teacher style {name!r} (styles: {', '.join([*STYLES, 'random'])})")
    return STYLES[name]


__all__ = ["Style", "STYLES", "RANGES", "SCRIPTED", "style", "random_style"]
