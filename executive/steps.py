"""The ten step nodes of the material handling loop, as py_trees behaviours.

A step node runs one rule ``pi = A --sigma--> B`` of the rule table (:data:`executive.rules.RULES`):

1. on its first tick it checks A against the observed world; if A does not hold it fails at
   once, sends nothing, and its feedback names the step and the unmet predicate;
2. it asks the skill library for the rule's parts in the world frame (DMP rollouts mapped into
   the current source/sink frames) and the planner for a checked joint plan; a planning failure
   (unreachable, collision, limits) fails the node before anything moves;
3. it sends the plan's trajectories and gripper actions one by one, RUNNING meanwhile; each is
   done only when the robot's status of that very command (the id the robot gave it) says so,
   and each has a watchdog from its planned duration (:mod:`executive.watchdog`);
4. when the robot reports the last one done, it checks B, again from observations.

A step that fails after it sent a command (the robot refused or failed it, its watchdog fired,
B does not hold) stops the robot, and so does halting a running step (a reactive parent, a
timeout, a cancel). An error while stopping is added to the step's record, never raised.
"""

from __future__ import annotations

from concurrent.futures import Future
from typing import Any, Callable, ClassVar

import numpy as np
import py_trees
from py_trees.common import Status

from handloop.executive import causes
from handloop.executive.blending import GRACE_S, Handover
from handloop.executive.context import Context, StepRecord
from handloop.executive.object_frames import frames_repair, step_frames
from handloop.executive.plan_worker import snapshot
from handloop.executive.registry import NodeArgs, NodeModel, Port
from handloop.executive.robot import NO_COMMAND, Action, JointTrajectory
from handloop.executive.rules import RULES, Roles, Rule, first_unmet
from handloop.executive.segment import CartesianPath, Frames, GripperAction, NoSegment, Part
from handloop.executive.watchdog import SentPart, time_limit


