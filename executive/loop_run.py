"""What a run of a loop tree needs beyond a single transfer's: the object loop and its segments.

A loop tree (``trees/empty_crate.xml``, ``empty_box.xml``, ``empty_shelf.xml``) runs through
:func:`handloop.executive.task.run_task` like any tree; its loop nodes read and write one
:class:`~handloop.executive.object_loop.ObjectLoop` (the run's ``services["objects"]``), and its
steps take their parts from :class:`~handloop.executive.object_loop.LoopSegments` around the
learned skill's provider. :class:`LoopRun` makes that pair once, for every caller: the sim's
loop (:func:`handloop.sim.object_session.empty_source`) and the task service's loop tasks
(:mod:`handloop.service.runner`), so both run the loop the same way.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from handloop.executive.object_frames import OBJECTS, TaughtObject
from handloop.executive.object_loop import LoopSegments, ObjectLoop
from handloop.executive.segment import SegmentProvider


@dataclass
class LoopRun:
    """One run of a loop tree: its object loop and the segment provider its steps use."""

    loop: ObjectLoop
    segments: LoopSegments

    @classmethod
    def of(cls, taught: TaughtObject, segments: SegmentProvider, objects: Iterable[str] = ()) -> LoopRun:
        """A loop that repeats the transfer ``taught`` came from, with ``segments`` (the learned
        skill's provider); ``objects``: those to report from the start (each ``waiting``)."""
        loop = ObjectLoop(taught)
        for obj in objects:
            loop.result(obj)
        return cls(loop, LoopSegments(segments, loop))

    @property
    def services(self) -> dict:
        """The run's services the loop nodes need (merge with the run's others, e.g. perception)."""
        return {OBJECTS: self.loop}

    def stacked(self) -> dict[str, str]:
        """Each object the loop moved onto another, and the one under it (what a judge of the run needs)."""
        return {r.object: r.on for r in self.loop.results.values() if r.on and r.status == "moved"}

    @staticmethod
    def inputs(source: str, sink: str, skill: str, stack: str = "never") -> dict[str, str]:
        """The loop tree's blackboard inputs (its ``stack`` port only when stacking is asked for)."""
        return {"source": source, "sink": sink, "skill": skill, **({"stack": stack} if stack != "never" else {})}
