"""Static checks of a tree document against a registry, before anything is built.

Every BehaviorTree of the file is checked (not only those the main tree reaches, as BT.CPP
does): node types exist (with the closest known names suggested), ports exist and required ones
are given, literals convert to the port type, children counts fit the node, SubTrees name
existing trees and do not recurse, and the TreeNodesModel agrees with the registry.
"""

from __future__ import annotations

from handloop.executive.registry import NodeModel, Registry
from handloop.executive.trees.document import Document
from handloop.executive.trees.groot import SubtreeModel, check_models, subtree_models
from handloop.executive.trees.ports import KEY_NAME, Ref, convert, parse_value, type_label
from handloop.executive.trees.problems import Problem, suggest
from handloop.executive.trees.xmldoc import XElement

GENERIC_TAGS = ("Action", "Condition", "Control", "Decorator")
# Levels of nodes from the main tree's root to its deepest leaf, SubTrees included.
MAX_NESTING = 128
# BT.CPP scripting pre/post conditions; handloop has no script engine, so refuse rather than ignore.
SCRIPT_ATTRS = frozenset({"_skipIf", "_successIf", "_failureIf", "_while",
                          "_onSuccess", "_onFailure", "_onHalted", "_post"})


def node_type(element: XElement) -> tuple[str | None, str | None]:
    """(type name, category the XML demands): ``<Action ID="X"/>`` gives ("X", "Action")."""
    if element.tag in GENERIC_TAGS:
        return element.get("ID"), element.tag
    return element.tag, None


def port_attrs(element: XElement) -> dict[str, str]:
    """The attributes that are ports: not name/ID and not ``_``-prefixed.

    As in BT.CPP, a port name starts with a letter; ``_autoremap`` is handled by SubTree, the
    script attributes are refused separately, and the rest (``_fullpath``, ``_uid``,
    ``_description`` that Groot2 and BT.CPP's tree export write) is editor bookkeeping.
    """
    skip = {"name", "ID"} if element.tag in GENERIC_TAGS + ("SubTree",) else {"name"}
    return {k: v for k, v in element.attrs.items() if k not in skip and not k.startswith("_")}


