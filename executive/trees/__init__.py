"""Task trees in BehaviorTree.CPP v4 XML, built as py_trees behaviours.

- :func:`load_tree` / :class:`BuiltTree`: read, check and build a tree file.
- :func:`validate`: every problem of a file as :class:`Problem` (``FILE:LINE: message``).
- :func:`builtin_models`: the BT.CPP controls and decorators, for a :class:`~executive.registry.Registry`.
- :func:`models_xml`: the Groot2 ``TreeNodesModel`` of a registry.
- :mod:`executive.trees.render`: the tree as unicode text, DOT, SVG or PNG.

See ``docs/trees.md`` for the semantics of every built-in node.
"""

from handloop.executive.trees.builtins import builtin_models
from handloop.executive.trees.groot import models_xml
from handloop.executive.trees.ports import PortError
from handloop.executive.trees.problems import Problem, TreeError
from handloop.executive.trees.validate import validate
from handloop.executive.trees.xml_loader import BuiltTree, NodeInfo, load_tree, tick_once

__all__ = [
    "BuiltTree", "NodeInfo", "PortError", "Problem", "TreeError",
    "builtin_models", "load_tree", "models_xml", "tick_once", "validate",
]
