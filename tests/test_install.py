"""The installed ``handloop`` command works from any working directory."""

import os
import shutil
import subprocess
import sys

import pytest

HANDLOOP = shutil.which("handloop")


@pytest.mark.skipif(HANDLOOP is None, reason="handloop is not installed in this environment (pip install .)")
def test_installed_command_finds_its_trees_from_anywhere(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run([HANDLOOP, "tree", "validate", "crate_to_crate", "shelf_to_crate", "box_to_box"],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.count(": ok") == 3


def test_unknown_command_suggests_the_closest(capsys):
    from handloop.cli import main

    assert main(["tre"]) == 2
    assert "did you mean tree" in capsys.readouterr().err
    assert main([]) == 0
    assert "demo" in capsys.readouterr().out


def test_tree_validate_never_prints_a_traceback(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text('<root BTCPP_format="4"><BehaviorTree ID="A"><Sequence><Nope/></Sequence></BehaviorTree>\n')
    out = subprocess.run([sys.executable, "-m", "handloop.cli", "tree", "validate", str(bad)],
                         capture_output=True, text=True, timeout=120, cwd=os.path.dirname(os.path.dirname(__file__)))
    assert out.returncode == 1
    assert "Traceback" not in out.stdout + out.stderr
    assert f"{bad}:" in out.stdout + out.stderr


def test_the_installed_distribution_puts_only_handloop_at_the_top_of_site_packages():
    from importlib.metadata import distributions
    from pathlib import Path

    import handloop.executive

    package = Path(handloop.executive.__file__).resolve().parent
    site = package.parents[1]
    if (package.parent / "pyproject.toml").is_file():
        pytest.skip("an editable install (pip install -e): the package is the checkout, not site-packages")
    (dist,) = [d for d in distributions(path=[str(site)]) if d.metadata["Name"] == "handloop"]
    top = {f.parts[0] for f in dist.files or []}
    top = {name for name in top if not name.endswith(".dist-info") and name != ".."}  # ".." is bin/handloop
    assert top == {"handloop"}, sorted(top)


def test_every_subpackage_of_the_source_folders_is_listed_for_installation():
    # setuptools installs only the listed packages: a new subfolder left out would be missing from
    # `pip install .` while an editable install still finds it.
    import tomllib
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    conf = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]
    found = {
        ".".join([name, *init.parent.relative_to(root / folder).parts])
        for name, folder in conf["package-dir"].items()
        for init in (root / folder).rglob("__init__.py")
    }
    assert found == set(conf["packages"])
