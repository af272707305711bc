"""Port values as nodes see them: literals, blackboard references, and the scopes that resolve keys.

An attribute such as ``num_attempts="2"`` is a literal, converted once, at load time, to the
port's declared type. ``source="{source}"`` is a reference to a blackboard key, read when the
node ticks. BT.CPP v4 also has ``{=}`` (the key named like the port) and ``{@key}`` (the key
of the main tree, from any depth of subtrees).

Keys live on the py_trees blackboard. Each tree instance (the main tree and every ``SubTree``
instance) has its own namespace, as BT.CPP gives each subtree its own blackboard; a
:class:`Scope` maps the names the XML uses to absolute py_trees keys, following the SubTree's
remapping and ``_autoremap``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

import py_trees
from py_trees.common import Access
from py_trees.ports_utils import convert_str_to_type

from handloop.executive.registry import Port

_KEY = r"[A-Za-z_][A-Za-z0-9_]*"
_REF = re.compile(r"^\{(@?)(" + _KEY + r"|=)\}$")
KEY_NAME = re.compile(r"^" + _KEY + r"$")


@dataclass(frozen=True)
class Ref:
    """A ``{key}`` reference as written: the key name, and whether it names the main tree's key."""

    key: str
    to_root: bool = False


def parse_value(text: str, port_name: str) -> Ref | str:
    """A literal string or a :class:`Ref`; raises ValueError for a malformed ``{...}``.

    ``{=}`` becomes a reference to the key named like the port, as in BT.CPP.
    """
    if "{" not in text and "}" not in text:
        return text
    m = _REF.match(text.strip())
    if not m:
        raise ValueError(f"malformed blackboard reference {text!r} (expected {{key}}, {{@key}} or {{=}})")
    key = port_name if m.group(2) == "=" else m.group(2)
    return Ref(key, to_root=m.group(1) == "@")


def type_label(t: Any) -> str:
    """A short human name for a port type, for messages."""
    return getattr(t, "__name__", str(t))


def convert(text: str, target: Any) -> Any:
    """Convert a literal to ``target`` (str, int, float, bool, enums, list[...], unions).

    Built on py_trees' ``convert_str_to_type``; raises ValueError with a message that names the
    value and the type when the text has no such reading.
    """
    if target in (str, Any, object):
        return text
    try:
        ok, value = convert_str_to_type(text, target)
    except (ValueError, TypeError) as e:
        raise ValueError(f"{text!r} is not a valid {type_label(target)}") from e
    if not ok:
        raise ValueError(f"{text!r} cannot be converted to {type_label(target)}")
    return value


def port_default(port: Port) -> Any:
    """The declared default value of ``port``, converted to its type when declared as text.

    A default that is a blackboard reference (``"{source}"``) is where the port reads from, not a
    value: while that key is not set the port reads None.
    """
    if isinstance(port.default, str):
        if _REF.match(port.default.strip()):
            return None
        return convert(port.default, port.type)
    return port.default


class PortError(RuntimeError):
    """A port misused at tick time: a key holds text of the wrong type, or a literal is written."""


class LiteralPort:
    """A port given a constant in the XML (or taking its declared default)."""

    def __init__(self, value: Any, owner: str, port: Port):
        self.value = value
        self._owner = owner
        self._port = port

    def get(self) -> Any:
        return self.value

    def set(self, value: Any) -> None:
        raise PortError(f"{self._owner}: port {self._port.name!r} holds a literal and cannot be written")

    def __repr__(self) -> str:
        return f"LiteralPort({self.value!r})"


class UnsetPort:
    """An optional port the XML does not mention and that has no default: reads None, writes go nowhere."""

    def __init__(self, port: Port):
        self._port = port

    def get(self) -> Any:
        return None

    def set(self, value: Any) -> None:
        # An optional output nobody listens to: BT.CPP would drop it too.
        pass

    def __repr__(self) -> str:
        return f"UnsetPort({self._port.name!r})"


class BlackboardPort:
    """A port connected to a blackboard key; reads and writes happen at tick time."""

    def __init__(self, key: str, written_as: str, owner: str, port: Port, client: py_trees.blackboard.Client):
        self.key = key
        self.written_as = written_as
        self._owner = owner
        self._port = port
        self._client = client
        client.register_key(key=key, access=Access.WRITE)

    def get(self) -> Any:
        """The key's value; the port's default (None if it has none) while the key is not set.

        Nodes treat None as "not set" and fail with a message naming the port, rather than the
        tick raising out of the tree.
        """
        try:
            value = self._client.get(self.key)
        except KeyError:
            return port_default(self._port)
        if isinstance(value, str) and self._port.type not in (str, Any, object):
            # BT.CPP stores strings and converts on read; so do we.
            try:
                return convert(value, self._port.type)
            except ValueError as e:
                raise PortError(f"{self._owner}: port {self._port.name!r} reads {self.written_as}: {e}") from None
        return value

    def set(self, value: Any) -> None:
        self._client.set(self.key, value, overwrite=True)

    def __repr__(self) -> str:
        return f"BlackboardPort({self.key!r})"


@dataclass
class Scope:
    """The blackboard of one tree instance: its namespace and how its key names resolve.

    ``remap`` holds the SubTree's ``port="{parent_key}"`` attributes (already resolved to
    absolute keys); ``local`` the keys it set to literals. With ``autoremap`` every other key
    is the parent's key of the same name, as BT.CPP's ``_autoremap="true"``.
    """

    namespace: str
    parent: "Scope | None" = None
    autoremap: bool = False
    remap: dict[str, str] = field(default_factory=dict)
    local: set[str] = field(default_factory=set)

    @property
    def root(self) -> "Scope":
        s = self
        while s.parent is not None:
            s = s.parent
        return s

    def own_key(self, name: str) -> str:
        return f"{self.namespace.rstrip('/')}/{name}"

    def resolve(self, ref: Ref) -> str:
        """The absolute py_trees key a reference names in this scope."""
        if ref.to_root:
            return self.root.own_key(ref.key)
        s = self
        while True:
            if ref.key in s.remap:
                return s.remap[ref.key]
            if ref.key in s.local or not s.autoremap or s.parent is None:
                return s.own_key(ref.key)
            s = s.parent
