"""The generalization study: random placements x teacher styles x methods, each run judged by physics.

For every task kind and teacher style the task is demonstrated once (configuration 1) and learned;
then each of ``n`` random placements (:mod:`sim.placements`) is first classed reachable or not by
the method-independent check, and every reachable one is reproduced with each method:

- ``segmented``: the 5+5 rules, each in its source, sink or world frame (the paper's approach);
- ``frameless``: the same rules with frames that follow the containers' positions but not their
  turns (:mod:`skills.frameless`);
- ``unsegmented``: the paper's baseline, one DMP pair over the whole task (:mod:`skills.unsegmented`).

Which style demonstrates at which placement: by default every style at every placement (styles x
placements x methods runs); with ``spread`` placement ``i`` is reproduced from style ``i mod k``
only (placements x methods runs), so that 200 placements cover five styles at the cost of one.
Either way each style teaches each task kind once.

How many placements: ``n`` drawn per task kind (:func:`run_study`), or, with ``reachable`` R, drawn
one after another (placement 0, 1, 2, ... of the seed) until R of them are classed reachable, at
most :data:`DRAWS_PER_REACHABLE` x R; a placement counts as reachable when the class accepts it for
every style that reproduces it (with ``spread`` its one style). A task that hits the bound has
fewer than R, and the summary says so.

A run is a pure function of its inputs (the sim runs in lock-step and the planner draws nothing at
random), and every placement has its own seed, so a study gives the same rows for a seed whatever
``jobs`` is, and on a Ray cluster (``ray``, :mod:`sim.parallel`): workers only change the order in
which rows arrive, and rows are sorted afterwards.
"""

from __future__ import annotations

import inspect
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Iterable

from handloop.sim.parallel import map_unordered

if TYPE_CHECKING:
    from handloop.sim.placements import Placement, Reach


METHODS: tuple[str, ...] = ("segmented", "frameless", "unsegmented")
DEFAULT_STYLES: tuple[str, ...] = ("scripted",)
DRAWS_PER_REACHABLE = 20  # with ``reachable`` R, at most this many times R placements are drawn per task kind


@dataclass
class Row:
    """One line of the study's CSV: one run (or one placement classed unreachable, not run)."""

    task: str
    style: str
    seed: int
    placement: int
    source_x: float
    source_y: float
    source_yaw: float
    sink_x: float
    sink_y: float
    sink_yaw: float
    method: str
    reachable: bool
    success: bool | None  # None: not run (unreachable)
    cause: str  # "" on success; else where and why it failed (see :func:`cause_of`)
    repair: str  # what a repair changed to make a rule plan ("" if nothing)
    duration_s: float  # simulated time of the run
    plan_ms: float  # planning time summed over the run's steps
    wall_s: float
    reason: str  # the first reason in full
    perception: str = "truth"  # where container poses came from: "truth" (physics) or "camera"
    failure: str = ""  # why it failed in the paper's words (executive.causes, set where the failure was known); "" on success

    @property
    def key(self) -> tuple:
        return (self.task, self.placement, self.style, METHODS.index(self.method) if self.method in METHODS else 9)


@dataclass(frozen=True)
class Job:
    """One run to do: a placement of a task, reproduced with one method of a style's skill."""

    task: str
    style: str
    seed: int
    placement: "Placement"
    method: str
    perception: str = "truth"
    speed: float = 1.0  # pace of the reproduction (executive.motion.pace: 1 as taught, inf as fast as the limits allow)


# --- teaching ---------------------------------------------------------------------------
def teach_style(task: str, style: str, seed: int) -> dict[str, dict]:
    """Demonstrate ``task`` in ``style``, learn it; the segmented skill and its baseline as dicts."""
    from handloop.sim.teacher import teach
    from handloop.skills.learn import learn_file

    kwargs = {}
    if style != "scripted":
        if "style" not in inspect.signature(teach).parameters:
            raise ValueError(f"teacher style {style!r} is not available (this teacher knows only 'scripted')")
        kwargs["style"] = style
    with tempfile.TemporaryDirectory() as tmp:
        demo = Path(tmp) / f"{task}.{style}.demo.json"
        teach(task, config=1, seed=seed, out=demo, **kwargs)
        learned = learn_file(demo)
    return {"segmented": learned.skill.to_dict(), "unsegmented": learned.baseline.to_dict()}