class StepNode(py_trees.behaviour.Behaviour):
    """One rule of the loop; a subclass names its :class:`~executive.rules.Rule` and nothing else.

    The subclass's name is the node's tag in task trees; it must be the rule's ``node``.
    """

    rule: ClassVar[Rule]
    plans_ahead: ClassVar[bool] = True
    """Whether the step may be planned from the previous step's predicted end (executive.plan_ahead)."""

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if not hasattr(cls, "rule"):  # a base of step nodes that shares behaviour (executive.recovery)
            return
        if cls.__name__ != cls.rule.node:
            raise TypeError(f"step node class {cls.__name__} runs rule {cls.rule.step}, whose node is {cls.rule.node}")

    @property
    def step(self) -> str:
        return self.rule.step

    def __init__(self, args: NodeArgs) -> None:
        super().__init__(name=args.name or self.step)
        self.ports = args.ports
        self.ctx: Context = args.context
        self._items: list[JointTrajectory | GripperAction] = []
        self._index = 0
        self._sent: SentPart | None = None  # the part in flight (the last one sent)
        self._failure: str | None = None
        self._cause = ""  # the failure's cause (executive.causes), set where it is known
        self._t_start = 0.0
        self._plan_ms = 0.0
        self._waiting = False
        self._chain: list[tuple[str, np.ndarray]] = []
        self._gripper_s = 0.0
        self._job: Future | None = None  # the planning job in the worker (executive.plan_worker)
        self._job_ahead = False  # whether it was prepared ahead (executive.plan_ahead)
        self._fresh: Any = None  # plans from the world observed now: a result, or a job in the worker
        # Blending (executive.blending): when this step's part of its last trajectory ends (s into
        # it; None: at its end), and the rest of the chain the trajectory carries on into.
        self._until: float | None = None
        self._rest: list[tuple[str, float, np.ndarray]] = []
        self._blend_note = ""  # why the chain was planned rule by rule instead, if it was

    # --- helpers -------------------------------------------------------------------------
    def _port(self, name: str) -> Any:
        p = self.ports.get(name)
        return p.get() if p is not None else None

    def _roles(self) -> Roles:
        return Roles(self._port("source"), self._port("sink"), self._port("object"))

    def _fail(self, why: str, cause: str = causes.OTHER) -> None:
        self._failure = f"{self.step}: {why}"
        self._cause = cause
        self.feedback_message = self._failure

    # --- py_trees life cycle -------------------------------------------------------------
    @property
    def waiting(self) -> bool:
        """The step is due but held before it begins (the run is paused between steps)."""
        return self._waiting

    def initialise(self) -> None:
        self._items, self._index, self._failure, self._sent, self._cause = [], 0, None, None, ""
        self._until, self._rest, self._blend_note = None, [], ""
        self._drop_job()
        self._t_start = self.ctx.clock.now()
        self._plan_ms = 0.0
        self._chain, self._gripper_s = [], 0.0
        # A pause takes effect between steps: a held step neither checks, plans nor sends
        # anything until the hold is lifted, so the world it then checks is the current one.
        self._waiting = self.ctx.held()
        if self._waiting:
            self.feedback_message = f"{self.step}: waiting (paused)"
            return
        self._begin()

    def _begin(self) -> None:
        """Check the start state, get the parts, plan them and send the first (the step begins)."""
        self._t_start = self.ctx.clock.now()
        rule = self.rule
        roles = self._roles()
        blending = self.ctx.blending
        handover = blending.claim(self) if blending is not None else None
        if handover is not None:  # the robot already runs on into this rule: failing here must stop it
            self._sent = handover.sent
        missing = [r for r in rule.needs if getattr(roles, r) in (None, "")]
        if missing:
            return self._fail(f"port {', '.join(missing)} not set")
        world = self.ctx.world
        if world.fault is not None:
            return self._fail(world.fault)
        try:
            unmet = first_unmet(rule.A, world, roles)
        except KeyError as e:
            return self._fail(str(e.args[0]))
        if unmet is not None:
            return self._fail(f"{unmet.statement} does not hold: {unmet.detail}", causes.of_unmet(unmet.statement))
        unknown = [c for c in (roles.source, roles.sink) if c and c not in world.containers]
        if unknown:
            return self._fail(f"no container {unknown[0]!r} in the world (have: {', '.join(world.containers)})")
        if handover is not None:
            return self._carry_on(handover)
        planner = self.ctx.planner

        def fresh() -> tuple[str, Any] | Future:
            """Parts from the observed world (here, on the tick's thread: a skill library need not be
            thread-safe), then the plan: at once without a worker, else a job in it."""
            w = self.ctx.world if self.ctx.worker is None else snapshot(self.ctx.world)
            job = self._planning_job(w.robot.q, w.robot.T_world_tcp,
                                     lambda parts: planner.plan_step(self.step, parts, w.robot.q, w, roles),
                                     lambda: planner.scene_of(w))
            return job() if self.ctx.worker is None else self.ctx.worker.submit(job)

        self._fresh = fresh
        ahead = self.ctx.ahead
        prepared = ahead.take(self, world.robot.q, planner.scene_of(world)) if ahead is not None else None
        job = prepared if prepared is not None else fresh()
        self._job_ahead = prepared is not None
        if not isinstance(job, Future):  # planned inside this tick (a clock that waits for it: the lock-step sim)
            self._planned(job)
            return
        # Off the tick: the worker plans; update() is RUNNING meanwhile.
        self._job = job
        self.feedback_message = f"{self.step}: planning" + (" (prepared ahead)" if self._job_ahead else "")

    def _planning_job(self, q: np.ndarray, tcp: np.ndarray, alone: Callable[[list[Part]], Any],
                      scene: Callable[[], Any]) -> Callable[[], tuple[str, Any]]:
        """This step's planning job from joints ``q`` and TCP pose ``tcp``: the parts are rolled out
        here (on the tick's thread), the job plans them (inline or in the worker, never raising).

        When the rules after this one blend into it (:mod:`executive.blending`), their parts are
        rolled out too, each from where the one before ends, and the job plans the chain as one
        motion in ``scene()``; if that cannot be planned it plans this step ``alone(parts)``.
        """
        q = np.asarray(q, float).copy()
        parts = self._parts(self._port("skill"), step_frames(self.ctx, self.step, self._roles()), tcp)
        legs = self._blend_legs(parts[1]) if parts[0] == "parts" else []
        planner = self.ctx.planner

        def job() -> tuple[str, Any]:
            if legs:
                chain = [(self.step, parts[1], self._roles())] + [(n.step, p, n._roles()) for n, p in legs]
                got = self._plan(("parts", chain), q, lambda ch: planner.plan_blend(ch, q, scene()))
                if got[0] == "plan":
                    return got
                self._blend_note = f"not blended ({got[1][0]})"
            return self._plan(parts, q, alone)
        return job

    def _blend_legs(self, parts: list[Part]) -> list[tuple["StepNode", list[Part]]]:
        """The steps this one blends into, each with its parts rolled out from where the previous
        rule's path ends; empty when none (no chain, the planner does not blend, a rollout failed)."""
        blending, planner = self.ctx.blending, self.ctx.planner
        if blending is None or not getattr(planner, "blends", False):
            return []
        legs: list[tuple[StepNode, list[Part]]] = []
        for node in blending.chain(self):
            paths = [p for p in (legs[-1][1] if legs else parts) if isinstance(p, CartesianPath)]
            if not paths:
                break
            got = node._parts(node._port("skill"), step_frames(self.ctx, node.step, node._roles()), paths[-1].T[-1])
            if got[0] == "fail":
                break
            legs.append((node, got[1]))
        return legs

    def _carry_on(self, handover: Handover) -> None:
        """Follow the blended command the step before handed over, to this rule's junction."""
        legs = handover.legs
        self._items, self._index = [handover.trajectory], 0
        self._until, self._rest = (legs[0][1] if len(legs) > 1 else None), legs[1:]
        self._chain = [("via", handover.q_from.copy()), ("via", legs[0][2].copy())]
        repaired = frames_repair(self.ctx, self.step)
        self.feedback_message = f"{self.step}: blended, carrying on with {handover.sent.name}" + (
            f"; repaired: {repaired}" if repaired else "")

    def _parts(self, skill: str, frames: Frames, tcp: np.ndarray) -> tuple[str, Any]:
        """The step's parts from TCP pose ``tcp``: ("parts", parts), else ("fail", why)."""
        try:
            return "parts", self.ctx.segments.parts(skill, self.step, frames, tcp)
        except NoSegment as e:
            return "fail", str(e)
        except Exception as e:  # a broken skill must fail the step, not the loop
            return "fail", f"no segment: internal error {type(e).__name__}: {e}"

    @staticmethod
    def _plan(parts: tuple[str, Any], q: np.ndarray, plan_parts) -> tuple[str, Any]:
        """``plan_parts(parts)``: ("plan", (StepPlan, q)), else ("fail", why). Never raises (it may run in the worker)."""
        if parts[0] == "fail":
            return parts
        try:
            plan = plan_parts(parts[1])
        except Exception as e:  # nothing may move after any planning failure, expected or not
            kind = type(e).__name__
            why = str(e) if kind == "PlanningError" else f"internal error {kind}: {e}"
            return "fail", (f"not planned: {why}", causes.of_planning(e))
        return "plan", (plan, np.asarray(q, float).copy())

    def _prepare_next(self, plan) -> None:
        """Have the step after this plan's last rule (this one, or the last of a blended chain)
        planned from the plan's end while it runs."""
        ahead, planner, worker = self.ctx.ahead, self.ctx.planner, self.ctx.worker
        legs = getattr(plan, "legs", None) or []
        last = self.ctx.blending.chain(self)[len(legs) - 2] if len(legs) > 1 else self
        nxt = ahead.successor(last) if ahead is not None and worker is not None else None
        if nxt is not None and not nxt.plans_ahead:
            return
        q, scene = getattr(plan, "q_end", None), getattr(plan, "scene", None)
        if nxt is None or q is None or scene is None:
            return
        roles = nxt._roles()
        job = nxt._planning_job(q, planner.fk(q), lambda ps: planner.plan_from(nxt.step, ps, q, scene, roles), lambda: scene)
        ahead.prepare(nxt, q, scene, worker.submit(job))  # rolled out here, planned in the worker

    def _planned(self, result: tuple[str, Any]) -> None:
        """Take a planning job's result: fail the step, or send the plan's first item."""
        kind, value = result
        if kind == "fail":
            return self._fail(*value) if isinstance(value, tuple) else self._fail(value)
        plan, q_start = value
        self._plan_ms = plan.plan_ms
        self._items = plan.items
        legs = getattr(plan, "legs", None) or []
        if legs:  # the last trajectory runs on into the next rules: this one ends at the first junction
            self._until, self._rest = legs[0][1], legs[1:]
            self._chain = joint_chain(q_start, plan.items[:-1]) + [("via", legs[0][2].copy())]
        else:
            self._chain = joint_chain(q_start, plan.items)
        repairs = [r for r in (frames_repair(self.ctx, self.step), *(getattr(plan, "repairs", None) or [])) if r]
        blended = f", blended into {', '.join(s for s, _, _ in legs[1:])}" if legs else ""
        ahead = " (prepared ahead)" if self._job_ahead else ""
        self.feedback_message = f"{self.step}: planned {len(self._items)} parts in {plan.plan_ms:.1f} ms{ahead}{blended}" + (
            f"; repaired: {'; '.join(repairs)}" if repairs else "") + (f"; {self._blend_note}" if self._blend_note else "")
        if self._items and self._send():
            self._prepare_next(plan)

    def _send(self) -> bool:
        """Send the current item; a robot that refuses it, or gives it no command id, fails the step."""
        item = self._items[self._index]
        robot = self.ctx.robot
        width = self.ctx.world.robot.gripper_width
        t_sent = self.ctx.clock.now()
        # Counted as sent before the robot answers: a refusal may have set something in motion.
        self._sent = SentPart(item.name or _describe(item), NO_COMMAND, t_sent, time_limit(item, width))
        try:
            if isinstance(item, JointTrajectory):
                command = robot.execute(item)
            elif item.kind == "grasp":
                command = robot.gripper_grasp(item.width, item.force)
            else:
                command = robot.gripper_move(item.width)
        except Exception as e:
            self._fail(f"{_describe(item)} refused by the robot: {e}")
            return False
        if isinstance(command, bool) or not isinstance(command, int) or command == NO_COMMAND:
            self._fail(f"{_describe(item)}: the robot returned no command id (got {command!r}), so its status cannot be told apart")
            return False
        self._sent = SentPart(self._sent.name, command, t_sent, self._sent.limit_s)
        return True


    def update(self) -> Status:
        if self._waiting:
            if self.ctx.held():
                return Status.RUNNING
            self._waiting = False
            self._begin()
        if self._failure:
            return Status.FAILURE
        if self.ctx.world.fault is not None:  # the robot or a sensor reports nonsense: fail (and stop) at once
            self._fail(self.ctx.world.fault)
            return Status.FAILURE
        if self._job is not None:  # planning in the worker: nothing sent yet
            if not self._job.done():
                return Status.RUNNING
            job, self._job = self._job, None
            result = job.result()
            if result[0] == "fail" and self._job_ahead:  # planned for a world that did not come: plan afresh
                again, self._job_ahead = self._fresh(), False
                if isinstance(again, Future):
                    self._job = again
                    return Status.RUNNING
                result = again
            self._planned(result)
            if self._failure:  # not planned, or the robot refused the first item
                return Status.FAILURE
        if self._index < len(self._items):
            status = self.ctx.robot.status()
            item, sent = self._items[self._index], self._sent
            assert sent is not None  # initialise sent the first item, each success sends the next
            state = sent.state(status)
            if state is Action.FAILED:
                lost = isinstance(item, GripperAction) and item.kind == "grasp"  # closed on nothing, or on the wrong width
                self._fail(f"{_describe(item)} failed: {status.message or 'robot reported failure'}",
                           causes.GRASP_LOST if lost else causes.OTHER)
                return Status.FAILURE
            if self._until is not None and self._index == len(self._items) - 1:
                return self._junction(state, sent)
            if state is not Action.SUCCEEDED:  # running, or a status still about another command
                if sent.overdue(self.ctx.clock.now()):
                    self._fail(sent.overdue_message())
                    return Status.FAILURE
                return Status.RUNNING
            if isinstance(item, GripperAction):
                self._gripper_s += self.ctx.clock.now() - sent.t_sent
            self._index += 1
            if self._index < len(self._items):
                return Status.RUNNING if self._send() else Status.FAILURE
        return self._end_state()

    def _end_state(self, where: str = "") -> Status:
        """SUCCESS if the end state B holds in the observed world, else the step fails."""
        try:
            unmet = first_unmet(self.rule.B, self.ctx.world, self._roles())
        except KeyError as e:
            self._fail(str(e.args[0]))
            return Status.FAILURE
        if unmet is not None:
            self._fail(f"end state {unmet.statement} does not hold{where}: {unmet.detail}", causes.of_unmet(unmet.statement))
            return Status.FAILURE
        self.feedback_message = f"{self.step}: done"
        return Status.SUCCESS

    def _junction(self, state: Action | None, sent: SentPart) -> Status:
        """A blended step: RUNNING until the trajectory passes its junction, then B (checked again
        for up to ``GRACE_S``), then the command is handed over to the next rule's step."""
        now = self.ctx.clock.now()
        late = now - sent.t_sent - (self._until or 0.0)
        if state is None or late < 0.0:  # not there yet (or the robot has not taken the command up yet)
            if sent.overdue(now):
                self._fail(sent.overdue_message())
                return Status.FAILURE
            return Status.RUNNING
        blending = self.ctx.blending
        try:
            pending = first_unmet(self.rule.B, self.ctx.world, self._roles()) is not None
        except KeyError:
            pending = False  # _end_state reports it
        if late < GRACE_S and pending:
            return Status.RUNNING  # the arm may lag the plan's clock a little
        status = self._end_state(" at the blend point")
        if status is Status.SUCCESS:
            nodes = blending.chain(self)
            blending.hand_over(Handover(nodes[0], sent, self._items[-1], self._chain[-1][1], self._rest))
        return status

    def _drop_job(self) -> None:
        """Forget a planning job still running (halted, restarted): its plan is never sent."""
        if self._job is not None:
            self._job.cancel()
            self._job = None

    def terminate(self, new_status: Status) -> None:
        self._drop_job()
        halted = new_status == Status.INVALID and self.status == Status.RUNNING
        if not (new_status in (Status.SUCCESS, Status.FAILURE) or halted):
            return
        stop_error = ""
        if halted or (new_status == Status.FAILURE and self._sent is not None):
            stop_error = self.ctx.stop_robot()
        if halted:
            self.feedback_message = f"{self.step}: halted, {stop_error or 'robot stopped'}"
        elif stop_error:
            self._fail(f"{(self._failure or self.feedback_message).removeprefix(self.step + ': ')}; {stop_error}",
                       self._cause or causes.OTHER)
        final = "HALTED" if halted else new_status.name
        reason = "" if final == "SUCCESS" else (self.feedback_message if halted else self._failure or self.feedback_message)
        cause = "" if final == "SUCCESS" else self._cause or causes.OTHER
        self.ctx.records.append(StepRecord(self.step, self.name, final, self._t_start, self.ctx.clock.now(),
                                           reason, self._plan_ms, cause, self._chain, self._gripper_s))


