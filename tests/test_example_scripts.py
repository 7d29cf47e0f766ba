"""The Python scripts of examples/ run as a user runs them (a fresh interpreter, the installed rh_ddp, the checkout
not on the path) and say what their docstrings promise: the template for a new robot plans both methods to
convergence, RH-DDP's worst case no higher than HS-DDP's; the walker's checks print their numbers."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _run(script: str, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-P", str(EXAMPLES / script), *args], cwd=cwd, capture_output=True,
                          text=True, timeout=300)


def test_the_new_robot_template_plans_both_methods_to_convergence(tmp_path):
    done = _run("new_robot.py", cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    found = {m.group(1): m for m in re.finditer(
        r"^(HS-DDP|RH-DDP): (\S+) in \d+ iterations .*worst closed-loop cost ([\d.]+) at d = [-+][\d.]+, lowest base "
        r"height ([\d.]+) m, touchdown held to ([\d.e+-]+) m$", done.stdout, re.M)}
    assert set(found) == {"HS-DDP", "RH-DDP"}, done.stdout
    for m in found.values():
        assert m.group(2) == "converged"
        assert float(m.group(4)) > 0.1  # standing, not fallen (the base stands 0.24 m high)
        assert float(m.group(5)) <= 1e-4  # the touchdown constraint's tolerance
    assert float(found["RH-DDP"].group(3)) <= float(found["HS-DDP"].group(3))
    assert not list(tmp_path.iterdir())  # without --html it writes nothing


def test_the_walker_checks_script_prints_its_checks(tmp_path):
    done = _run("walker_checks.py", cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    errors = [float(e) for e in re.findall(r"^\s+f_[xu]: ([\d.e+-]+)$", done.stdout, re.M)]
    assert errors and max(errors) < 1e-6, done.stdout
    assert "angular momentum about the impacting foot" in done.stdout
