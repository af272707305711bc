"""A tree file as a document: its BehaviorTrees by ID, the main tree, includes and node models.

This is the structural layer between raw XML and building: it reads ``<root>``, follows
``<include path=...>`` (relative paths inside the including file's folder only: the XML is
untrusted and must not make handloop read arbitrary files), collects the ``<BehaviorTree>``
elements of all files, picks the main tree as BT.CPP does, and keeps ``<TreeNodesModel>`` for
the consistency check. Structural problems are collected, not raised, so that validation can
report everything at once; only unreadable files raise :class:`TreeError`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

from handloop.executive.input_limits import MAX_INCLUDES, refusal
from handloop.executive.trees.problems import Problem, TreeError
from handloop.executive.trees.xmldoc import XElement, parse, read_bytes


@dataclass
class Document:
    """The trees of one file (and the files it includes)."""

    file: str
    root: XElement
    trees: dict[str, XElement] = field(default_factory=dict)
    main_tree_id: str | None = None
    models: list[XElement] = field(default_factory=list)  # <TreeNodesModel> elements
    problems: list[Problem] = field(default_factory=list)


def _looks_like_xml(source: str) -> bool:
    return source.lstrip().startswith("<")


def read_document(source: str | Path, main_tree: str | None = None) -> Document:
    """Read a tree file (a path, or XML text when ``source`` is a string starting with '<')."""
    if isinstance(source, str) and _looks_like_xml(source):
        root = parse(source, "<string>")
        base: Path | None = None
        file = "<string>"
    else:
        path = Path(source)
        file = str(source)
        root = parse(read_bytes(path), file)
        base = path.resolve().parent
    doc = Document(file=file, root=root)
    chain = [] if base is None else [Path(source).resolve()]
    if _read_root(doc, root, base, _Includes(set(chain), chain), is_main=True):
        _pick_main(doc, main_tree)
    return doc


@dataclass
class _Includes:
    """The files read so far (``visited``) and the chain of includes that leads to the current one."""

    visited: set[Path]
    chain: list[Path]


def _read_root(doc: Document, root: XElement, base: Path | None, includes: _Includes, is_main: bool) -> bool:
    """Collect the trees, models and includes under ``root``; False if it is not a <root>."""
    if root.tag != "root":
        doc.problems.append(root.problem(f"the top element must be <root>, not <{root.tag}>"))
        return False
    fmt = root.get("BTCPP_format")
    if fmt is not None and fmt.strip() != "4":
        doc.problems.append(root.problem(f"BTCPP_format={fmt!r}: handloop reads BehaviorTree.CPP format 4 only"))
    n_trees = sum(1 for c in root.children if c.tag == "BehaviorTree")
    for child in root.children:
        if child.tag == "BehaviorTree":
            _add_tree(doc, child, single=(n_trees == 1 and is_main))
        elif child.tag == "TreeNodesModel":
            doc.models.append(child)
        elif child.tag == "include":
            _include(doc, child, base, includes)
        else:
            doc.problems.append(child.problem(
                f"unexpected element <{child.tag}> under <root> (expected BehaviorTree, TreeNodesModel or include)"
            ))
    return True


def _add_tree(doc: Document, element: XElement, single: bool) -> None:
    tree_id = element.get("ID")
    if not tree_id:
        if not single:
            doc.problems.append(element.problem("<BehaviorTree> needs an ID when a file has several trees"))
            return
        tree_id = "MainTree"
    if tree_id in doc.trees:
        first = doc.trees[tree_id]
        doc.problems.append(element.problem(
            f"BehaviorTree ID {tree_id!r} is defined twice (first at {first.file}:{first.line})"
        ))
        return
    doc.trees[tree_id] = element


def _include(doc: Document, element: XElement, base: Path | None, includes: _Includes) -> None:
    if element.get("ros_pkg") is not None:
        doc.problems.append(element.problem("<include ros_pkg=...> is not supported (no ROS here)"))
        return
    rel = element.get("path")
    if not rel:
        doc.problems.append(element.problem("<include> needs a path attribute"))
        return
    if base is None:
        doc.problems.append(element.problem("<include> is only possible in a file, not in XML text"))
        return
    pure = PurePosixPath(rel.replace("\\", "/"))
    if pure.is_absolute() or ".." in pure.parts:
        doc.problems.append(element.problem(
            f"<include path={rel!r}>: only relative paths below the including file's folder are allowed"
        ))
        return
    target = (base / pure).resolve()
    if not target.is_relative_to(base):  # a symbolic link that points out of the folder
        doc.problems.append(element.problem(
            f"<include path={rel!r}>: leads to {target}, outside the including file's folder {base} (a symbolic link?)"
        ))
        return
    if target in includes.chain:
        cycle = includes.chain[includes.chain.index(target):] + [target]
        doc.problems.append(element.problem(f"include cycle: {' -> '.join(p.name for p in cycle)}"))
        return
    if target in includes.visited:
        return  # BT.CPP tolerates diamond includes: the file's trees are there already
    if len(includes.visited) - 1 >= MAX_INCLUDES:
        doc.problems.append(element.problem(refusal(f"more than {MAX_INCLUDES} included files", "MAX_INCLUDES")))
        return
    includes.visited.add(target)
    try:
        included = parse(read_bytes(target), str(target))
    except TreeError as e:
        # Unreadable files are reported where they are named; bad XML where it is.
        doc.problems.extend(element.problem(f"<include path={rel!r}>: {p.message}") if p.line == 0 else p
                            for p in e.problems)
        return
    includes.chain.append(target)
    _read_root(doc, included, target.parent, includes, is_main=False)
    includes.chain.pop()


def _pick_main(doc: Document, main_tree: str | None) -> None:
    """Choose the main tree as BT.CPP does: explicit ID, else main_tree_to_execute, else the only tree."""
    wanted = main_tree or doc.root.get("main_tree_to_execute")
    if wanted is not None:
        wanted = wanted.strip()
        if wanted in doc.trees:
            doc.main_tree_id = wanted
        else:
            known = ", ".join(doc.trees) or "none"
            doc.problems.append(doc.root.problem(f"main tree {wanted!r} is not defined (BehaviorTrees: {known})"))
        return
    if len(doc.trees) == 1:
        doc.main_tree_id = next(iter(doc.trees))
    elif not doc.trees:
        doc.problems.append(doc.root.problem("no <BehaviorTree> in the file"))
    else:
        doc.problems.append(doc.root.problem(
            f"missing main tree: {len(doc.trees)} BehaviorTrees ({', '.join(doc.trees)}) and no "
            "main_tree_to_execute on <root>"
        ))