def step_nodes(root: py_trees.behaviour.Behaviour) -> list[StepNode]:
    """The step nodes of a tree in the order its first pass ticks them: the pass in which every
    node succeeds. There a fallback (any control that a SUCCESS ends, ``decisive``) ticks its first
    child only; its later children (a recovery, a skip) run only after a failure, from where the
    robot then is, so they are nobody's successor in planning ahead or blending."""
    if isinstance(root, StepNode):
        return [root]
    children = list(getattr(root, "children", []))
    if getattr(root, "decisive", None) == Status.SUCCESS:
        children = children[:1]
    return [n for child in children for n in step_nodes(child)]


def joint_chain(q_start: np.ndarray, items: list[JointTrajectory | GripperAction]) -> list[tuple[str, np.ndarray]]:
    """The joint points a plan passes: its start, then ("via", q) at each trajectory's end; the
    point where a gripper action happens becomes a ("rest", q)."""
    chain: list[tuple[str, np.ndarray]] = [("via", np.asarray(q_start, float).copy())]
    for item in items:
        if isinstance(item, GripperAction):
            chain[-1] = ("rest", chain[-1][1])
            continue
        src = item.source
        q = src.evaluate(np.array([item.duration]))[0][0] if src is not None else item.q[-1]
        chain.append(("via", np.asarray(q, float).copy()))
    return chain


