"""The loop study: random placements x teacher styles x block layouts for the many-objects loops.

The loop tasks (``empty_crate``, ``empty_box``, ``empty_shelf``; :data:`sim.configurations.LOOPS`)
repeat one taught transfer for every block of the source. The single-object study
(:mod:`sim.study`) measures a transfer over random placements and teacher styles; this one does
the same for the loops, and adds the block layout:

- for every loop task and teacher style the loop's transfer is demonstrated once in configuration
  1 (teacher seed ``seed``) and learned, as :mod:`sim.study` does (:func:`sim.study.teach_all`);
- ``n`` placements of the loop's containers are drawn with the study's own draw
  (:func:`sim.placements.draw`, its seed and its rng streams) for the loop's container sizes (the
  larger crates and shelf compartment: their footprints must stand apart);
- each placement is classed by the study's reachability check (:func:`sim.placements.reachable`)
  applied to the loop's containers with the taught block where the task kind has it
  (:func:`reach_scene`); a placement the class refuses for a style is a row counted as
  unreachable, not run;
- each reachable one is run with every layout seed: the blocks of :func:`sim.configurations.objects_scene`
  drawn from it, the loop tree replaying the style's transfer for each block, every block judged
  by physics (:func:`sim.object_session.empty_source`).

Which style and layout run at which placement: by default every style with every layout at
every placement (styles x layouts x placements runs); with ``spread`` placement ``i`` is run
from style ``i mod k`` with layout seed ``layout_seed + i`` only (one run per placement), so that
many placements cover the styles and as many layouts at the cost of one.

A run is a pure function of its job (the sim runs in lock-step, the planner draws nothing at
random), so the rows for a seed are the same whatever ``jobs`` is; rows are sorted.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from handloop.sim.parallel import map_unordered
from handloop.sim.study import Progress, teach_all, time_limit

if TYPE_CHECKING:
    from handloop.executive.scene import Scene
    from handloop.sim.placements import Placement, Reach

LOOP_RUN_LIMIT_S = 900.0  # s on the robot's clock: a loop's time limit at least (the demo's) ...
# ... and at least a single transfer's limit (sim.study.time_limit) per block: a careful teacher's box
# transfer takes 110 s as taught.


@dataclass
class LoopRow:
    """One line of the loop study's CSV: one run of a loop (or one placement classed unreachable, not run)."""

    task: str
    style: str
    teacher_seed: int
    layout_seed: int
    placement: int
    source_pose: str  # "x,y,yaw_deg", as --source-pose takes it (m, deg)
    sink_pose: str
    reachable: bool
    blocks: int
    moved: int | None  # blocks physics found in the sink (None: not run)
    retried: int  # blocks moved at a later attempt
    failures: str  # each block not moved, "; "-separated: "block_3: skipped (pickup: ...)"; then contacts refused
    causes: str  # the same as short keys (:func:`block_cause`), "; "-separated, for counting
    ended: str  # why the loop ended
    sim_s: float  # robot time of the run
    wall_s: float
    why: str  # unreachable: the class's reason; else the run's first reason ("" when all moved)

    @property
    def key(self) -> tuple:
        return (self.task, self.placement, self.style, self.layout_seed)


FIELDS = tuple(LoopRow.__dataclass_fields__)


@dataclass(frozen=True)
class LoopJob:
    """One run to do: a loop task at a placement, taught by a style, with a block layout."""

    task: str
    style: str
    teacher_seed: int
    layout_seed: int
    placement: "Placement"
    objects: int


# --- scenes -----------------------------------------------------------------------------
def placements(task: str, n: int, seed: int) -> list["Placement"]:
    """The ``n`` random placements of loop ``task``'s containers a study with ``seed`` runs."""
    from handloop.sim.configurations import LOOPS
    from handloop.sim.placements import draw

    loop = LOOPS[task]
    return [draw(loop.transfer, seed, i, (loop.source_inner, loop.sink_inner)) for i in range(n)]


def reach_scene(task: str, placement: "Placement") -> "Scene":
    """The loop's containers at ``placement`` with the taught block where the task kind has it: the
    scene the reachability class checks (the loop's blocks are placed relative to the taught one)."""
    from handloop.sim.configurations import LOOPS, objects_scene, scene_for

    loop = objects_scene(None, 1, 0, task, source_pose=placement.source, sink_pose=placement.sink)
    taught = scene_for(LOOPS[task].transfer, None, placement.source, placement.sink)
    return replace(loop, blocks=taught.blocks)


def jobs_of(tasks: list[str], n: int, seed: int, styles: list[str], layouts: list[int], objects: dict[str, int],
            spread: bool = False) -> list[LoopJob]:
    """Every run of the study, before classing (see the module for ``spread``)."""
    out = []
    for task in tasks:
        for i, p in enumerate(placements(task, n, seed)):
            pairs = ([(styles[i % len(styles)], layouts[0] + i)] if spread else [(s, k) for s in styles for k in layouts])
            out += [LoopJob(task, s, seed, k, p, objects[task]) for s, k in pairs]
    return out


