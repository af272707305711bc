"""Groot2's ``<TreeNodesModel>``: exported for the editor, and checked when a file carries one.

Groot2 can only edit nodes it has a model for. ``models_xml(registry)`` writes the model of every
node handloop provides in the form BT.CPP's ``writeTreeNodesModelXML`` produces, leaving out the
BT.CPP built-ins (Groot2 ships those). A file saved from Groot2 carries such a model; loading
ignores it, but :func:`check_models` reports where it contradicts the registry (a node handloop
does not have, a wrong category, a port that does not exist or points the other way), since that
means the file was edited against another version of handloop.

A ``<SubTree ID=...>`` model declares the ports of a BehaviorTree; as in BT.CPP, a port without
``default`` must then be remapped by every SubTree instance (unless ``_autoremap``), and a
default fills in when it is not.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

from handloop.executive.registry import NodeModel, Registry
from handloop.executive.trees.builtins import builtin_models
from handloop.executive.trees.problems import Problem, suggest
from handloop.executive.trees.xmldoc import XElement

CATEGORIES = ("Action", "Condition", "Control", "Decorator")
PORT_TAGS = {"input_port": "input", "output_port": "output", "inout_port": "inout"}
_CPP_TYPE = {str: "std::string", int: "int", float: "double", bool: "bool"}


@dataclass(frozen=True)
class SubtreePort:
    name: str
    direction: str
    default: str | None


@dataclass
class SubtreeModel:
    """The declared ports of one BehaviorTree used as a SubTree."""

    tree_id: str
    ports: dict[str, SubtreePort] = field(default_factory=dict)


def subtree_models(model_roots: list[XElement]) -> dict[str, SubtreeModel]:
    """The ``<SubTree>`` entries of the file's TreeNodesModel, by tree ID."""
    out: dict[str, SubtreeModel] = {}
    for root in model_roots:
        for entry in root.children:
            tree_id = entry.get("ID")
            if entry.tag != "SubTree" or not tree_id:
                continue
            model = out.setdefault(tree_id, SubtreeModel(tree_id))
            for p in entry.children:
                if p.tag in PORT_TAGS and p.get("name"):
                    model.ports[p.attrs["name"]] = SubtreePort(p.attrs["name"], PORT_TAGS[p.tag], p.get("default"))
    return out


def check_models(model_roots: list[XElement], registry: Registry, tree_ids: set[str]) -> list[Problem]:
    """Every contradiction between the file's TreeNodesModel and what handloop provides."""
    problems: list[Problem] = []
    if len(model_roots) > 1:
        problems.append(model_roots[1].problem("only one <TreeNodesModel> is allowed per file"))
    for root in model_roots:
        for entry in root.children:
            problems.extend(_check_entry(entry, registry, tree_ids))
    return problems


def _check_entry(entry: XElement, registry: Registry, tree_ids: set[str]) -> list[Problem]:
    tag, node_id = entry.tag, entry.get("ID")
    if tag not in CATEGORIES and tag != "SubTree":
        return [entry.problem(f"TreeNodesModel: unexpected element <{tag}> (expected Action, Condition, "
                              "Control, Decorator or SubTree)")]
    if not node_id:
        return [entry.problem(f"TreeNodesModel: <{tag}> needs an ID")]
    problems = [entry.problem(f"TreeNodesModel: <{p.tag}> is not a port declaration")
                for p in entry.children if p.tag not in PORT_TAGS and p.tag != "MetadataFields"]
    ports = [p for p in entry.children if p.tag in PORT_TAGS]
    problems += [p.problem(f"TreeNodesModel: <{p.tag}> of {node_id} needs a name") for p in ports if not p.get("name")]
    if tag == "SubTree":
        if node_id not in tree_ids:
            problems.append(entry.problem(
                f"TreeNodesModel declares SubTree {node_id!r}, but no BehaviorTree has that ID"))
        return problems
    model = registry.get(node_id)
    if model is None:
        hint = suggest(node_id, registry.names())
        return problems + [entry.problem(
            f"TreeNodesModel declares {tag} {node_id!r}, which handloop does not provide{hint}")]
    if model.category != tag:
        problems.append(entry.problem(f"TreeNodesModel declares {node_id!r} as {tag}, but it is a {model.category}"))
    for p in ports:
        name = p.get("name")
        if not name:
            continue
        port = model.port(name)
        if port is None:
            known = ", ".join(q.name for q in model.ports) or "none"
            problems.append(p.problem(f"TreeNodesModel: {node_id} has no port {name!r} (its ports: {known})"))
        elif port.direction != PORT_TAGS[p.tag]:
            problems.append(p.problem(
                f"TreeNodesModel: port {name!r} of {node_id} is an {port.direction} port, not {PORT_TAGS[p.tag]}"))
    return problems


def type_name(t: object) -> str:
    """The type as Groot2/BT.CPP spell it in a model (C++ names for the scalar types)."""
    return _CPP_TYPE.get(t, getattr(t, "__name__", str(t)))  # type: ignore[arg-type]


def model_element(model: NodeModel) -> ET.Element:
    """One node model as a TreeNodesModel entry."""
    entry = ET.Element(model.category, {"ID": model.type_name})
    for port in model.ports:
        attrs = {"name": port.name, "type": type_name(port.type)}
        if port.default is not None:
            attrs["default"] = str(port.default).lower() if isinstance(port.default, bool) else str(port.default)
        p = ET.SubElement(entry, f"{port.direction}_port", attrs)
        if port.description:
            p.text = port.description
    return entry


def models_xml(registry: Registry, include_builtins: bool = False) -> str:
    """The Groot2 TreeNodesModel document for every node in ``registry``.

    BT.CPP built-ins are left out unless ``include_builtins``: Groot2 knows them already.
    """
    builtin_names = {m.type_name for m in builtin_models()}
    root = ET.Element("root", {"BTCPP_format": "4"})
    models = ET.SubElement(root, "TreeNodesModel")
    for model in registry.models():
        if include_builtins or model.type_name not in builtin_names:
            models.append(model_element(model))
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="unicode") + "\n"
