"""``handloop bench all`` in its reduced form: every group reports figures of one shape, no speed asserted."""

import json

from handloop.cli import main

FIELDS = {"name", "value", "unit", "spread", "target", "met"}
NAMES = ("plan", "tick", "sim", "cycle", "picks", "aruco", "zenoh")


def test_bench_all_reports_every_group_with_targets(capsys):
    assert main(["bench", "all", "--quick", "--json"]) == 0
    out = capsys.readouterr()
    figures = json.loads(out.out)["figures"]
    for f in figures:
        assert FIELDS <= set(f), f
        assert isinstance(f["value"], float) and isinstance(f["spread"], float), f
        assert (f["met"] is None) == (f["target"] is None), f
    names = [f["name"] for f in figures]
    assert all(any(word in n for n in names) for word in NAMES), names
    assert {n.split("/")[0] for n in names} == {"motion", "tick", "sim", "cycle", "perception", "zenoh"}
    by_name = {f["name"]: f for f in figures}
    # The cycle targets are for --speed max, which is not built: reported as missed, with the reason.
    for name in ("cycle/cycle_s/crate_to_crate (taught speed)", "cycle/picks_per_hour/crate_to_crate (taught speed)"):
        assert by_name[name]["met"] is False and "--speed max" in by_name[name]["note"]
    assert by_name["cycle/cycle_picks_succeeded/crate_to_crate"]["value"] == 100.0  # every pick in the run succeeded
    assert "tick (" in out.err and "done in" in out.err  # progress on stderr