def _teach_job(args: tuple[str, str, int]) -> tuple[tuple[str, str], dict | str]:
    task, style, seed = args
    try:
        return (task, style), teach_style(task, style, seed)
    except Exception as e:  # a style that cannot teach a task is reported, the rest of the study runs
        return (task, style), f"{type(e).__name__}: {e}"


# --- one run ----------------------------------------------------------------------------
_SKILLS: dict[tuple[str, str], dict] = {}


def _init_worker(skills: dict[tuple[str, str], dict]) -> None:
    _SKILLS.clear()
    _SKILLS.update(skills)


def _provider(method: str, skill: dict):
    from handloop.skills.frameless import FramelessProvider
    from handloop.skills.reproduce import LibraryProvider
    from handloop.skills.rules import Skill
    from handloop.skills.unsegmented import UnsegmentedProvider

    cls = {"segmented": LibraryProvider, "frameless": FramelessProvider, "unsegmented": UnsegmentedProvider}[method]
    sk = Skill.from_dict(skill["unsegmented" if method == "unsegmented" else "segmented"])
    return cls(skills=[sk]), str(sk.key)


def run_job(job: Job) -> Row:
    """Reproduce one job in a fresh sim and judge it."""
    from handloop.executive.planning import WorldStepPlanner
    from handloop.sim.placements import scene_of
    from handloop.sim.session import reproduce

    skill = _SKILLS[(job.task, job.style)]
    provider, ref = _provider(job.method, skill)
    r = reproduce(job.task, scene_of(job.task, job.placement), provider, ref, config=job.placement.index,
                  perception=job.perception, planner=WorldStepPlanner(speed=job.speed),
                  timeout_s=time_limit(skill))
    repairs = [x["repair"] for x in (r.feasibility or {}).get("rules", []) if x.get("repair")]
    return _row(job, True, r.success, "" if r.success else cause_of(r), "; ".join(repairs),
                r.duration_s, r.plan_ms, r.wall_s, "" if r.success else (r.reasons[0] if r.reasons else ""), r.cause)


RUN_LIMIT_S = 120.0  # s on the robot's clock: a run's time limit at least
TAUGHT_TIMES = 2.0  # ... and at least this many times as long as the demonstrated rules took


def time_limit(skill: dict) -> float:
    """A run's time limit (robot clock): a careful teacher's box_to_box takes 110 s as taught, so
    a fixed 120 s stopped its runs that had a slower repaired join as "timed out" in post_source."""
    from handloop.skills.rules import Skill

    segmented = skill.get("segmented")
    taught = sum(r.duration for r in Skill.from_dict(segmented).rules) if segmented else 0.0
    return max(RUN_LIMIT_S, TAUGHT_TIMES * taught)


def _row(job: Job, reach: bool, success: bool | None, cause: str, repair: str, duration: float, plan_ms: float,
         wall: float, reason: str, failure: str = "") -> Row:
    p = job.placement
    return Row(job.task, job.style, job.seed, p.index, *p.source, *p.sink, job.method, reach, success, cause, repair,
               duration, plan_ms, wall, reason, job.perception, failure)


def cause_of(report) -> str:
    """Where and why a run failed, short enough to count: ``refused:<rule>:<kind>``, ``<step>:<kind>``, ``judge:<what>``."""
    reason = report.reasons[0] if report.reasons else ""
    if report.tree_status == "NOT_STARTED":
        rule = reason.split("rule ", 1)[-1].split(" ", 1)[0]
        return f"refused:{rule}:{_kind(reason)}"
    failed = [s for s in report.steps if s["status"] in ("FAILURE", "HALTED")]
    if failed:
        s = failed[-1]
        why = s["reason"]
        kind = _kind(why) if "not planned" in why else "end state" if "end state" in why else "robot" if "failed" in why else "other"
        return f"{s['name']}:{kind}"
    if "timed out" in reason:
        return "timeout"
    return "judge:" + _judged(report.reasons)


