"""Build a py_trees tree from a BehaviorTree.CPP v4 XML file.

``load_tree`` reads the file (guarded, with line numbers), runs every static check, and only
then instantiates the main tree: each element's factory from the :class:`Registry` gets a
:class:`NodeArgs` whose ports are :class:`PortValue` objects; each ``<SubTree>`` becomes a
:class:`SubTreeNode` over a fresh instance of the named tree, in its own blackboard namespace
(BT.CPP's per-subtree blackboard), wired to the parent's keys by the SubTree's attributes or
``_autoremap``. Anything wrong raises :class:`TreeError` with every problem found.

Typical use::

    built = load_tree(trees.path("crate_to_crate"), default_registry(), context,
                      inputs={"source": "crate_a", "sink": "crate_b", "object": "block_1",
                              "skill": "crate_to_crate"})
    while built.tick_once() == Status.RUNNING:
        ...
"""

from __future__ import annotations

import itertools
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import py_trees
from py_trees.behaviour import Behaviour
from py_trees.common import Access, Status

from handloop.executive.input_limits import MAX_TREE_NODES, refusal
from handloop.executive.registry import NodeArgs, NodeModel, PortValue, Registry
from handloop.executive.trees.builtins import SubTreeNode, halt
from handloop.executive.trees.checks import check_document, node_type, port_attrs
from handloop.executive.trees.document import Document, read_document
from handloop.executive.trees.groot import SubtreeModel, subtree_models
from handloop.executive.trees.ports import (
    BlackboardPort, LiteralPort, Ref, Scope, UnsetPort, convert, parse_value, port_default,
)
from handloop.executive.trees.problems import Problem, TreeError
from handloop.executive.trees.xmldoc import XElement

_instances = itertools.count(1)


@dataclass(frozen=True)
class NodeInfo:
    """What the XML said about one built behaviour (for ``tree show``, drawings and messages)."""

    type_name: str
    category: str  # Action, Condition, Control, Decorator or SubTree
    ports: dict[str, str]  # port attributes as written
    file: str
    line: int
    keys: dict[str, str] = field(default_factory=dict)  # port -> absolute blackboard key


@dataclass
class BuiltTree:
    """A loaded task tree: the py_trees root, its blackboard namespace, and where nodes came from.

    Callers set the task's keys (``source``, ``sink``, ``object``, ``skill``) with :meth:`set`
    (or ``inputs=`` of :func:`load_tree`) and tick with :meth:`tick_once` or ``root.tick_once()``.
    """

    root: Behaviour
    main_tree_id: str
    namespace: str
    blackboard: py_trees.blackboard.Client
    file: str
    nodes: dict[Any, NodeInfo] = field(default_factory=dict)  # behaviour.id -> info

    def key(self, name: str) -> str:
        """The absolute py_trees key of the main tree's key ``name``."""
        return f"{self.namespace.rstrip('/')}/{name}"

    def set(self, name: str, value: Any) -> None:
        """Write the main tree's blackboard key ``name`` (what ``{name}`` reads in the XML)."""
        key = self.key(name)
        self.blackboard.register_key(key=key, access=Access.WRITE)
        self.blackboard.set(key, value, overwrite=True)

    def get(self, name: str, default: Any = None) -> Any:
        """Read the main tree's blackboard key ``name``; ``default`` when it is not set."""
        key = self.key(name)
        self.blackboard.register_key(key=key, access=Access.WRITE)
        try:
            return self.blackboard.get(key)
        except KeyError:
            return default

    def tick_once(self) -> Status:
        """Tick the whole tree once and return the root's status."""
        self.root.tick_once()
        return self.root.status

    def halt(self) -> None:
        """Stop the tree: every RUNNING node gets ``stop(INVALID)`` (step nodes stop the robot)."""
        halt(self.root)

    def info(self, behaviour: Behaviour) -> NodeInfo | None:
        return self.nodes.get(behaviour.id)

    def release(self) -> None:
        """Remove this tree's keys from the (process-global) py_trees blackboard."""
        self.blackboard.unregister(clear=True)


