"""The command line starts without the heavy libraries: ``handloop --help`` and the light commands
(``tree``, ``replay``, ``skills``) import neither OpenCV nor MuJoCo nor pinocchio; the commands that
use them import them inside ``run`` (cli/__init__.py)."""

from __future__ import annotations

import subprocess
import sys

import pytest

HEAVY = ("cv2", "mujoco", "pinocchio")

_PROBE = """
import contextlib, io, sys
from handloop.cli import main
argv = sys.argv[1:]
if argv:
    with contextlib.redirect_stdout(io.StringIO()):
        try:
            main(argv)
        except SystemExit:
            pass
print(",".join(m for m in {heavy!r} if m in sys.modules))
"""


def _heavy_loaded(*argv: str) -> list[str]:
    out = subprocess.run([sys.executable, "-c", _PROBE.format(heavy=HEAVY), *argv], capture_output=True, text=True,
                         timeout=120, check=True).stdout.strip().splitlines()
    return [m for m in out[-1].split(",") if m] if out else []


def test_importing_the_command_line_loads_no_heavy_library():
    assert _heavy_loaded() == []


@pytest.mark.parametrize("argv", [("--help",), ("tree", "--help"), ("replay", "--help"), ("skills", "--help")])
def test_help_and_light_commands_load_no_heavy_library(argv):
    assert _heavy_loaded(*argv) == []


def test_the_probe_sees_a_heavy_import():
    # The check above can fail: a command whose options need OpenCV (the camera names) loads it.
    assert "cv2" in _heavy_loaded("experiment", "series1", "--help")
