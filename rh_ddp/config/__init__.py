"""TOML configs for ``rh-ddp plan``: read section by section, checked key by key, built into the hybrid problems
and the solver options.

A config describes one robust planning task: the robot, its contacts before and after one uncertain impact, the
disturbance box D on the post-impact velocity, the timing, the initial state, the costs, the solver options, how
the plans are evaluated and when a rollout counts as a fall. :func:`load_config` reads a file and returns a
:class:`PlanConfig` holding the robust problem (D the box), HS-DDP's problem (D = {0}), the options of both solves,
the warm start and the fall rule. Every mistake raises an :class:`~rh_ddp.errors.RhDdpError` whose message is one
sentence starting with the config file's name: an unknown key names the key and the known ones; a wrong type,
length or range says what was expected. Nothing is solved here.

The keys are the fields of the sections' dataclasses (:mod:`rh_ddp.config.sections`) and docs/config.md's tables
document them (a test keeps the two equal). The modules, one concern each:

- :mod:`~rh_ddp.config.values`: reading one TOML table, and the limits (:data:`MAX_DT` 0.1 s: an explicit Euler
  step of a multibody model longer than that outlasts its joints' and contacts' time scales; world positions
  within :data:`MAX_DISTANCE` = 1 km of the origin; velocities and offset disturbances at most :data:`MAX_SPEED` =
  1000 m/s or rad/s; a scale nominal + d at most :data:`MAX_SCALE` = 10; weights at most :data:`MAX_WEIGHT` =
  1e12, a weight w making an error of 1/√w cost 1; a contact frame on the ground within :data:`GROUND_TOL` = 1 cm
  of ``[contacts] ground_height`` at x0);
- :mod:`~rh_ddp.config.sections`: one frozen dataclass per section, its keys' types, ranges and defaults;
- :mod:`~rh_ddp.config.build`: what depends on the robot model (names, lengths, the weights' blocks, the
  configurations' unit quaternions: :mod:`~rh_ddp.config.model_checks`; ``[limits]``:
  :mod:`~rh_ddp.config.limits`), the memory the solves need (:mod:`~rh_ddp.config.preflight`, before anything is
  built), then :func:`rh_ddp.legged.legged_problem`;
- :mod:`~rh_ddp.config.builtin`: ``[robot] builtin = "two_link_walker"``, the form of earlier versions, which the
  robot module turns into an ordinary config (``examples/two_link_walker.toml`` is that config written out).
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from ..errors import RhDdpError
from .bounds import MAX_BYTES as MAX_CONFIG_BYTES, check_config_bounds
from .build import PlanConfig, build
from .builtin import read_builtin
from .sections import SECTIONS, RobotSection
from .values import (DEFAULT_GRID, DEFAULT_PD_GAINS, MAX_DISTANCE, MAX_DT, MAX_SCALE, MAX_SPEED, MAX_WEIGHT,
                     UNIT_NORM_TOL, ConfigError, check_known_sections)

__all__ = ["ConfigError", "PlanConfig", "load_config", "parse_config", "read_config_text", "DEFAULT_GRID",
           "DEFAULT_PD_GAINS", "MAX_DISTANCE", "MAX_DT", "MAX_SCALE", "MAX_SPEED", "MAX_WEIGHT", "UNIT_NORM_TOL"]


def read_config_text(path) -> str:
    """The text of a config file, or ConfigError (missing, a folder, not UTF-8, beyond the bounds of
    :mod:`rh_ddp.config.bounds`: too large, nested too deep, a key too long or of too many parts)."""
    path = Path(path)
    if not path.exists():
        raise ConfigError(f"the config file {path} does not exist.")
    if not path.is_file():
        raise ConfigError(f"the config path {path} is not a file.")
    try:
        size = path.stat().st_size
        if size > MAX_CONFIG_BYTES:  # (before reading it: a config is never that large)
            raise ConfigError(f"the config file {path} is {size} bytes, more than the {MAX_CONFIG_BYTES} a config "
                              f"may have.")
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ConfigError(f"the config file {path} is not UTF-8 text.") from None
    except OSError as exc:
        raise ConfigError(f"the config file {path} cannot be read ({exc.strerror}).") from None
    check_config_bounds(text, f"the config file {path}")
    return text


def load_config(path) -> PlanConfig:
    """Read, validate and build the config at ``path`` (relative paths in it are relative to its folder)."""
    path = Path(path)
    return parse_config(read_config_text(path), base_dir=path.resolve().parent, source=str(path))


def stored_config(metadata: dict, result_path) -> PlanConfig:
    """The config a result file's metadata holds (``metadata["config"]``: its text and folder), built as
    :func:`parse_config` builds it; :class:`rh_ddp.outputs.ResultFileError` in one sentence when the file holds none."""
    from ..outputs import ResultFileError

    stored = metadata.get("config", {})
    if not (isinstance(stored, dict) and isinstance(stored.get("text"), str)
            and isinstance(stored.get("dir", "."), str)):
        raise ResultFileError(f"{result_path} does not hold the config it was planned from (member metadata_json has "
                              f"no config text and folder).")
    return parse_config(stored["text"], base_dir=stored.get("dir", "."), source=f"the config stored in {result_path}")


def parse_config(text: str, base_dir=".", source: str = "<config>") -> PlanConfig:
    """Validate and build a config from its TOML ``text``; ``base_dir`` resolves relative paths."""
    check_config_bounds(text, source)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source} is not valid TOML ({exc}).") from None
    except ValueError as exc:  # an integer of more digits than Python converts (sys.get_int_max_str_digits)
        raise ConfigError(f"{source} cannot be read: {str(exc).split(';')[0]}.") from None
    base_dir = Path(base_dir)
    try:
        if "robot" not in doc:
            raise ConfigError(f"{source}: the [robot] section is required (name, urdf or builtin).")
        robot, table = RobotSection.read(doc, source)
        if robot.builtin is not None:
            builtin = read_builtin(robot, table, doc, source)
            return build(builtin.document, text, base_dir, source, label=builtin.label, implied=builtin.implied,
                         fixed=builtin.fixed)
        check_known_sections(doc, tuple(cls.TITLE for cls in SECTIONS), source, "a URDF or example-robot-data robot")
        return build(doc, text, base_dir, source)
    except ConfigError:
        raise
    except RhDdpError as exc:
        raise _prefixed(exc, source) from None


def _prefixed(exc: RhDdpError, source: str) -> RhDdpError:
    """The same error, its one sentence prefixed with the config file's name (so the user knows which input)."""
    try:
        return type(exc)(f"{source}: {exc}")
    except TypeError:  # an error class with another constructor
        return ConfigError(f"{source}: {exc}")
