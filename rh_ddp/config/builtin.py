"""``[robot] builtin = NAME``: the form configs of earlier versions used for the robots rh-ddp ships, read by the
robot module NAME names (``rh_ddp.robots.BUILTIN_CONFIGS``), which turns it into an ordinary config document.

Nothing here knows a particular robot: a builtin's keys, defaults and checks are its module's, and what it returns
is built like any other config (:func:`rh_ddp.config.build.build`).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from .sections import RobotSection
from .values import Table


@dataclass(frozen=True)
class BuiltinConfig:
    """What a robot module makes of a builtin config: an ordinary config ``document`` (the parsed-TOML form of the
    same task), the robot's ``label`` in reports, the (section, key) pairs it filled in for the file
    (``implied``: their messages say "(the default)") and those the file may not change (``fixed``: a refusal does
    not suggest them)."""

    document: dict
    label: str
    implied: frozenset = frozenset()
    fixed: frozenset = frozenset()


def builtin_names() -> tuple[str, ...]:
    from .. import robots

    return tuple(robots.BUILTIN_CONFIGS)


def read_builtin(robot: RobotSection, table: Table, doc: dict, source: str) -> BuiltinConfig:
    """The ordinary config of a builtin one: ``BUILTIN_CONFIGS[name]``'s ``builtin_config(table, doc, source)``."""
    name = table.string("builtin", choices=builtin_names())
    from .. import robots

    module = importlib.import_module(f"{robots.__name__}.{robots.BUILTIN_CONFIGS[name]}")
    return module.builtin_config(table, doc, source)
