"""A running tree as a supervisor sees it: the current step, its status, steps done of steps in the tree,
and in a loop task its objects (:func:`loop_progress`).

Read from the step nodes' own statuses and the object loop's results after each tick (a few
dozen attribute reads, and in a loop task one small struct per object: the tick stays fast);
:meth:`Progress.read` says whether anything a supervisor sees has changed.
"""

from __future__ import annotations

from dataclasses import dataclass

from msgspec import UNSET
from py_trees.common import Status

from handloop.executive.object_loop import ObjectLoop
from handloop.executive.steps import StepNode
from handloop.executive.trees.render import unicode_tree
from handloop.service import messages as m


@dataclass(frozen=True)
class Snapshot:
    step: str  # the running step ("" between steps)
    step_status: str  # "running", or "waiting" while a pause holds it before it begins
    steps_done: int
    steps_total: int
    loop: m.LoopProgress | None = None  # a loop task: its objects as a supervisor sees them (:func:`loop_progress`)


class Progress:
    """Follows one built tree (``run_task``'s ``on_start`` hands it over), and the object loop
    ``loop`` of a loop task."""

    def __init__(self, loop: ObjectLoop | None = None) -> None:
        self.built = None
        self.loop = loop
        self._steps: list[StepNode] = []
        self._was: dict[int, Status] = {}  # a loop task's step nodes' statuses at the previous read
        self._succeeded = 0  # ... and the step runs that succeeded so far, over every cycle
        self.last = Snapshot("", "", 0, 0)

    def attach(self, built) -> None:
        self.built = built
        self._steps = [n for n in built.root.iterate() if isinstance(n, StepNode)]
        self.last = Snapshot("", "", 0, self._total())

    def _total(self) -> int:
        """Steps in the tree; 0 for a loop task, which repeats its steps for every object."""
        return 0 if self.loop is not None else len(self._steps)

    def _done(self) -> int:
        """Steps that succeeded: of the tree's step nodes; in a loop task, every step run that did."""
        if self.loop is None:
            return sum(n.status == Status.SUCCESS for n in self._steps)
        for n in self._steps:
            if n.status == Status.SUCCESS and self._was.get(id(n)) != Status.SUCCESS:
                self._succeeded += 1
            self._was[id(n)] = n.status
        return self._succeeded

    def read(self) -> bool:
        """Take a new snapshot; whether it differs from the previous one."""
        running = next((n for n in self._steps if n.status == Status.RUNNING), None)
        done = self._done()
        snap = Snapshot(running.step if running else "", ("waiting" if running.waiting else "running") if running else "",
                        done, self._total(), None if self.loop is None else loop_progress(self.loop))
        changed, self.last = snap != self.last, snap
        return changed

    @property
    def held(self) -> bool:
        """A step is due but held by a pause (the run is paused between steps)."""
        return self.last.step_status == "waiting"

    def tree_text(self) -> str:
        """The live tree with every node's status (for ``handloop task watch``)."""
        return unicode_tree(self.built, show_status=True)[:16384] if self.built is not None else ""


def loop_progress(loop: ObjectLoop) -> m.LoopProgress:
    """The object loop's state as a loop task's ``TaskState.loop``: the current object, the counts,
    every object's result so far (cut to the message's bounds), and why the loop ended."""
    results = list(loop.results.values())[:m.MAX_LOOP_OBJECTS]
    objects = [m.ObjectState(object=r.object, status=r.status, attempts=min(r.attempts, 1000), place=r.place,
                             reason=r.reason[:500], cause=r.cause[:32], lies=r.lies or "", failures=[f[:500] for f in r.failures[:4]],
                             cycle_s=None if r.t_chosen is None or r.t_done is None else round(max(r.t_done - r.t_chosen, 0.0), 3),
                             on=r.on or UNSET)
               for r in results]
    return m.LoopProgress(current=loop.current or "", moved=sum(o.status == "moved" for o in objects),
                          left=sum(o.status not in m.SETTLED for o in objects), objects=objects, ended=(loop.ended or "")[:2000])


def loop_waiting(objects: tuple[str, ...]) -> m.LoopProgress:
    """A loop task's progress before it runs: every object of its source waiting."""
    return m.LoopProgress(left=len(objects), objects=[m.ObjectState(object=o, status="waiting") for o in objects])