# --- one run ----------------------------------------------------------------------------
_SKILLS: dict[tuple[str, str], dict] = {}  # (transfer task kind, style) -> the learned skills as dicts


def _init_worker(skills: dict[tuple[str, str], dict]) -> None:
    _SKILLS.clear()
    _SKILLS.update(skills)


def run_job(job: LoopJob) -> LoopRow:
    """Run one loop in a fresh sim and judge every block."""
    from handloop.sim.configurations import LOOP_TASKS, objects_scene
    from handloop.sim.object_session import empty_source
    from handloop.skills.reproduce import LibraryProvider
    from handloop.skills.rules import Skill
    from handloop.skills.taught_object import taught_object

    transfer = LOOP_TASKS[job.task]
    learned = _SKILLS[(transfer, job.style)]
    skill = Skill.from_dict(learned["segmented"])
    taught = taught_object(skill)
    p = job.placement
    scene = objects_scene(None, job.objects, job.layout_seed, job.task, source_pose=p.source, sink_pose=p.sink)
    r = empty_source(scene, LibraryProvider(skills=[skill]), str(skill.key), taught, task=job.task, config=p.index,
                     timeout_s=max(LOOP_RUN_LIMIT_S, job.objects * time_limit(learned)))
    lost = [o for o in r.objects if not o["placed"]]
    contacts = [f"collision {' - '.join(c['bodies'])} during {c['step'] or 'no step'}" for c in r.collisions]
    failures = [f"{o['object']}: {o['status']} ({o['reason'] or o['judged']})" for o in lost] + contacts
    causes = [block_cause(o) for o in lost] + [f"contact: {c['step'] or 'no step'}" for c in r.collisions]
    retried = sum(1 for o in r.objects if o["placed"] and o["attempts"] > 1)
    return _row(job, True, r.moved, retried, failures, causes, r.ended or "", r.duration_s, r.wall_s,
                "" if r.success else (r.reasons[0] if r.reasons else "; ".join(failures[:1])))


def block_cause(o: dict) -> str:
    """Why a block is not in the sink, short enough to count: ``<status>: <step> <cause>`` for a block the
    loop gave up on (the step of its last failed attempt), ``not pickable: ...`` for one the next-object
    choice never took (its fingers fit at no yaw, or its approach does not plan), ``judge: <verdict>`` for
    one the loop moved but physics did not find in the sink, ``not tried`` for one the loop ended before."""
    if o["status"] == "moved":  # the judge's first verdict without its numbers and the block's id
        verdict = o["judged"].split(";", 1)[0].split("(", 1)[0].split(":", 1)[0].strip()
        return "judge: " + verdict.removeprefix(o["object"]).strip()
    if o["status"] == "waiting":
        return "not tried"
    if o["status"] == "not pickable" and not o["failures"]:  # NextObject's verdict: the worst of its yaws'
        r = o["reason"]
        if "not reachable" not in r:
            return "not pickable: the fingers fit at no yaw"
        if "collision between" not in r:
            return "not pickable: approach unreachable"
        part = r.split("collision between ", 1)[1].split(" and ", 1)[1].split(" ", 1)[0]  # e.g. source/wall_left
        return "not pickable: approach within clearance of " + ("a block" if part.startswith("block_") else part.split("_")[0])
    step = o["failures"][-1].split(": ")[1] if o["failures"] else ""
    return f"{o['status']}: {' '.join(x for x in (step, o['cause']) if x)}"


def _row(job: LoopJob, reach: bool, moved: int | None, retried: int, failures: list[str], causes: list[str],
         ended: str, sim_s: float, wall_s: float, why: str) -> LoopRow:
    p = job.placement
    return LoopRow(job.task, job.style, job.teacher_seed, job.layout_seed, p.index, _pose(p.source), _pose(p.sink), reach,
                   job.objects, moved, retried, "; ".join(failures), "; ".join(causes), ended, round(sim_s, 2),
                   round(wall_s, 2), why)


def _pose(pose: tuple[float, float, float]) -> str:
    return ",".join(f"{v:g}" for v in pose)