def _kind(reason: str) -> str:
    for kind in ("unreachable", "collision", "limits"):
        if kind in reason:
            return kind
    return "limits" if ("jump" in reason or "exceeds the bound" in reason) else "other"


def _judged(reasons: list[str]) -> str:
    text = " ".join(reasons)
    for word, kind in (("contact", "collision"), ("touch", "collision"), ("not inside", "not in sink"),
                       ("lid", "lid open"), ("gripper not empty", "still held")):
        if word in text:
            return kind
    return "other"


# --- the study ------------------------------------------------------------------------
def drawn(tasks: Iterable[str], n: int, seed: int) -> dict[str, list["Placement"]]:
    """The ``n`` random placements of each task kind a study with ``seed`` runs."""
    from handloop.sim.placements import draw

    return {task: [draw(task, seed, i) for i in range(n)] for task in tasks}


def assign(placements: dict[str, list["Placement"]], styles: list[str], spread: bool = False
           ) -> list[tuple[str, str, "Placement"]]:
    """(task, style, placement) triples to reproduce: every style at every placement, or with
    ``spread`` the ``i``-th placement of a task from style ``i mod len(styles)`` only."""
    return [(t, s, p) for t in placements for i, p in enumerate(placements[t])
            for s in ([styles[i % len(styles)]] if spread else styles)]


def run_study(tasks: list[str], n: int | None, seed: int, styles: list[str], methods: list[str] = list(METHODS),
              jobs: int = 1, progress: bool = True, *, spread: bool = False, ray: str | None = None,
              reachable: int | None = None, speed: float = 1.0) -> tuple[list[Row], dict[tuple[str, str], str]]:
    """All rows of the study (sorted), and the (task, style) pairs that could not be taught, with why.

    ``n`` placements drawn per task kind, or with ``reachable`` R (``n`` then None) drawn until R
    are classed reachable (see the module). ``speed``: the reproduction's pace (``--speed``).
    """
    if reachable is None:
        return run_placements(drawn(tasks, int(n), seed), seed, styles, methods, jobs, progress, spread=spread, ray=ray,
                              speed=speed)
    if n is not None:
        raise ValueError("give either n (placements drawn) or reachable (placements classed reachable), not both")
    skills, untaught = teach_all([(t, s) for t in tasks for s in styles], seed, jobs, progress, ray)
    classed: list[tuple[Job, "Reach"]] = []
    for task in tasks:
        classed += draw_reachable(task, reachable, seed, styles, skills, methods, spread=spread, progress=progress,
                                  speed=speed)
    return run_classed(classed, skills, jobs, progress, ray), untaught


def run_placements(placements: dict[str, list["Placement"]], seed: int, styles: list[str],
                   methods: list[str] = list(METHODS), jobs: int = 1, progress: bool = True,
                   perception: str = "truth", *, spread: bool = False, ray: str | None = None, speed: float = 1.0
                   ) -> tuple[list[Row], dict[tuple[str, str], str]]:
    """Teach each task kind of ``placements`` in configuration 1, reproduce it at each of its placements.

    The study draws its placements at random; the paper's series (:mod:`sim.series`) give theirs.
    ``spread`` and ``ray``: see the module. Rows are sorted; the (task, style) pairs that could
    not be taught are returned with why (their placements have no rows).
    """
    triples = assign(placements, styles, spread)
    lessons = sorted({(t, s) for t, s, _ in triples}, key=lambda k: (list(placements).index(k[0]), styles.index(k[1])))
    skills, untaught = teach_all(lessons, seed, jobs, progress, ray)
    check = _reach_check()
    classed = [(Job(t, s, seed, p, m, perception, speed), reach)
               for t, s, p in triples if (t, s) in skills
               for reach in [check(t, p, skills[(t, s)])] for m in methods]
    return run_classed(classed, skills, jobs, progress, ray), untaught


