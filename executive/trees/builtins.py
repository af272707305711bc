"""The BehaviorTree.CPP v4 control and decorator nodes, as py_trees behaviours.

py_trees' own composites differ from BT.CPP in ways a tree author would notice (py_trees'
``Sequence(memory=True)`` is BT.CPP's ``Sequence``, but nothing matches ``SequenceWithMemory``,
``Parallel`` has policies instead of thresholds, ``Retry`` does not retry within the tick,
``Timeout`` reads the wall clock). So each node here re-implements the tick of the BT.CPP 4.10
source, line by line in behaviour, on top of py_trees' ``Composite``/``Decorator`` (which give
the tree structure, display, and the ``stop()``/``terminate()`` protocol).

Halting follows BT.CPP's ``haltChild``: a child that is RUNNING is stopped with
``stop(Status.INVALID)``, which runs its ``terminate(INVALID)`` (where step nodes stop the robot).
Children that already finished keep their SUCCESS/FAILURE status for introspection; py_trees
re-initialises any node that is ticked while not RUNNING, which is what BT.CPP's reset to IDLE
achieves. BT.CPP's SKIPPED status (from script preconditions) does not exist here.

The semantics, per node, are written down in ``docs/trees.md``.
"""

from __future__ import annotations

import time
from typing import Any, Callable, Generator

import py_trees
from py_trees.behaviour import Behaviour
from py_trees.common import Status

from handloop.executive.registry import NodeArgs, NodeModel, Port, PortValue
from handloop.executive.trees.ports import LiteralPort

Ticking = Generator[Behaviour, None, Status]


def halt(node: Behaviour) -> None:
    """Interrupt ``node`` if it is RUNNING, so that its (and its children's) terminate() runs."""
    if node.status == Status.RUNNING:
        node.stop(Status.INVALID)


def read_int(node: Behaviour, port: PortValue, name: str) -> int | None:
    """An integer port at tick time; None (and the node's feedback says why) when its key is not set."""
    value = port.get()
    if value is None:
        where = getattr(port, "written_as", None)
        node.feedback_message = f"{type(node).__name__}: port {name!r} is not set" + (
            f" ({where} is not on the blackboard)" if where else "")
        return None
    return int(value)


def tick_child(child: Behaviour) -> Ticking:
    """Tick one child (yielding every node it ticks, py_trees style) and return its new status."""
    yield from child.tick()
    return child.status


class _Stepped:
    """The tick frame shared by controls and decorators: ``step()`` decides, tick() bookkeeps."""

    status: Status

    def step(self) -> Ticking:  # pragma: no cover - abstract
        raise NotImplementedError

    def reset(self) -> None:
        """Forget per-run state; called when the node is halted."""

    def tick(self) -> Generator[Behaviour, None, None]:
        if self.status != Status.RUNNING:
            self.initialise()  # type: ignore[attr-defined]
        status = yield from self.step()
        if status != Status.RUNNING:
            self.stop(status)  # type: ignore[attr-defined]
        self.status = status
        yield self  # type: ignore[misc]


class Control(_Stepped, py_trees.composites.Composite):
    """Base of the BT.CPP control nodes (one or more children)."""

    def __init__(self, name: str, children: list[Behaviour]):
        super().__init__(name=name, children=list(children))

    def halt_children(self, start: int = 0) -> None:
        for child in self.children[start:]:
            halt(child)

    def tick_child(self, child: Behaviour) -> Ticking:
        self.current_child = child
        return (yield from tick_child(child))

    def stop(self, new_status: Status = Status.INVALID) -> None:
        if new_status == Status.INVALID:
            self.halt_children()
            self.reset()
            self.current_child = None
        self.terminate(new_status)
        self.status = new_status
        self.iterator = self.tick()


class _InOrder(Control):
    """Sequence and Fallback: children in order, resuming at the RUNNING one.

    ``decisive`` is the child result that ends the run early: FAILURE for a sequence, SUCCESS
    for a fallback. When every child gave the other result, the node returns that one.
    """

    decisive: Status = Status.FAILURE

    def __init__(self, name: str, children: list[Behaviour]):
        super().__init__(name, children)
        self.index = 0

    def reset(self) -> None:
        self.index = 0

    def decided(self) -> None:
        """A child gave the decisive result: BT.CPP resets the position and all children."""
        self.halt_children()
        self.index = 0

    def step(self) -> Ticking:
        while self.index < len(self.children):
            status = yield from self.tick_child(self.children[self.index])
            if status == Status.RUNNING:
                return Status.RUNNING
            if status == self.decisive:
                self.decided()
                return status
            self.index += 1
        self.halt_children()
        self.index = 0
        return Status.SUCCESS if self.decisive == Status.FAILURE else Status.FAILURE