def tick_once(built: BuiltTree) -> Status:
    """Tick ``built`` once; the status of its root afterwards (a helper for tests and tools)."""
    return built.tick_once()


class _Builder:
    """Instantiates the checked trees of a document, collecting factory errors as problems."""

    def __init__(self, doc: Document, registry: Registry, context: Any, client: py_trees.blackboard.Client):
        self.doc = doc
        self.registry = registry
        self.context = context
        self.client = client
        self.subtree_models: dict[str, SubtreeModel] = subtree_models(doc.models)
        self.nodes: dict[Any, NodeInfo] = {}
        self.problems: list[Problem] = []

    def tree(self, tree_id: str, scope: Scope) -> Behaviour:
        return self.node(self.doc.trees[tree_id].children[0], scope)

    def node(self, element: XElement, scope: Scope) -> Behaviour:
        if element.tag == "SubTree":
            return self.subtree(element, scope)
        type_name, _ = node_type(element)
        model = self.registry.get(type_name or "")
        assert model is not None  # guaranteed by check_document
        name = element.get("name") or model.type_name
        children = [self.node(c, scope) for c in element.children]
        owner = f"{model.type_name} {name!r}" if name != model.type_name else model.type_name
        given = port_attrs(element)
        ports, keys = self.ports(model, given, scope, owner)
        try:
            behaviour = model.factory(NodeArgs(name=name, ports=ports, children=children, context=self.context))
            if not isinstance(behaviour, Behaviour):
                raise TypeError(f"factory returned {type(behaviour).__name__}, not a py_trees behaviour")
        except Exception as e:  # noqa: BLE001 - any factory error becomes a located problem
            self.problems.append(element.problem(_factory_message(model.type_name, e)))
            behaviour = py_trees.behaviours.Failure(name=name)
        self.nodes[behaviour.id] = NodeInfo(model.type_name, model.category, given, element.file, element.line, keys)
        return behaviour

    def ports(self, model: NodeModel, given: dict[str, str], scope: Scope,
              owner: str) -> tuple[dict[str, PortValue], dict[str, str]]:
        """Every declared port of ``model`` as a PortValue, and the blackboard key of each reference."""
        ports: dict[str, PortValue] = {}
        keys: dict[str, str] = {}
        for port in model.ports:
            raw = given.get(port.name)
            if raw is None and isinstance(port.default, str) and port.default.startswith("{"):
                raw = port.default  # BT.CPP allows a blackboard reference as a default
            if raw is None:
                ports[port.name] = (UnsetPort(port) if port.default is None
                                    else LiteralPort(port_default(port), owner, port))
                continue
            value = parse_value(raw, port.name)
            if isinstance(value, Ref):
                key = scope.resolve(value)
                keys[port.name] = key
                ports[port.name] = BlackboardPort(key, raw, owner, port, self.client)
            else:
                ports[port.name] = LiteralPort(convert(value, port.type), owner, port)
        return ports, keys

    def subtree(self, element: XElement, scope: Scope) -> Behaviour:
        tree_id = element.attrs["ID"]
        name = element.get("name") or tree_id
        autoremap = bool(convert(element.get("_autoremap", "false"), bool))
        sub = Scope(namespace=f"{scope.namespace.rstrip('/')}/{_segment(name)}_{next(_instances)}",
                    parent=scope, autoremap=autoremap)
        given = port_attrs(element)
        wiring = dict(given)
        model = self.subtree_models.get(tree_id)
        if model is not None and not autoremap:
            for port in model.ports.values():
                if port.name not in wiring and port.default is not None:
                    wiring[port.name] = port.default
        keys: dict[str, str] = {}
        for inner, raw in wiring.items():
            value = parse_value(raw, inner)
            if isinstance(value, Ref):
                sub.remap[inner] = keys[inner] = scope.resolve(value)
            else:
                # A constant lands on the subtree's own blackboard, never remapped (as in BT.CPP).
                sub.local.add(inner)
                key = keys[inner] = sub.own_key(inner)
                self.client.register_key(key=key, access=Access.WRITE)
                self.client.set(key, value, overwrite=True)
        child = self.tree(tree_id, sub)
        node = SubTreeNode(name, child, tree_id)
        self.nodes[node.id] = NodeInfo("SubTree", "SubTree", {"ID": tree_id, **element_ports(element, autoremap)},
                                       element.file, element.line, keys)
        return node


