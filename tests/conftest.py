"""Test configuration: hypothesis runs derandomized (same cases every run) with a budget that keeps CI quick.

``RH_DDP_PROPERTY_EXAMPLES=10000 python -m pytest tests -k property`` runs the long property campaign.
"""

import os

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
