"""How large an untrusted input may be: every size limit of handloop, in one place.

Tree files, demonstrations, camera and marker files, images and transition logs come from users,
teachers and supervisors, so each reader refuses input beyond these limits *before* it spends
the memory or time the input asks for (a compressed file is decompressed as a stream and stopped
at its limit; an image's size is read from its header before it is decoded). Every refusal names
the limit and the value found, e.g. ``demo.json.gz: decompresses to more than 134217728
bytes; the limit is MAX_DEMO_JSON_BYTES = 134217728``. docs/limits.md says why each value is what it is.

The helpers here do the reading; each caller passes its own error type, so a refusal is the
same specific error as any other problem of that file.
"""

from __future__ import annotations

import json
import math
import os
import struct
import zlib
from contextlib import contextmanager
from pathlib import Path
from typing import Any, BinaryIO, Iterator

# --- tree files (BehaviorTree.CPP XML) ------------------------------------------------------
MAX_TREE_FILE_BYTES = 1 << 20  # a task tree is a few kilobytes
MAX_XML_DEPTH = 256  # BT.CPP's own nesting limit
MAX_INCLUDES = 64  # included files per tree
MAX_TREE_NODES = 5000  # nodes after every SubTree is expanded (the shipped trees have < 100)
MAX_DRAWN_NODES = 300  # nodes in an SVG/PNG drawing (laid out by matplotlib; DOT text has no limit)

# --- demonstrations ------------------------------------------------------------------------
MAX_DEMO_SAMPLES = 250_000  # 1000 s at the recorder's 250 Hz, over 4 min at 1 kHz
MAX_DEMO_JSON_BYTES = 128 << 20  # the JSON text, after decompression (~500 bytes per sample)
MAX_DEMO_FILE_BYTES = MAX_DEMO_JSON_BYTES  # the file as stored (compressed or not)

# --- JSON of any file ----------------------------------------------------------------------
MAX_JSON_DEPTH = 32  # nesting of arrays and objects; handloop's formats need at most 5
MAX_INTEGER_DIGITS = 18  # an integer longer than this is no id, count or index handloop uses
MAX_SMALL_JSON_BYTES = 4 << 20  # camera, marker and scene files
MAX_LOG_LINE_BYTES = 1 << 20  # one line of a transition log
MAX_LOG_FILE_BYTES = 256 << 20  # a transition log

# --- images --------------------------------------------------------------------------------
MAX_IMAGE_PIXELS = 50_000_000  # width x height; an 8K camera frame is 33 million
MAX_IMAGE_FILE_BYTES = 256 << 20


def refusal(found: str, limit: str) -> str:
    """The text of a refusal: what was found, and the limit (by name and value) it passes."""
    return f"{found}; the limit is {limit} = {globals()[limit]}"


def read_limited(path: str | Path, limit: str, error: type[Exception]) -> bytes:
    """The bytes of ``path``, refusing a file larger than the named limit (without reading it)."""
    cap = int(globals()[limit])
    with _opened(path, error) as f:
        size = os.fstat(f.fileno()).st_size  # 0 for a pipe: then read up to the limit
        data = f.read(min(size, cap) + 1 if size else cap + 1)
    if len(data) > cap:
        raise error(f"{path}: {refusal(f'file is larger than {cap} bytes', limit)}")
    return data


def read_lines(path: str | Path, file_limit: str, line_limit: str, error: type[Exception]) -> Iterator[str]:
    """The text lines of ``path``, read one at a time, refusing a file or a line over its limit."""
    cap, line_cap = int(globals()[file_limit]), int(globals()[line_limit])
    with _opened(path, error) as f:
        size = os.fstat(f.fileno()).st_size
        if size > cap:
            raise error(f"{path}: {refusal(f'file of {size} bytes', file_limit)}")
        for raw in iter(lambda: f.readline(line_cap + 1), b""):
            if len(raw) > line_cap:
                raise error(f"{path}: {refusal(f'a line longer than {line_cap} bytes', line_limit)}")
            try:
                yield raw.decode("utf-8")
            except UnicodeDecodeError:
                raise error(f"{path}: not a text file") from None


@contextmanager
def _opened(path: str | Path, error: type[Exception]) -> Iterator[BinaryIO]:
    """``path`` open for reading; a file that cannot be read raises ``error`` saying why."""
    try:
        f = Path(path).open("rb")
    except IsADirectoryError:
        raise error(f"{path}: cannot read: is a directory, not a file") from None
    except FileNotFoundError:
        raise error(f"{path}: cannot read: no such file") from None
    except OSError as e:
        raise error(f"{path}: cannot read: {e.strerror or e}") from None
    try:
        yield f
    except OSError as e:
        raise error(f"{path}: cannot read: {e.strerror or e}") from None
    finally:
        f.close()


