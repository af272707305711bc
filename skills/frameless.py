"""The segmented skill without source and sink frames: a study's ablation of the paper's 3.2.3.

:class:`FramelessProvider` reproduces the same rules as :class:`~skills.reproduce.LibraryProvider`
but with source and sink frames that follow only where the containers moved, not how they turned:
each frame keeps the orientation it had when the skill was taught. Π_pick and Π_place are shifted
to the new positions (what the paper says is possible without relative frames) and a turned
container is approached as if it stood as taught. Comparing it with the segmented skill measures
what the relative coordinate systems add.
"""

from __future__ import annotations

import numpy as np

from handloop.executive.segment import Frames, Part

from .reproduce import LibraryProvider


class FramelessProvider(LibraryProvider):
    """The segmented rules, with frames turned back to their taught orientations."""

    def parts(self, skill: str, step: str, frames: Frames, tcp_now: np.ndarray) -> list[Part]:
        sk = self.skill(skill)
        shifted = Frames(_shifted(sk.T_world_source, frames.T_world_source), _shifted(sk.T_world_sink, frames.T_world_sink))
        return super().parts(skill, step, shifted, tcp_now)


def _shifted(T_taught: np.ndarray, T_now: np.ndarray) -> np.ndarray:
    """The taught frame moved to where the frame is now, without its turn."""
    T = np.array(T_taught, float)
    T[:3, 3] = np.asarray(T_now, float)[:3, 3]
    return T
