"""Whether a task request can run in this cell, and what exactly it asks for.

A request names a task kind or a tree, and the source, sink and object (each may be left out when
the cell holds exactly one candidate). :func:`admit` resolves them against the cell: the tree
among the installed and configured trees (:class:`TreeCatalog`, by name only: nothing from a
request becomes a path), the containers and the object in the cell's scene, and the skill in the
library, looked up by the paper's task description (task kind, source kind, sink kind, object).
A request that cannot run is :class:`Rejected` with the field at fault and why.

A **loop task** (``empty_crate``, ``empty_box``, ``empty_shelf``: a tree that chooses its objects
with ``NextObject``) names no object (or ``all``): it moves every object of its source. Its
skill is the one of the transfer it repeats (:class:`LoopKind`, the cell's), looked up for the
object that transfer was taught with; the skill records where that object stood when it was
grasped (:func:`~handloop.skills.taught_object.taught_object`), and one that does not is rejected.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Protocol

from handloop import trees
from handloop.executive.object_frames import TaughtObject
from handloop.executive.scene import Scene
from handloop.executive.sink_places import STACK_LEVELS
from handloop.executive.trees.checks import node_type
from handloop.executive.trees.document import read_document
from handloop.executive.trees.problems import TreeError
from handloop.executive.trees.xmldoc import XElement
from handloop.service.messages import ALL, MAX_LOOP_OBJECTS, TaskRequest
from handloop.skills.library import NoSkill
from handloop.skills.rules import SkillError
from handloop.skills.taught_object import taught_object

LOOP_NODE = "NextObject"  # a tree with this node chooses its objects itself: a loop tree


class Rejected(ValueError):
    """A request this executive will not run; ``field`` names the request's field at fault."""

    def __init__(self, field: str, reason: str) -> None:
        super().__init__(reason)
        self.field = field


class Skills(Protocol):
    """What the service needs of a skill library: a lookup by task description (the SQLite
    :class:`~handloop.skills.library.SkillLibrary`, or a library served from elsewhere)."""

    def lookup(self, task_kind: str, source_kind: str, sink_kind: str, object: str, variant: str = "segmented"): ...


class TreeCatalog:
    """The task trees a request may name: the installed ones, and ``*.xml`` files of configured folders.

    A configured tree of the same name as an installed one replaces it (a cell's own variant).
    """

    def __init__(self, folders: list[Path] | tuple[Path, ...] = ()) -> None:
        self._trees: dict[str, Path] = {p.stem: p for p in sorted(trees.directory().glob("*.xml"))}
        self._loops: dict[Path, bool] = {}
        for folder in folders:
            if not Path(folder).is_dir():
                raise FileNotFoundError(f"tree folder {folder} does not exist")
            self._trees.update({p.stem: p for p in sorted(Path(folder).glob("*.xml"))})

    @property
    def names(self) -> list[str]:
        return sorted(self._trees)

    def path(self, name: str) -> Path | None:
        """The file of tree ``name`` (None: no such tree)."""
        return self._trees.get(name)

    def is_loop(self, name: str) -> bool:
        """Whether tree ``name`` is a loop tree (it chooses its objects with ``NextObject``);
        :class:`TreeError` (file:line) when its file cannot be read."""
        path = self._trees[name]
        if path not in self._loops:
            doc = read_document(path)
            self._loops[path] = any(node_type(e)[0] == LOOP_NODE for tree in doc.trees.values() for e in _walk(tree))
        return self._loops[path]


def _walk(element: XElement) -> Iterator[XElement]:
    yield element
    for child in element.children:
        yield from _walk(child)


@dataclass(frozen=True)
class LoopKind:
    """A loop task the cell runs: the transfer it repeats, and the id of the object that transfer
    is taught with in this cell (its skill's object; where that object stood and its size the
    skill records)."""

    transfer: str  # the repeated transfer's task kind: its skill is looked up under it
    object: str  # the taught object's id (the skill's object)


@dataclass(frozen=True)
class Admitted:
    """A request as it will run: its tree and the roles, resolved."""

    task_kind: str  # the task kind the skill is looked up under
    tree: Path
    source: str
    sink: str
    object: str
    source_kind: str
    sink_kind: str
    skill: str | None  # the skill's id (None: none yet, a teach-in is needed)
    loop: LoopKind | None = None  # a loop task: what it repeats (``object`` is then ``all``)
    objects: tuple[str, ...] = ()  # a loop task: the objects its source holds in the cell's scene
    taught: TaughtObject | None = None  # a loop task: the skill's taught object, which it maps to every object
    stack: str = "never"  # a loop task: its stacking in the sink
    scene: Scene | None = None  # the run's view of the cell when not the cell's (a stacking loop's sink holds more)


