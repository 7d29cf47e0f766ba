"""The result file of an event-triggered plan (``rh-ddp plan`` of a config with ``[contacts] ground_offset``): each
method's :class:`~rh_ddp.events.policy.BranchedEventPolicy`, the config that reproduces it and the report, in one
``.npz`` of the layout :mod:`rh_ddp.io` uses (no pickles, the same format version, written through
:mod:`rh_ddp.outputs`: atomic, an existing file kept unless ``force``).

Members: ``format_version``, ``metadata_json`` (``kind`` :data:`EVENT_PLAN_KIND`, the config, the report),
``event_methods_json`` (``{"methods": [...]}``, the methods in order) and, under each method's prefix
(``nominal.``, ``rh_terrain.``), the planned ``grounds`` (S,) strictly increasing, the flight law ``pre_xs``
(N⁻, nx), ``pre_us`` (N⁻, nu), ``pre_Ks`` (N⁻, nu, nx) and the stance laws ``post_xs`` (S, N⁺, nx), ``post_us``
(S, N⁺, nu), ``post_Ks`` (S, N⁺, nu, nx), all float64.

:func:`load_event_plans` trusts nothing: every member is read through :func:`rh_ddp.io.result_members` (its
``.npy`` header checked before it is allocated: dtype, rank, the bytes it holds), then the shapes against each
other, the numbers finite and the grounds increasing; :func:`check_matches_landing` checks the policies against the
landing the stored config builds now. Any failure is a :class:`~rh_ddp.outputs.ResultFileError` with one sentence
naming the file and the member.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..io import FLOAT, FORMAT_VERSION, STR, result_members
from ..outputs import ResultFileError, write_atomically
from .policy import BranchedEventPolicy, FeedbackLaw

#: ``metadata["kind"]`` of an event-triggered plan's result file.
EVENT_PLAN_KIND = "rh-ddp plan (event-triggered)"
#: The member naming the methods; its presence marks an event-triggered plan's file.
METHODS_MEMBER = "event_methods_json"
#: Each method's members: (name, rank).
_POLICY_MEMBERS = (("grounds", 1), ("pre_xs", 2), ("pre_us", 2), ("pre_Ks", 3), ("post_xs", 3), ("post_us", 3),
                   ("post_Ks", 4))


def prefix(method: str) -> str:
    """The prefix of a method's members ("rh-terrain" -> "rh_terrain.")."""
    return method.replace("-", "_") + "."


def policy_arrays(policy: BranchedEventPolicy, method: str) -> dict[str, np.ndarray]:
    """The members that store ``policy`` under ``method``'s prefix."""
    p = prefix(method)
    arrays = {"grounds": policy.grounds, "pre_xs": policy.pre.xs, "pre_us": policy.pre.us, "pre_Ks": policy.pre.Ks,
              "post_xs": np.stack([law.xs for law in policy.posts]),
              "post_us": np.stack([law.us for law in policy.posts]),
              "post_Ks": np.stack([law.Ks for law in policy.posts])}
    return {p + k: np.asarray(v, dtype=np.float64) for k, v in arrays.items()}


def save_event_plans(path, policies: dict[str, BranchedEventPolicy], metadata: dict, force: bool = False,
                     outputs=None) -> Path:
    """Write the policies (and JSON-ready ``metadata``, its ``kind`` set here) to ``path``, atomically; staged in
    ``outputs`` (a :class:`rh_ddp.outputs.StagedOutputs`) if given."""
    arrays = {}
    for method, policy in policies.items():
        arrays.update(policy_arrays(policy, method))
    arrays["metadata_json"] = np.asarray(json.dumps(dict(metadata, kind=EVENT_PLAN_KIND), sort_keys=True,
                                                    allow_nan=False))
    arrays[METHODS_MEMBER] = np.asarray(json.dumps({"methods": list(policies)}))
    arrays["format_version"] = np.asarray(FORMAT_VERSION)

    def write(f):
        np.savez(f, **arrays)

    if outputs is not None:
        return outputs.add(path, write, force=force, what="result file")
    return write_atomically(path, write, force=force, what="result file")


def is_event_plan_file(path) -> bool:
    """Whether ``path`` is a readable result file that holds event-triggered plans (its other members unchecked)."""
    try:
        with result_members(path) as members:
            return members.has(METHODS_MEMBER)
    except ResultFileError:
        return False