class Sequence(_InOrder):
    """BT.CPP ``Sequence``: resumes at the RUNNING child; any FAILURE restarts from the first."""

    decisive = Status.FAILURE


class SequenceWithMemory(Sequence):
    """BT.CPP ``SequenceWithMemory``: like Sequence, but a FAILURE does not restart it.

    The next tick after a failure ticks the failed child again; children that succeeded are not
    ticked again. As in BT.CPP, halting it does not reset the position either.
    """

    def reset(self) -> None:
        pass

    def decided(self) -> None:
        self.halt_children(self.index)


class Fallback(_InOrder):
    """BT.CPP ``Fallback``: tries children in order until one succeeds; resumes at the RUNNING one."""

    decisive = Status.SUCCESS


class _Reactive(Control):
    """ReactiveSequence and ReactiveFallback: every tick starts again at the first child.

    When a child is RUNNING all other children are halted (so an earlier condition that changes
    its mind interrupts a later running action); ``decisive`` as in :class:`_InOrder`.
    """

    decisive: Status = Status.FAILURE

    def step(self) -> Ticking:
        for i, child in enumerate(self.children):
            status = yield from self.tick_child(child)
            if status == Status.RUNNING:
                for j, other in enumerate(self.children):
                    if j != i:
                        halt(other)
                return Status.RUNNING
            if status == self.decisive:
                self.halt_children()
                return status
        self.halt_children()
        return Status.SUCCESS if self.decisive == Status.FAILURE else Status.FAILURE


class ReactiveSequence(_Reactive):
    """BT.CPP ``ReactiveSequence``: re-ticks from the first child every tick; a FAILURE fails it."""

    decisive = Status.FAILURE


class ReactiveFallback(_Reactive):
    """BT.CPP ``ReactiveFallback``: re-ticks from the first child every tick; a SUCCESS ends it."""

    decisive = Status.SUCCESS


def threshold(value: int, n_children: int) -> int:
    """A Parallel threshold; negative values count from the end like Python (-1: all children)."""
    return max(n_children + value + 1, 0) if value < 0 else value


class Parallel(Control):
    """BT.CPP ``Parallel``: ticks all unfinished children every tick, counts results.

    SUCCESS once ``success_count`` children succeeded; FAILURE once ``failure_count`` failed or
    success became impossible. Then the still running children are halted. The counts are read
    from the ports at every tick (they may be blackboard references).
    """

    def __init__(self, name: str, children: list[Behaviour], success_count: PortValue, failure_count: PortValue):
        super().__init__(name, children)
        self._success_port = success_count
        self._failure_port = failure_count
        self.completed: set[int] = set()
        self.successes = 0
        self.failures = 0

    def reset(self) -> None:
        self.completed.clear()
        self.successes = 0
        self.failures = 0

    def step(self) -> Ticking:
        n = len(self.children)
        success_count = read_int(self, self._success_port, "success_count")
        failure_count = read_int(self, self._failure_port, "failure_count")
        if success_count is None or failure_count is None:
            return Status.FAILURE
        need_success = threshold(success_count, n)
        need_failure = threshold(failure_count, n)
        if need_success > n or need_failure > n:
            self.feedback_message = (
                f"{n} children cannot reach success_count={need_success} / failure_count={need_failure}"
            )
            self.reset()
            self.halt_children()
            return Status.FAILURE
        for i, child in enumerate(self.children):
            if i not in self.completed:
                status = yield from self.tick_child(child)
                if status == Status.SUCCESS:
                    self.completed.add(i)
                    self.successes += 1
                elif status == Status.FAILURE:
                    self.completed.add(i)
                    self.failures += 1
            if self.successes >= need_success:
                self.reset()
                self.halt_children()
                return Status.SUCCESS
            if n - self.failures < need_success or self.failures == need_failure:
                self.reset()
                self.halt_children()
                return Status.FAILURE
        return Status.RUNNING


class Decorator(_Stepped, py_trees.decorators.Decorator):
    """Base of the BT.CPP decorators (exactly one child)."""

    def __init__(self, name: str, child: Behaviour):
        super().__init__(name=name, child=child)

    def tick_child(self) -> Ticking:
        return (yield from tick_child(self.decorated))

    def update(self) -> Status:
        """Unused: decorators decide in step() (py_trees requires the method)."""
        return self.status

    def stop(self, new_status: Status = Status.INVALID) -> None:
        if new_status == Status.INVALID:
            halt(self.decorated)
            self.reset()
        self.terminate(new_status)
        self.status = new_status
        self.iterator = self.tick()