def admit(request: TaskRequest, scene: Scene, catalog: TreeCatalog, library: Skills, teach_in: bool,
          loops: Mapping[str, LoopKind] | None = None) -> Admitted:
    """``request`` resolved against the cell, or :class:`Rejected`.

    ``teach_in``: whether this executive can teach a missing skill in (then a request without a
    skill is admitted and waits for its teach-in; otherwise it is rejected). ``loops``: the loop
    tasks the cell runs, by loop kind (none: a loop task is rejected).
    """
    name = request.tree or request.kind
    field = "tree" if request.tree else "kind"
    tree = catalog.path(name)
    if tree is None:
        what = "tree" if request.tree else "task kind"
        raise Rejected(field, f"unknown {what} {name!r} (known: {', '.join(catalog.names)})")
    task_kind = request.kind or request.tree
    loops = loops or {}
    try:
        is_loop = catalog.is_loop(name)
    except TreeError as e:
        raise Rejected(field, f"tree {name!r} cannot be read: {e}") from None
    if is_loop or task_kind in loops:
        return _admit_loop(request, scene, tree, is_loop, task_kind, library, teach_in, loops)
    if request.stacking != "never":
        raise Rejected("stack", f"stacking is for loop tasks (here: {', '.join(sorted(loops)) or 'none'}); {name} moves one object")
    if request.object == ALL:
        raise Rejected("object", f"object {ALL!r} asks for a loop task, and {name} moves one object"
                                 f" (loop tasks here: {', '.join(sorted(loops)) or 'none'})")
    blocks = [b.id for b in scene.blocks]
    containers = [c.id for c in scene.containers]
    obj = request.object or _only("object", blocks, "object")
    if obj not in blocks:
        raise Rejected("object", f"unknown object {obj!r} (the cell holds: {', '.join(blocks) or 'none'})")
    source = request.source or scene.block(obj).inside
    if source not in containers:
        raise Rejected("source", f"unknown container {source!r} (the cell holds: {', '.join(containers)})")
    sink = _sink(request, containers, source)
    src_kind, snk_kind = scene.container(source).kind, scene.container(sink).kind
    try:
        skill = str(library.lookup(task_kind, src_kind, snk_kind, obj).id)
    except NoSkill as e:
        if not teach_in:
            raise Rejected("kind", f"{e} (and this executive has no teach-in)") from None
        skill = None
    return Admitted(task_kind, tree, source, sink, obj, src_kind, snk_kind, skill)


def _admit_loop(request: TaskRequest, scene: Scene, tree: Path, is_loop: bool, task_kind: str, library: Skills,
                teach_in: bool, loops: Mapping[str, LoopKind]) -> Admitted:
    """A loop task resolved: the tree is a loop tree, the cell runs the loop kind, the source holds
    objects, and the skill of the transfer it repeats is in the library."""
    if not is_loop:
        raise Rejected("tree", f"tree {tree.stem!r} moves one object (it has no {LOOP_NODE}), so it cannot run the loop task {task_kind}")
    # A cell's own loop tree may name the transfer it repeats as its kind.
    kind = loops.get(task_kind) or next((k for k in loops.values() if k.transfer == task_kind), None)
    if kind is None:
        raise Rejected("kind" if request.kind else "tree", f"{tree.stem} is a loop tree, and this executive runs no loop task "
                       f"{task_kind!r} (its loop tasks: {', '.join(sorted(loops)) or 'none'})")
    if request.object not in ("", ALL):
        raise Rejected("object", f"a loop task moves every object of its source: leave object out or give {ALL!r}, not {request.object!r}")
    containers = [c.id for c in scene.containers]
    holding = sorted({b.inside for b in scene.blocks if b.inside in containers})
    source = request.source or _only("source", holding, "container holding objects")
    if source not in containers:
        raise Rejected("source", f"unknown container {source!r} (the cell holds: {', '.join(containers)})")
    objects = tuple(b.id for b in scene.blocks if b.inside == source)
    if not objects:
        raise Rejected("source", f"the source {source!r} holds no object in this cell")
    if len(objects) > MAX_LOOP_OBJECTS:
        raise Rejected("source", f"the source {source!r} holds {len(objects)} objects; a loop task reports at most {MAX_LOOP_OBJECTS}")
    sink = _sink(request, containers, source)
    src_kind, snk_kind = scene.container(source).kind, scene.container(sink).kind
    field = "kind" if request.kind else "tree"
    try:
        skill = library.lookup(kind.transfer, src_kind, snk_kind, kind.object)
    except NoSkill as e:  # a loop is not taught: its transfer is, as a single-object task first
        how = (f"teach {kind.transfer} first (a {kind.transfer} task and the teach action, in a cell holding its one object),"
               " then ask for the loop" if teach_in else "and this executive has no teach-in")
        raise Rejected(field, f"{e} ({how})") from None
    try:
        taught = taught_object(skill)
    except SkillError as e:  # e.g. learned before skills recorded their object's pose
        raise Rejected(field, str(e)) from None
    stack = request.stacking
    # Stacked, the sink holds its floor's places (its capacity in the cell) that many objects high.
    run_scene = None if stack == "never" else replace(scene, containers=[
        replace(c, capacity=c.capacity * STACK_LEVELS) if c.id == sink else c for c in scene.containers])
    return Admitted(kind.transfer, tree, source, sink, ALL, src_kind, snk_kind, str(skill.id), kind, objects, taught, stack, run_scene)


def _sink(request: TaskRequest, containers: list[str], source: str) -> str:
    sink = request.sink or _only("sink", [c for c in containers if c != source], "container other than the source")
    if sink not in containers:
        raise Rejected("sink", f"unknown container {sink!r} (the cell holds: {', '.join(containers)})")
    if sink == source:
        raise Rejected("sink", f"the sink {sink!r} is the source")
    return sink


def _only(field: str, candidates: list[str], what: str) -> str:
    if len(candidates) != 1:
        have = ", ".join(candidates) or "none"
        raise Rejected(field, f"no {field} given and the cell holds {len(candidates)} candidates for it (each {what}: {have}); say which")
    return candidates[0]