def _describe(item: JointTrajectory | GripperAction) -> str:
    if isinstance(item, JointTrajectory):
        return f"trajectory {item.name or ''}".strip()
    return f"gripper {item.kind}"


class PreSink(StepNode):
    """Opens (unlocks) the sink: grips its lid's handle and swings the lid open."""

    rule = RULES["pre_sink"]


class PreSource(StepNode):
    """Opens (unlocks) the source: grips its lid's handle and swings the lid open."""

    rule = RULES["pre_source"]


class Approach(StepNode):
    """Brings the empty gripper into the source around the object."""

    rule = RULES["approach"]


class Pickup(StepNode):
    """Grasps the object and lifts it off the source."""

    rule = RULES["pickup"]


class Move(StepNode):
    """Carries the held object from the source to the sink."""

    rule = RULES["move"]


class Placedown(StepNode):
    """Sets the held object down inside the sink."""

    rule = RULES["placedown"]


class Leave(StepNode):
    """Releases the object and withdraws the empty gripper from the sink."""

    rule = RULES["leave"]


class PostSink(StepNode):
    """Closes the sink's lid again."""

    rule = RULES["post_sink"]


class PostSource(StepNode):
    """Closes the source's lid again."""

    rule = RULES["post_source"]


class SafeMove(StepNode):
    """Moves the empty gripper to the safe pose, clear of every container."""

    rule = RULES["safemove"]


