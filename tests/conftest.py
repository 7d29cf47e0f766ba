"""Test configuration: hypothesis runs derandomized (same cases every run) with a budget that keeps CI quick.

``RH_DDP_PROPERTY_EXAMPLES=10000 python -m pytest tests -k property`` runs the long property campaign.
"""

import os

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "rh-ddp",
    derandomize=True,
    database=None,  # the same examples on every machine: no replay of a local example database
    max_examples=int(os.environ.get("RH_DDP_PROPERTY_EXAMPLES", "60")),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    print_blob=True,
)
settings.load_profile("rh-ddp")


@pytest.fixture(params=["compiled", "python"])
def contact_path(request, monkeypatch):
    """A ContactDynamics made in a test that takes this fixture computes its steps and Jacobians on this path: the
    compiled node (rh_ddp.compiled; skipped where it is not in use, which test_compiled_node.py checks in CI) or
    the Python one."""
    from rh_ddp import compiled

    if request.param == "python":
        monkeypatch.setattr(compiled, "_MODULE", None)
    elif not compiled.available():
        pytest.skip(compiled.status())
    return request.param