def load_event_plans(path) -> tuple[dict[str, BranchedEventPolicy], dict]:
    """({method: policy}, metadata) from a file :func:`save_event_plans` wrote; ResultFileError (one sentence naming
    the member) if it is missing, damaged, truncated or not an event-triggered plan's file."""
    path = Path(path)
    with result_members(path) as members:
        if not members.has(METHODS_MEMBER):
            raise ResultFileError(f"{path} is an rh-ddp result file but not one of an event-triggered plan (it has no "
                                  f"member {METHODS_MEMBER}).")
        methods = _json(members, METHODS_MEMBER, path).get("methods")
        if not (isinstance(methods, list) and methods and all(isinstance(m, str) for m in methods)
                and len({prefix(m) for m in methods}) == len(methods)):
            raise ResultFileError(f"{path}: member {METHODS_MEMBER} does not name a non-empty list of distinct "
                                  f"methods.")
        metadata = _json(members, "metadata_json", path)
        if metadata.get("kind") != EVENT_PLAN_KIND:
            raise ResultFileError(f"{path}: member metadata_json is not that of an event-triggered plan (kind "
                                  f"{metadata.get('kind')!r}).")
        policies = {m: _read_policy(members, m, path) for m in methods}
    return policies, metadata


def _json(members, name: str, path: Path) -> dict:
    try:
        value = json.loads(str(members.get(name, STR, 0)))
    except (ValueError, RecursionError) as exc:
        raise ResultFileError(f"{path}: member {name} is not valid JSON ({str(exc).splitlines()[0]}).") from None
    if not isinstance(value, dict):
        raise ResultFileError(f"{path}: member {name} holds a JSON {type(value).__name__} where an object is "
                              f"expected.")
    return value


def _read_policy(members, method: str, path: Path) -> BranchedEventPolicy:
    p = prefix(method)
    a = {name: members.get(p + name, FLOAT, ndim) for name, ndim in _POLICY_MEMBERS}
    # each dimension from the member that defines it: S grounds, T and nx the flight references, nu the flight
    # feed-forwards, P the stance feed-forwards
    dims = {"S": (len(a["grounds"]), "grounds"), "T": (a["pre_xs"].shape[0], "pre_xs"),
            "nx": (a["pre_xs"].shape[1], "pre_xs"), "nu": (a["pre_us"].shape[1], "pre_us"),
            "P": (a["post_us"].shape[1], "post_us")}
    expected = {"pre_us": ("T", "nu"), "pre_Ks": ("T", "nu", "nx"), "post_xs": ("S", "P", "nx"),
                "post_us": ("S", "P", "nu"), "post_Ks": ("S", "P", "nu", "nx")}
    for name, axes in expected.items():
        shape = tuple(dims[d][0] for d in axes)
        if a[name].shape != shape:
            sources = sorted({p + dims[d][1] for d in axes} - {p + name})
            raise ResultFileError(f"{path}: member {p}{name} has shape {a[name].shape}, which does not agree with "
                                  f"{' and '.join(sources)} (they make it {shape}): a damaged file.")
    S, T, P = dims["S"][0], dims["T"][0], dims["P"][0]
    for name, array in a.items():
        if not np.all(np.isfinite(array)):
            raise ResultFileError(f"{path}: member {p}{name} holds a non-finite number: a damaged file.")
    if S == 0 or T == 0 or P == 0 or np.any(np.diff(a["grounds"]) <= 0):
        raise ResultFileError(f"{path}: member {p}grounds must hold at least one ground, strictly increasing, got "
                              f"{a['grounds'].tolist()}: a damaged file.")
    pre = FeedbackLaw(a["pre_xs"], a["pre_us"], a["pre_Ks"])
    posts = [FeedbackLaw(a["post_xs"][s], a["post_us"][s], a["post_Ks"][s]) for s in range(S)]
    return BranchedEventPolicy(a["grounds"], pre, posts)


def check_matches_landing(path, policies: dict[str, BranchedEventPolicy], landing) -> None:
    """Each stored policy against the landing the stored config builds now: its flight and stance periods, state
    and control sizes; ResultFileError naming the method otherwise."""
    p = landing.problem
    for method, policy in policies.items():
        got = (policy.pre.steps, policy.posts[0].steps, policy.pre.xs.shape[1], policy.pre.us.shape[1])
        want = (p.pre_steps, p.post_steps, p.nx, p.nu)
        if got != want:
            raise ResultFileError(f"{path}: the {method} policy has {got[0]} flight and {got[1]} stance periods, "
                                  f"nx = {got[2]}, nu = {got[3]}, but its stored config builds {want[0]}, {want[1]}, "
                                  f"nx = {want[2]}, nu = {want[3]} (a damaged file, or another rh-ddp's).")