STEP_CLASSES: dict[str, type[StepNode]] = {
    cls.rule.step: cls
    for cls in (PreSink, PreSource, Approach, Pickup, Move, Placedown, Leave, PostSink, PostSource, SafeMove)
}

ROLE_PORTS: tuple[str, ...] = ("source", "sink", "object", "skill")
"""The ports of every step node. Each defaults to the blackboard key of its own name
(``source="{source}"``), as a BT.CPP 4 port list may declare, so a tree names them only to read
another key or a constant."""

_PORT_DOC = {
    "source": "id of the source container (O)",
    "sink": "id of the sink container (I)",
    "object": "id of the object o_j that is moved",
    "skill": "id of the learned skill in the library",
}


def step_models() -> list[NodeModel]:
    """Node models of the ten steps, for the registry and Groot2.

    Every step takes both containers: it reaches only into the ones its rule needs (required
    ports), but the skill may place its segment relative to the other (a world-frame goal, or the
    unsegmented baseline, which spans source and sink).
    """
    return [step_model(cls) for cls in STEP_CLASSES.values()]


def role_ports(required: Callable[[str], bool] = lambda _: True) -> tuple[Port, ...]:
    """The ports ``source``, ``sink``, ``object`` and ``skill`` (:data:`ROLE_PORTS`), each read from
    the blackboard key of its name; ``required(name)`` says which a tree must give."""
    return tuple(Port(n, str, "input", required(n), f"{{{n}}}", _PORT_DOC[n]) for n in ROLE_PORTS)


def step_model(cls: type[StepNode]) -> NodeModel:
    """The node model of step node class ``cls``: the role ports, and its rule in the description."""
    rule = cls.rule
    ports = role_ports(lambda n: n in rule.needs or n == "skill")
    doc = f"{rule.step}: {rule.text()} ({rule.frame} frame). {cls.__doc__}"
    return NodeModel(cls.__name__, "Action", lambda a, c=cls: c(a), ports, doc)