class Inverter(Decorator):
    """BT.CPP ``Inverter``: SUCCESS and FAILURE swapped, RUNNING passed through."""

    def step(self) -> Ticking:
        status = yield from self.tick_child()
        if status == Status.SUCCESS:
            return Status.FAILURE
        if status == Status.FAILURE:
            return Status.SUCCESS
        return status


class ForceSuccess(Decorator):
    """BT.CPP ``ForceSuccess``: SUCCESS whenever the child finishes; RUNNING passed through."""

    def step(self) -> Ticking:
        status = yield from self.tick_child()
        return Status.RUNNING if status == Status.RUNNING else Status.SUCCESS


class ForceFailure(Decorator):
    """BT.CPP ``ForceFailure``: FAILURE whenever the child finishes; RUNNING passed through."""

    def step(self) -> Ticking:
        status = yield from self.tick_child()
        return Status.RUNNING if status == Status.RUNNING else Status.FAILURE


class _Loop(Decorator):
    """RetryUntilSuccessful and Repeat: the child is ticked again, in the same tick, while it
    keeps giving the ``again`` result, up to the count read from ``port`` (-1: forever).

    The other result ends the loop at once; using up the count ends it with ``again``.
    """

    again: Status = Status.FAILURE
    port: str = ""

    def __init__(self, name: str, child: Behaviour, count: PortValue):
        super().__init__(name, child)
        self._count_port = count
        self.count = 0

    def reset(self) -> None:
        self.count = 0

    def repeated(self, limit: int) -> None:
        """Hook after each ``again`` result (for feedback)."""

    def step(self) -> Ticking:
        limit = read_int(self, self._count_port, self.port)
        while limit is not None and (self.count < limit or limit == -1):
            status = yield from self.tick_child()
            if status == Status.RUNNING:
                return Status.RUNNING
            if status != self.again:
                self.count = 0
                return status
            self.count += 1
            self.repeated(limit)
            limit = read_int(self, self._count_port, self.port)  # BT.CPP re-reads it too
        self.count = 0
        return self.again if limit is not None else Status.FAILURE


class RetryUntilSuccessful(_Loop):
    """BT.CPP ``RetryUntilSuccessful``: a failed child is ticked again, in the same tick.

    Up to ``num_attempts`` attempts in total (-1: forever); SUCCESS at the first success,
    FAILURE when the attempts are used up.
    """

    again = Status.FAILURE
    port = "num_attempts"

    def repeated(self, limit: int) -> None:
        self.feedback_message = f"attempt {self.count} of {limit} failed"


class Repeat(_Loop):
    """BT.CPP ``Repeat``: the child must succeed ``num_cycles`` times (-1: forever); a FAILURE ends it."""

    again = Status.SUCCESS
    port = "num_cycles"


Clock = Callable[[], float]


def clock_of(context: Any) -> Clock:
    """The clock a time-based node uses: ``context.clock.now`` (seconds) if present, else monotonic.

    The executive runs on sim time, so timeouts must count sim seconds, not wall seconds.
    """
    clock = getattr(context, "clock", None)
    now = getattr(clock, "now", None)
    return now if callable(now) else time.monotonic


class Timeout(Decorator):
    """BT.CPP ``Timeout``: FAILURE (child halted) once the child has run ``msec`` milliseconds.

    The deadline starts at the first tick; ``msec=0`` means no deadline. Time is read from an
    injected clock at every tick, so the timeout fires at the first tick at or after the deadline.
    """

    def __init__(self, name: str, child: Behaviour, msec: PortValue, clock: Clock = time.monotonic):
        super().__init__(name, child)
        self._msec_port = msec
        self._clock = clock
        self.deadline: float | None = None
        self.started = False
        self.msec = 0

    def reset(self) -> None:
        self.started = False
        self.deadline = None

    def step(self) -> Ticking:
        now = self._clock()
        if not self.started:
            msec = read_int(self, self._msec_port, "msec")
            if msec is None:
                return Status.FAILURE
            self.msec = msec
            self.started = True
            self.deadline = now + msec / 1000.0 if msec > 0 else None
        if self.deadline is not None and now >= self.deadline and self.decorated.status == Status.RUNNING:
            halt(self.decorated)
            self.feedback_message = f"timed out after {self.msec} ms"
            self.reset()
            return Status.FAILURE
        status = yield from self.tick_child()
        if status != Status.RUNNING:
            self.reset()
        return status


