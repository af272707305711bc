"""A guarded XML reader that keeps line numbers, for tree files from users and supervisors.

``xml.etree`` forgets where an element was written and expands internal entities, so tree files
are read with :mod:`xml.parsers.expat` directly into small :class:`XElement` records that carry
their file and line. Because the files are untrusted, the reader

- refuses files over :data:`MAX_BYTES` (a tree is a few kilobytes; a huge file is an attack or
  a mistake),
- refuses any ``<!DOCTYPE>``, entity declaration or external entity (BT.CPP never needs them,
  and they are the vehicle of entity-expansion and file-disclosure attacks),
- refuses nesting deeper than :data:`MAX_DEPTH` (BT.CPP's own limit, and it keeps the recursive
  checks far from Python's recursion limit).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from xml.parsers import expat

from handloop.executive.input_limits import MAX_TREE_FILE_BYTES, MAX_XML_DEPTH, refusal
from handloop.executive.trees.problems import Problem, TreeError

MAX_BYTES = MAX_TREE_FILE_BYTES
MAX_DEPTH = MAX_XML_DEPTH


@dataclass
class XElement:
    """One XML element: tag, attributes in file order, children, and where it was written."""

    tag: str
    attrs: dict[str, str]
    file: str
    line: int
    children: list["XElement"] = field(default_factory=list)
    text: str = ""

    def get(self, name: str, default: str | None = None) -> str | None:
        return self.attrs.get(name, default)

    def problem(self, message: str) -> Problem:
        """A problem located at this element."""
        return Problem(self.file, self.line, message)


class _Refused(Exception):
    """Raised inside expat handlers to stop parsing an untrusted construct."""

    def __init__(self, line: int, message: str):
        super().__init__(message)
        self.line = line
        self.message = message


def read_bytes(path: Path) -> bytes:
    """The content of ``path``, refusing files larger than :data:`MAX_BYTES`."""
    name = str(path)
    try:
        size = path.stat().st_size
    except OSError as e:
        raise TreeError([Problem(name, 0, f"cannot read file: {e.strerror or e}")]) from None
    if size > MAX_BYTES:
        raise TreeError([Problem(name, 0, refusal(f"file is {size} bytes", "MAX_TREE_FILE_BYTES"))])
    try:
        with path.open("rb") as f:
            data = f.read(MAX_BYTES + 1)
    except OSError as e:
        raise TreeError([Problem(name, 0, f"cannot read file: {e.strerror or e}")]) from None
    if len(data) > MAX_BYTES:
        raise TreeError([Problem(name, 0, refusal(f"file is larger than {MAX_BYTES} bytes", "MAX_TREE_FILE_BYTES"))])
    return data


def parse(data: bytes | str, file: str) -> XElement:
    """Parse XML text into an :class:`XElement` tree; malformed or unsafe input raises TreeError."""
    if isinstance(data, str):
        data = data.encode("utf-8")
    if len(data) > MAX_BYTES:
        raise TreeError([Problem(file, 0, refusal(f"XML text of {len(data)} bytes", "MAX_TREE_FILE_BYTES"))])

    parser = expat.ParserCreate()
    parser.ordered_attributes = True
    # No parameter entities and no external DTD: nothing outside this text is ever read.
    parser.SetParamEntityParsing(expat.XML_PARAM_ENTITY_PARSING_NEVER)
    stack: list[XElement] = []
    roots: list[XElement] = []

    def start(tag: str, attr_list: list[str]) -> None:
        line = parser.CurrentLineNumber
        if len(stack) >= MAX_DEPTH:
            raise _Refused(line, refusal(f"elements nested deeper than {MAX_DEPTH} levels", "MAX_XML_DEPTH"))
        attrs = dict(zip(attr_list[0::2], attr_list[1::2]))
        element = XElement(tag, attrs, file, line)
        (stack[-1].children if stack else roots).append(element)
        stack.append(element)

    def end(tag: str) -> None:
        stack.pop()

    def text(chunk: str) -> None:
        if stack:
            stack[-1].text += chunk

    def refuse_doctype(*_: object) -> None:
        raise _Refused(parser.CurrentLineNumber, "DOCTYPE declarations are not allowed in tree files")

    def refuse_entity(*_: object) -> None:
        raise _Refused(parser.CurrentLineNumber, "entity declarations are not allowed in tree files")

    def refuse_external(*_: object) -> int:
        raise _Refused(parser.CurrentLineNumber, "external entities are not allowed in tree files")

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.CharacterDataHandler = text
    parser.StartDoctypeDeclHandler = refuse_doctype
    parser.EntityDeclHandler = refuse_entity
    parser.UnparsedEntityDeclHandler = refuse_entity
    parser.ExternalEntityRefHandler = refuse_external
    try:
        parser.Parse(data, True)
    except _Refused as e:
        raise TreeError([Problem(file, e.line, e.message)]) from None
    except expat.ExpatError as e:
        message = expat.ErrorString(e.code)
        raise TreeError([Problem(file, e.lineno, f"malformed XML: {message} (column {e.offset + 1})")]) from None
    if not roots:
        raise TreeError([Problem(file, 1, "malformed XML: no root element")])
    return roots[0]