# --- the study --------------------------------------------------------------------------
def run_loop_study(tasks: list[str], n: int, seed: int, styles: list[str], layouts: list[int], objects: dict[str, int],
                   jobs: int = 1, progress: bool = True, *, spread: bool = False
                   ) -> tuple[list[LoopRow], dict[tuple[str, str], str]]:
    """All rows of the loop study (sorted), and the (transfer, style) pairs that could not be taught, with why.

    ``layouts``: the layout seeds every placement is run with (with ``spread`` only the first, see the
    module); ``objects``: blocks per loop task.
    """
    from handloop.sim.configurations import LOOP_TASKS

    todo = jobs_of(tasks, n, seed, styles, layouts, objects, spread)
    lessons = list(dict.fromkeys((LOOP_TASKS[j.task], j.style) for j in todo))
    skills, untaught = teach_all(lessons, seed, jobs, progress, None)
    todo = [j for j in todo if (LOOP_TASKS[j.task], j.style) in skills]
    classed = classify(todo, skills, progress)
    rows = [_row(j, False, None, 0, [], [], "", 0.0, 0.0, reach.why) for j, reach in classed if not reach.ok]
    run = [j for j, reach in classed if reach.ok]
    bar = Progress(len(run), "runs", enabled=progress)
    rows += list(map_unordered(run_job, run, jobs, initializer=_init_worker, initargs=(skills,), tick=bar.step))
    bar.close()
    return sorted(rows, key=lambda r: r.key), untaught


def classify(todo: list[LoopJob], skills: dict[tuple[str, str], dict], progress: bool = True
             ) -> list[tuple[LoopJob, "Reach"]]:
    """Each job with the reachability class of its placement for its style's skill (checked once per
    placement and style)."""
    from handloop.executive.motion.planner import TrajectoryPlanner
    from handloop.executive.planning import CLEARANCE
    from handloop.sim.configurations import LOOP_TASKS
    from handloop.sim.placements import reachable
    from handloop.skills.rules import Skill

    planner = TrajectoryPlanner(clearance=CLEARANCE)
    verdicts: dict[tuple, "Reach"] = {}
    wanted = list(dict.fromkeys((j.task, j.style, j.placement) for j in todo))
    bar = Progress(len(wanted), "reach", enabled=progress)
    for task, style, p in wanted:
        transfer = LOOP_TASKS[task]
        skill = Skill.from_dict(skills[(transfer, style)]["segmented"])
        verdicts[(task, style, p)] = reachable(transfer, p, skill, planner, reach_scene(task, p))
        bar.step()
    bar.close()
    return [(j, verdicts[(j.task, j.style, j.placement)]) for j in todo]


# --- the summary ------------------------------------------------------------------------
def summary(rows: list[LoopRow], untaught: dict[tuple[str, str], str], header: str = "") -> str:
    """Markdown: blocks moved over total per task and style, runs with every block moved, placements
    classed unreachable, and the causes of blocks not moved, counted."""
    lines = [header] if header else []
    groups: dict[tuple[str, str], list[LoopRow]] = defaultdict(list)
    for r in rows:
        groups[(r.task, r.style)].append(r)
    lines += ["| task | style | runs | blocks moved | % | runs with all moved | retried | unreachable (not run) | sim s per block |",
              "|---|---|---|---|---|---|---|---|---|"]
    for task in dict.fromkeys(r.task for r in rows):
        for style in dict.fromkeys(r.style for r in rows if r.task == task):
            lines.append(_line(task, style, groups[(task, style)]))
        if len({r.style for r in rows if r.task == task}) > 1:
            lines.append(_line(task, "all", [r for r in rows if r.task == task]))
    for (task, style), why in untaught.items():
        lines.append(f"| {task} | {style} | not taught: {why} | | | | | | |")
    causes = Counter((r.task, c) for r in rows if r.reachable for c in r.causes.split("; ") if c)
    lines += ["", "Causes of blocks not moved (and contacts refused), counted over the runs:", ""]
    lines += [f"- {task}: {c}: {k}" for (task, c), k in sorted(causes.items(), key=lambda x: (x[0][0], -x[1], x[0][1]))] or ["- none"]
    short = [r for r in rows if r.reachable and (r.moved != r.blocks or r.failures)]
    lines += ["", "Runs with a block not moved or a contact refused:", ""]
    lines += [f"- {r.task} {r.style} (teacher seed {r.teacher_seed}), placement {r.placement}, layout {r.layout_seed}: "
              f"{r.moved}/{r.blocks}; {r.failures}" for r in short] or ["- none"]
    unreachable = Counter((r.task, r.why.split(" (", 1)[0].split(":", 1)[0]) for r in rows if not r.reachable)
    lines += ["", "Placements classed unreachable (per style), by the pose that failed:", ""]
    lines += [f"- {task}: {why}: {k}" for (task, why), k in sorted(unreachable.items())] or ["- none"]
    return "\n".join(lines) + "\n"


def _line(task: str, style: str, rows: list[LoopRow]) -> str:
    ran = [r for r in rows if r.reachable]
    moved, total = sum(r.moved or 0 for r in ran), sum(r.blocks for r in ran)
    all_moved = sum(r.moved == r.blocks for r in ran)
    sim_s = sum(r.sim_s for r in ran)
    per = f"{sim_s / moved:.1f}" if moved else "-"
    pct = f"{100.0 * moved / total:.0f}" if total else "-"
    return (f"| {task} | {style} | {len(ran)} | {moved}/{total} | {pct} | {all_moved}/{len(ran)} | "
            f"{sum(r.retried for r in ran)} | {len(rows) - len(ran)} | {per} |")
