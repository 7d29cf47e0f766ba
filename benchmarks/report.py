"""How a benchmark's ``main`` ends: its table on stdout and, with ``--json PATH``, its results as JSON there."""

from __future__ import annotations

import json


def report(table: str, results, json_path: str | None) -> int:
    """Print ``table``; write ``results`` to ``json_path`` when given. The exit status, 0."""
    print(table)
    if json_path:
        with open(json_path, "w") as fh:
            json.dump(results, fh, indent=2)
    return 0
