"""``python -m benchmarks.pd_warm_start``: which configs it runs, the "auto" text it plans, one row."""

import tomllib
from pathlib import Path

from benchmark_loader import load_benchmark


_benchmark = load_benchmark("pd_warm_start")
main, pd_configs, row, with_auto_gains = (_benchmark.main, _benchmark.pd_configs, _benchmark.row,
                                          _benchmark.with_auto_gains)

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_it_runs_every_shipped_pd_config_once_with_its_gains_and_once_with_auto():
    names = {p.name for p in pd_configs()}
    assert {"talos_legs_walk4.toml", "solo12_trot.toml", "anymal_landing.toml"} <= names
    assert "two_link_walker.toml" not in names  # warm_start = "zeros"
    for path in pd_configs():
        auto = tomllib.loads(with_auto_gains(path.read_text()))["solver"]
        assert auto.get("warm_start_gains", "auto") == "auto"


def test_a_row_is_hs_ddps_staged_plan_from_the_warm_start(capsys):
    path = EXAMPLES / "zoo" / "solo12_trot.toml"
    r = row(path, with_auto_gains(path.read_text()), "auto")
    assert r["status"] == "converged" and r["warm_start_falls"] is False and r["first_stage"][0] == "converged"
    assert r["iterations"] >= 1 and 0.1 < r["lowest_base"] < 0.3
    assert main([str(path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 3 and "[10.0, 0.3]" in lines[1] and " auto " in lines[2]