def element_ports(element: XElement, autoremap: bool) -> dict[str, str]:
    """The SubTree attributes worth showing: its port wiring, and ``_autoremap`` when on."""
    shown = port_attrs(element)
    if autoremap:
        shown["_autoremap"] = "true"
    return shown


def _segment(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_]", "_", name) or "subtree"


def _factory_message(type_name: str, error: Exception) -> str:
    text = str(error) or type(error).__name__
    return text if text.startswith(type_name) else f"{type_name}: {text}"


def load_document(doc: Document, registry: Registry, context: Any = None, inputs: dict | None = None,
                  namespace: str | None = None) -> BuiltTree:
    """Check and build an already read :class:`Document` (see :func:`load_tree`)."""
    problems = check_document(doc, registry)
    if problems:
        raise TreeError(problems)
    assert doc.main_tree_id is not None
    size = expanded_size(doc, doc.main_tree_id)
    if size > MAX_TREE_NODES:
        where = doc.trees[doc.main_tree_id]
        raise TreeError([where.problem(refusal(f"BehaviorTree {doc.main_tree_id!r} expands to more than {MAX_TREE_NODES} "
                                               "nodes once every SubTree is built", "MAX_TREE_NODES"))])
    ns = namespace if namespace is not None else f"/tree{next(_instances)}"
    client = py_trees.blackboard.Client(name=f"{doc.main_tree_id}@{Path(doc.file).name}")
    builder = _Builder(doc, registry, context, client)
    root = builder.tree(doc.main_tree_id, Scope(namespace=ns))
    if builder.problems:
        client.unregister(clear=True)
        raise TreeError(builder.problems)
    built = BuiltTree(root, doc.main_tree_id, ns, client, doc.file, builder.nodes)
    for key, value in (inputs or {}).items():
        built.set(key, value)
    return built


def expanded_size(doc: Document, tree_id: str, stop: int = MAX_TREE_NODES) -> int:
    """How many behaviours tree ``tree_id`` builds, each SubTree expanded (counted up to ``stop + 1``).

    A few SubTrees that each call the next ten times make a 1 KB file of 10**n nodes, so this
    is counted on the document, per tree once, before anything is built. The document must be
    checked (no SubTree recursion, every ID defined).
    """
    sizes: dict[str, int] = {}

    def tree(tid: str) -> int:
        if tid not in sizes:
            sizes[tid] = node(doc.trees[tid].children[0]) if doc.trees[tid].children else 0
        return sizes[tid]

    def node(element: XElement) -> int:
        if element.tag == "SubTree":
            return 1 + tree(element.attrs["ID"])
        total = 1
        for child in element.children:
            total += node(child)
            if total > stop:
                break
        return min(total, stop + 1)

    return tree(tree_id)


def load_tree(source: str | Path, registry: Registry, context: Any = None, inputs: dict | None = None,
              *, main_tree: str | None = None, namespace: str | None = None) -> BuiltTree:
    """Load a BehaviorTree.CPP v4 XML tree and build it as py_trees behaviours.

    Args:
        source: a file path, or XML text (a ``str`` that starts with ``<``).
        registry: the node models the file may use.
        context: the executive's runtime services, handed to every factory.
        inputs: initial values of the main tree's blackboard keys, e.g. ``{"source": "crate_a"}``.
        main_tree: the tree to build instead of ``main_tree_to_execute``.
        namespace: py_trees blackboard namespace of the main tree (default: a fresh ``/treeN``,
            so that several loaded trees do not share keys).

    Raises:
        TreeError: with every problem found (malformed XML, unknown nodes, ports, ...).
    """
    return load_document(read_document(source, main_tree), registry, context, inputs, namespace)