class _Checker:
    def __init__(self, doc: Document, registry: Registry):
        self.doc = doc
        self.registry = registry
        self.subtree_models: dict[str, SubtreeModel] = subtree_models(doc.models)
        self.problems: list[Problem] = []
        # per tree: the SubTree calls with their depth below the tree, and the tree's own depth
        self.calls: dict[str, list[tuple[int, XElement]]] = {tid: [] for tid in doc.trees}
        self.depth: dict[str, int] = {tid: 0 for tid in doc.trees}

    def run(self) -> list[Problem]:
        for tree_id, tree in self.doc.trees.items():
            self._tree(tree_id, tree)
        self._recursion()
        self.problems += check_models(self.doc.models, self.registry, set(self.doc.trees))
        return self.problems

    def _tree(self, tree_id: str, tree: XElement) -> None:
        if tree_id in self.registry:
            self.problems.append(tree.problem(f"BehaviorTree ID {tree_id!r} is the name of a node type"))
        if len(tree.children) != 1:
            self.problems.append(tree.problem(
                f"BehaviorTree {tree_id!r} must have exactly 1 child, it has {len(tree.children)}"))
        for child in tree.children:
            self._node(child, tree_id, 1)

    def _node(self, element: XElement, tree_id: str, depth: int) -> None:
        self.depth[tree_id] = max(self.depth[tree_id], depth)
        self.problems += [element.problem(f"{a}: BT.CPP script conditions are not supported by handloop")
                          for a in element.attrs if a in SCRIPT_ATTRS]
        if element.tag == "SubTree":
            self._subtree(element, tree_id, depth)
        else:
            self._typed_node(element)
        for child in element.children:
            self._node(child, tree_id, depth + 1)

    def _typed_node(self, element: XElement) -> None:
        type_name, demanded = node_type(element)
        if not type_name:
            self.problems.append(element.problem(f"<{element.tag}> needs an ID attribute"))
            return
        model = self.registry.get(type_name)
        if model is None:
            known = self.registry.names() + ["SubTree"]
            self.problems.append(element.problem(f"unknown node type {type_name!r}{suggest(type_name, known)}"))
            return
        if demanded is not None and model.category != demanded:
            self.problems.append(element.problem(f"<{demanded} ID={type_name!r}>: {type_name} is a {model.category}"))
        self._children_count(element, model)
        self._ports(element, model)

    def _children_count(self, element: XElement, model: NodeModel) -> None:
        n, lo, hi = len(element.children), model.min_children, model.max_children
        if lo <= n and (hi is None or n <= hi):
            return
        if hi == 0:
            want = "no children"
        elif hi == lo:
            want = f"exactly {lo} child" + ("ren" if lo != 1 else "")
        elif hi is None:
            want = f"at least {lo} child" + ("ren" if lo != 1 else "")
        else:
            want = f"{lo} to {hi} children"
        self.problems.append(element.problem(f"{model.type_name} must have {want}, it has {n}"))

    def _ports(self, element: XElement, model: NodeModel) -> None:
        given = port_attrs(element)
        for name, value in given.items():
            port = model.port(name)
            if port is None:
                names = [p.name for p in model.ports]
                listing = ", ".join(names) or "none"
                self.problems.append(element.problem(
                    f"{model.type_name} has no port {name!r}{suggest(name, names)} (its ports: {listing})"))
                continue
            try:
                parsed = parse_value(value, name)
            except ValueError as e:
                self.problems.append(element.problem(f"{model.type_name}.{name}: {e}"))
                continue
            if isinstance(parsed, Ref):
                continue
            if port.direction != "input":
                self.problems.append(element.problem(
                    f"{model.type_name}.{name} is an {port.direction} port and needs a {{key}}, not {value!r}"))
                continue
            try:
                convert(parsed, port.type)
            except ValueError as e:
                self.problems.append(element.problem(
                    f"{model.type_name}.{name}: {e} (the port takes {type_label(port.type)})"))
        for port in model.ports:
            if port.required and port.default is None and port.name not in given:
                self.problems.append(element.problem(f"{model.type_name}: missing required port {port.name!r}"))

    def _subtree(self, element: XElement, tree_id: str, depth: int) -> None:
        target = element.get("ID")
        if not target:
            self.problems.append(element.problem("<SubTree> needs an ID attribute"))
            return
        if target not in self.doc.trees:
            known = list(self.doc.trees)
            self.problems.append(element.problem(
                f"SubTree names unknown BehaviorTree {target!r}{suggest(target, known)} "
                f"(BehaviorTrees: {', '.join(known) or 'none'})"))
        else:
            self.calls[tree_id].append((depth, element))
        if element.children:
            self.problems.append(element.problem(f"SubTree {target!r} must not have children"))
        auto = element.get("_autoremap", "false")
        try:
            autoremap = bool(convert(auto, bool))
        except ValueError:
            self.problems.append(element.problem(f"_autoremap={auto!r} is not a boolean"))
            autoremap = False
        given = port_attrs(element)
        for name, value in given.items():
            if not KEY_NAME.match(name):
                self.problems.append(element.problem(f"SubTree {target}: {name!r} is not a valid port name"))
            try:
                parse_value(value, name)
            except ValueError as e:
                self.problems.append(element.problem(f"SubTree {target}.{name}: {e}"))
        model = self.subtree_models.get(target)
        if model is not None and not autoremap:
            for port in model.ports.values():
                if port.default is None and port.name not in given:
                    self.problems.append(element.problem(
                        f"SubTree {target}: missing port {port.name!r} (declared without default in TreeNodesModel)"))

    def _recursion(self) -> None:
        """Report SubTree cycles (at the call that closes one) and trees nested too deep.

        Iterative depth-first search, so that a hostile file with a long chain of trees cannot
        exhaust Python's recursion limit here; the nesting limit then protects the builder and
        the tick, which do recurse.
        """
        state: dict[str, int] = {}  # 1: on the current path, 2: finished
        height: dict[str, int] = {}
        for start in self.doc.trees:
            if start in state:
                continue
            state[start] = 1
            path = [start]
            stack = [iter(self.calls[start])]
            while stack:
                entry = next(stack[-1], None)
                tree_id = path[-1]
                if entry is None:
                    stack.pop()
                    path.pop()
                    state[tree_id] = 2
                    below = [d + height.get(c.attrs["ID"], 0) for d, c in self.calls[tree_id]]
                    height[tree_id] = max([self.depth[tree_id], *below])
                    continue
                target = entry[1].attrs["ID"]
                if state.get(target) == 1:
                    cycle = path[path.index(target):] + [target]
                    self.problems.append(entry[1].problem(f"recursive SubTree: {' -> '.join(cycle)}"))
                elif target not in state:
                    state[target] = 1
                    path.append(target)
                    stack.append(iter(self.calls[target]))
        if height:
            deepest = max(height, key=lambda t: height[t])
            if height[deepest] > MAX_NESTING:
                self.problems.append(self.doc.trees[deepest].problem(
                    f"BehaviorTree {deepest!r} nests nodes {height[deepest]} levels deep, SubTrees "
                    f"included (limit {MAX_NESTING})"))


def check_document(doc: Document, registry: Registry) -> list[Problem]:
    """All problems of ``doc`` that can be found without building it (structure included)."""
    return sorted(doc.problems + _Checker(doc, registry).run())