class SubTreeNode(Decorator):
    """The instance of a ``<SubTree ID=...>``: a pass-through parent of that tree's root node."""

    def __init__(self, name: str, child: Behaviour, subtree_id: str):
        super().__init__(name, child)
        self.subtree_id = subtree_id

    def step(self) -> Ticking:
        return (yield from self.tick_child())


# --- node models -------------------------------------------------------------------------------


def _literal_at_least(port: PortValue, name: str, minimum: int, node: str) -> None:
    """Reject a literal below ``minimum`` at load time (references are checked when ticked)."""
    if isinstance(port, LiteralPort) and int(port.value) < minimum:
        raise ValueError(f"{node}: {name}={port.value} is invalid (must be >= {minimum})")


def _control(cls: type[Control], description: str) -> NodeModel:
    return NodeModel(
        cls.__name__, "Control", lambda a: cls(a.name, a.children),
        description=description, min_children=1, max_children=None,
    )


def _decorator(cls: type[Decorator], description: str) -> NodeModel:
    return NodeModel(
        cls.__name__, "Decorator", lambda a: cls(a.name, a.children[0]),
        description=description, min_children=1, max_children=1,
    )


def _parallel(a: NodeArgs) -> Parallel:
    s, f = a.ports["success_count"], a.ports["failure_count"]
    n = len(a.children)
    for port, label in ((s, "success_count"), (f, "failure_count")):
        if isinstance(port, LiteralPort) and threshold(int(port.value), n) > n:
            raise ValueError(f"Parallel: {label}={port.value} needs more than its {n} children")
    return Parallel(a.name, a.children, s, f)


def _retry(a: NodeArgs) -> RetryUntilSuccessful:
    _literal_at_least(a.ports["num_attempts"], "num_attempts", -1, "RetryUntilSuccessful")
    return RetryUntilSuccessful(a.name, a.children[0], a.ports["num_attempts"])


def _repeat(a: NodeArgs) -> Repeat:
    _literal_at_least(a.ports["num_cycles"], "num_cycles", -1, "Repeat")
    return Repeat(a.name, a.children[0], a.ports["num_cycles"])


def _timeout(a: NodeArgs) -> Timeout:
    _literal_at_least(a.ports["msec"], "msec", 0, "Timeout")
    return Timeout(a.name, a.children[0], a.ports["msec"], clock=clock_of(a.context))


def builtin_models() -> list[NodeModel]:
    """The BT.CPP built-in controls and decorators handloop supports, for a Registry."""
    return [
        _control(Sequence, "Ticks children in order; resumes at the running child; restarts on failure."),
        _control(SequenceWithMemory, "Like Sequence, but a failure does not restart it from the first child."),
        _control(ReactiveSequence, "Ticks all children from the first at every tick; halts the others when one runs."),
        _control(Fallback, "Tries children in order until one succeeds."),
        _control(ReactiveFallback, "Fallback that starts from the first child at every tick."),
        NodeModel(
            "Parallel", "Control", _parallel,
            ports=(
                Port("success_count", int, required=False, default=-1,
                     description="children that must succeed (-1: all)"),
                Port("failure_count", int, required=False, default=1,
                     description="children that must fail to fail the node"),
            ),
            description="Ticks all children; finishes when the success or failure threshold is reached.",
            min_children=1, max_children=None,
        ),
        _decorator(Inverter, "Swaps SUCCESS and FAILURE of the child."),
        _decorator(ForceSuccess, "SUCCESS whenever the child finishes."),
        _decorator(ForceFailure, "FAILURE whenever the child finishes."),
        NodeModel(
            "RetryUntilSuccessful", "Decorator", _retry,
            ports=(Port("num_attempts", int, description="attempts in total (-1: forever)"),),
            description="Ticks a failing child again, up to num_attempts times.",
            min_children=1, max_children=1,
        ),
        NodeModel(
            "Repeat", "Decorator", _repeat,
            ports=(Port("num_cycles", int, description="successes needed (-1: forever)"),),
            description="Ticks the child until it succeeded num_cycles times; fails at its first failure.",
            min_children=1, max_children=1,
        ),
        NodeModel(
            "Timeout", "Decorator", _timeout,
            ports=(Port("msec", int, description="milliseconds the child may run (0: no limit)"),),
            description="Halts the child and fails once it has been running msec milliseconds.",
            min_children=1, max_children=1,
        ),
    ]