def teach_all(lessons: list[tuple[str, str]], seed: int, jobs: int, progress: bool, ray: str | None
              ) -> tuple[dict[tuple[str, str], dict], dict[tuple[str, str], str]]:
    """Each (task, style) demonstrated and learned: the skills, and the pairs that could not be taught with why."""
    bar = Progress(len(lessons), "teach", enabled=progress)
    taught = dict(map_unordered(_teach_job, [(t, s, seed) for t, s in lessons], jobs, tick=bar.step, ray=ray))
    bar.close()
    return ({k: v for k, v in taught.items() if isinstance(v, dict)}, {k: v for k, v in taught.items() if isinstance(v, str)})


def _reach_check():
    """The method-independent reachability class (:func:`sim.placements.reachable`) of a placement for a skill (as a dict)."""
    from handloop.executive.motion.planner import TrajectoryPlanner
    from handloop.executive.planning import CLEARANCE
    from handloop.sim.placements import reachable
    from handloop.skills.rules import Skill

    planner = TrajectoryPlanner(clearance=CLEARANCE)
    return lambda task, p, skill: reachable(task, p, Skill.from_dict(skill["segmented"]), planner)


def draw_reachable(task: str, want: int, seed: int, styles: list[str], skills: dict[tuple[str, str], dict],
                   methods: list[str], *, spread: bool = False, progress: bool = True, speed: float = 1.0
                   ) -> list[tuple[Job, "Reach"]]:
    """Placements 0, 1, 2, ... of ``task`` with their class, until ``want`` are reachable for every style that
    reproduces them, or :data:`DRAWS_PER_REACHABLE` x ``want`` are drawn. Placements whose styles were all
    not taught are skipped (they have no rows)."""
    from handloop.sim.placements import draw

    check = _reach_check()
    bar = Progress(want, f"reach {task}", enabled=progress)
    out: list[tuple[Job, "Reach"]] = []
    found = 0
    for i in range(DRAWS_PER_REACHABLE * want):
        p = draw(task, seed, i)
        mine = [s for s in ([styles[i % len(styles)]] if spread else styles) if (task, s) in skills]
        if not mine:
            continue
        verdicts = {s: check(task, p, skills[(task, s)]) for s in mine}
        out += [(Job(task, s, seed, p, m, speed=speed), verdicts[s]) for s in mine for m in methods]
        if all(v.ok for v in verdicts.values()):
            found += 1
            bar.step()
            if found == want:
                break
    bar.close()
    return out


def run_classed(classed: list[tuple[Job, "Reach"]], skills: dict[tuple[str, str], dict], jobs: int, progress: bool,
                ray: str | None) -> list[Row]:
    """Every job classed reachable reproduced (in ``jobs`` workers or on Ray), every other one a row saying
    why not; sorted."""
    rows = [_row(j, False, None, "unreachable", "", 0.0, 0.0, 0.0, reach.why, "unreachable") for j, reach in classed
            if not reach.ok]
    todo = [j for j, reach in classed if reach.ok]
    bar = Progress(len(todo), "runs", enabled=progress)
    rows += list(map_unordered(run_job, todo, jobs, initializer=_init_worker, initargs=(skills,), tick=bar.step, ray=ray))
    bar.close()
    return sorted(rows, key=lambda r: r.key)


class Progress:
    """A one-line progress bar on stderr: count, percent, elapsed and estimated remaining time."""

    def __init__(self, total: int, label: str, enabled: bool = True, width: int = 30) -> None:
        self.total, self.label, self.enabled, self.width = max(total, 1), label, enabled, width
        self.done = 0
        self.t0 = time.perf_counter()
        self._draw()

    def step(self) -> None:
        self.done += 1
        self._draw()

    def _draw(self) -> None:
        if not self.enabled:
            return
        f = self.done / self.total
        elapsed = time.perf_counter() - self.t0
        eta = elapsed / f - elapsed if f > 0 else 0.0
        bar = "#" * int(f * self.width)
        sys.stderr.write(f"\r{self.label:>5} [{bar:<{self.width}}] {self.done}/{self.total} {100 * f:3.0f} %"
                         f"  {elapsed:5.0f} s, about {eta:4.0f} s left ")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


FIELDS = tuple(Row.__dataclass_fields__)
