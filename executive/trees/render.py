"""Pictures of a built tree: unicode text with ports, Graphviz DOT text, SVG/PNG via matplotlib.

The text form is what ``handloop tree show`` prints and what the tick loop can log (optionally
with each node's status). Drawings need no Graphviz installation: DOT is written as text, and
SVG/PNG are laid out here (leaves side by side, parents centred over their children) and drawn
with matplotlib's object API, so no global backend is switched.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from py_trees.behaviour import Behaviour
from py_trees.common import Status

from handloop.executive.input_limits import MAX_DRAWN_NODES, refusal
from handloop.executive.trees.xml_loader import BuiltTree

STATUS_MARK = {Status.SUCCESS: "✓", Status.FAILURE: "✕", Status.RUNNING: "*", Status.INVALID: "-"}
COLOURS = {"Control": "#cfe2f3", "Decorator": "#fff2cc", "Action": "#d9ead3",
           "Condition": "#fce5cd", "SubTree": "#e1d5e7"}


def label(built: BuiltTree, node: Behaviour) -> tuple[str, str]:
    """(title, ports) of a node: its type (and name when it has its own), its port attributes."""
    info = built.info(node)
    if info is None:
        return type(node).__name__, ""
    ports = dict(info.ports)
    if info.category == "SubTree":
        title = f"SubTree {ports.pop('ID')}"
        own = node.name != node.subtree_id  # type: ignore[attr-defined]
    else:
        title = info.type_name
        own = node.name != info.type_name
    if own:
        title += f' "{node.name}"'
    return title, " ".join(f"{k}={v}" for k, v in ports.items())


def unicode_tree(built: BuiltTree, show_status: bool = False) -> str:
    """The tree as indented unicode text, one node per line with its ports."""
    lines: list[str] = []

    def line(node: Behaviour) -> str:
        title, ports = label(built, node)
        mark = f"[{STATUS_MARK[node.status]}] " if show_status else ""
        return f"{mark}{title}" + (f"  {ports}" if ports else "")

    def walk(node: Behaviour, prefix: str) -> None:
        for i, child in enumerate(node.children):
            last = i == len(node.children) - 1
            lines.append(prefix + ("└── " if last else "├── ") + line(child))
            walk(child, prefix + ("    " if last else "│   "))

    lines.append(line(built.root))
    walk(built.root, "")
    return "\n".join(lines) + "\n"


def _category(built: BuiltTree, node: Behaviour) -> str:
    info = built.info(node)
    return info.category if info else "Action"


def dot(built: BuiltTree) -> str:
    """The tree as a Graphviz DOT digraph (text; render it with ``dot -Tsvg`` if you have it)."""
    out = [f'digraph "{built.main_tree_id}" {{', "  node [shape=box, style=\"rounded,filled\", fontname=Helvetica];"]
    ids: dict[int, str] = {}
    for i, node in enumerate(built.root.iterate()):
        ids[id(node)] = f"n{i}"
    for node in built.root.iterate():
        title, ports = label(built, node)
        text = title + (("\\n" + ports.replace(" ", "\\n")) if ports else "")
        text = text.replace('"', '\\"')
        colour = COLOURS.get(_category(built, node), "white")
        out.append(f'  {ids[id(node)]} [label="{text}", fillcolor="{colour}"];')
        for child in node.children:
            out.append(f"  {ids[id(node)]} -> {ids[id(child)]};")
    out.append("}")
    return "\n".join(out) + "\n"


@dataclass
class _Placed:
    node: Behaviour
    x: float
    depth: int
    children: list["_Placed"] = field(default_factory=list)


def _layout(node: Behaviour, depth: int, next_leaf: list[float]) -> _Placed:
    if not node.children:
        placed = _Placed(node, next_leaf[0], depth)
        next_leaf[0] += 1.0
        return placed
    kids = [_layout(c, depth + 1, next_leaf) for c in node.children]
    return _Placed(node, sum(k.x for k in kids) / len(kids), depth, kids)


def draw(built: BuiltTree, out: str | Path) -> Path:
    """Draw the tree to ``out``: ``.svg`` or ``.png`` with matplotlib, ``.dot`` as DOT text."""
    out = Path(out)
    fmt = out.suffix.lower().lstrip(".")
    if fmt == "dot":
        out.write_text(dot(built), encoding="utf-8")
        return out
    if fmt not in ("svg", "png"):
        raise ValueError(f"cannot draw to {out.name!r}: use .svg, .png or .dot")
    n = sum(1 for _ in built.root.iterate())
    if n > MAX_DRAWN_NODES:  # matplotlib lays out text boxes one by one: minutes, and unreadable
        raise ValueError(f"cannot draw {out.name!r}: {refusal(f'the tree has {n} nodes', 'MAX_DRAWN_NODES')}; "
                         "draw it to .dot instead")
    from matplotlib.figure import Figure  # heavy import, only for drawings

    leaves = [0.0]
    top = _layout(built.root, 0, leaves)
    placed: list[_Placed] = []
    stack = [top]
    while stack:
        p = stack.pop()
        placed.append(p)
        stack.extend(p.children)
    depth = max(p.depth for p in placed) + 1
    fig = Figure(figsize=(max(6.0, 2.3 * leaves[0]), max(3.0, 1.4 * depth)))
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.set_axis_off()
    ax.set_xlim(-0.7, leaves[0] - 0.3)
    ax.set_ylim(-depth + 0.4, 0.6)
    for p in placed:
        for k in p.children:
            ax.plot([p.x, k.x], [-p.depth, -k.depth], color="#666666", linewidth=0.8, zorder=1)
    for p in placed:
        title, ports = label(built, p.node)
        text = title + ("\n" + ports.replace(" ", "\n") if ports else "")
        ax.text(p.x, -p.depth, text, ha="center", va="center", fontsize=7, zorder=2,
                bbox={"boxstyle": "round,pad=0.4", "facecolor": COLOURS.get(_category(built, p.node), "white"),
                      "edgecolor": "#444444"})
    fig.savefig(out, format=fmt, dpi=120)
    return out