def gunzip_limited(data: bytes, limit: str, error: type[Exception], where: str) -> bytes:
    """Decompress gzip ``data`` as a stream, stopping as soon as the output passes the limit.

    A small file can expand a thousandfold (4.7 MB to gigabytes), so the output is never
    allowed to grow past the limit before it is refused.
    """
    cap = int(globals()[limit])
    out: list[bytes] = []  # joined once at the end: a growing bytearray would copy itself
    size = 0
    rest = data
    try:
        while rest:  # a gzip file may hold several members, one after the other
            d = zlib.decompressobj(wbits=16 + zlib.MAX_WBITS)
            chunk = rest
            while True:
                piece = d.decompress(chunk, min(cap + 1 - size, 1 << 20))
                out.append(piece)
                size += len(piece)
                if size > cap:
                    raise error(f"{where}: {refusal(f'decompresses to more than {cap} bytes', limit)}")
                chunk = d.unconsumed_tail
                if d.eof or not (chunk or piece):  # the member ended, or all input read and nothing pending
                    break
            if not d.eof:
                raise error(f"{where}: truncated or corrupt gzip data (the stream ends early)")
            rest = d.unused_data
    except zlib.error as e:
        raise error(f"{where}: truncated or corrupt gzip data ({e})") from None
    return b"".join(out)


def parse_json(text: bytes | str, error: type[Exception], where: str, finite: bool = False) -> Any:
    """JSON text as Python values, refusing nesting deeper than MAX_JSON_DEPTH and integers
    longer than MAX_INTEGER_DIGITS (both raise ``error`` naming ``where``); with ``finite``, also
    NaN, Infinity and numbers too large for a float.

    Python's JSON reader would accept a 400-digit integer (which no float can hold) and recurse
    until RecursionError on 100 000 nested arrays; both become the caller's error here.
    """
    try:
        value = json.loads(text, parse_int=_integer, **({"parse_float": _finite, "parse_constant": _constant}
                                                        if finite else {}))
    except _Refused as e:
        raise error(f"{where}: {e.reason}") from None
    except RecursionError:
        raise error(f"{where}: {refusal('JSON nested deeper than Python can read', 'MAX_JSON_DEPTH')}") from None
    except UnicodeDecodeError:
        raise error(f"{where}: not a text file (expected JSON)") from None
    except json.JSONDecodeError as e:
        if e.pos >= len(text.rstrip()) - 1:
            raise error(f"{where}: truncated at line {e.lineno}, column {e.colno}: {e.msg}") from None
        raise error(f"{where}:{e.lineno}: not valid JSON: {e.msg} (column {e.colno})") from None
    depth = json_depth(value, MAX_JSON_DEPTH)
    if depth > MAX_JSON_DEPTH:
        raise error(f"{where}: {refusal(f'JSON nested more than {MAX_JSON_DEPTH} levels deep', 'MAX_JSON_DEPTH')}")
    return value


class _Refused(ValueError):
    """Raised inside the JSON reader's hooks; ``reason`` becomes the caller's error."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


def _integer(text: str) -> int:
    digits = len(text.lstrip("-"))
    if digits > MAX_INTEGER_DIGITS:
        raise _Refused(refusal(f"an integer of {digits} digits", "MAX_INTEGER_DIGITS"))
    return int(text)


def _finite(text: str) -> float:
    v = float(text)
    if not math.isfinite(v):
        raise _Refused(f"the number {text[:40]} is too large for a float")
    return v


def _constant(text: str) -> float:
    raise _Refused(f"{text} is not a finite number")


def json_depth(value: Any, stop: int) -> int:
    """How deeply ``value``'s arrays and objects nest (a scalar: 0), counted up to ``stop + 1``."""
    deepest = 0
    level: list[Any] = [value] if type(value) in (list, dict) else []
    while level and deepest <= stop:  # one pass per level; the types of a level are looked at in C
        deepest += 1
        below: list[Any] = []
        for v in level:
            items = v.values() if type(v) is dict else v
            kinds = set(map(type, items))
            if list in kinds or dict in kinds:
                below.extend(c for c in items if type(c) in (list, dict))
        level = below
    return deepest


def image_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a PNG, JPEG or BMP header, or None for a format not recognised here."""
    if data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) >= 24 and data[12:16] == b"IHDR":
        return struct.unpack(">II", data[16:24])
    if data[:2] == b"BM" and len(data) >= 26:
        w, h = struct.unpack("<ii", data[18:26])
        return abs(w), abs(h)
    if data[:2] == b"\xff\xd8":
        return _jpeg_size(data)
    return None


def _jpeg_size(data: bytes) -> tuple[int, int] | None:
    i = 2
    while i + 9 < len(data):
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:  # markers without a length
            i += 2
            continue
        length = struct.unpack(">H", data[i + 2:i + 4])[0]
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):  # a start of frame
            h, w = struct.unpack(">HH", data[i + 5:i + 9])
            return w, h
        i += 2 + length
    return None


def check_image(data: bytes, error: type[Exception], where: str) -> None:
    """Refuse an image whose header says it has more than MAX_IMAGE_PIXELS pixels."""
    size = image_size(data)
    if size is not None and size[0] * size[1] > MAX_IMAGE_PIXELS:
        w, h = size
        raise error(f"{where}: {refusal(f'image of {w} x {h} = {w * h} pixels', 'MAX_IMAGE_PIXELS')}")
