"""The registered search and motion policies: the built-ins, and plugins by entry point.

As Gymnasium registers environments and Nav2 loads planner plugins, a third-party package
names a factory in its `pyproject.toml`:

    [project.entry-points."sar_viz.search_policies"]
    spiral = "my_package.spiral:make"

and `spiral` then appears wherever a built-in does (`[planner] search = "spiral"`, `--search`,
the GUI's dropdown, sweep axes, the benchmark). The factory is called with a `PolicySetup` and
returns a `SearchPolicy` (or, in `sar_viz.motion_policies`, a `MotionPolicy`). Entry points are
read once, when a name is first looked up; a plugin that fails to import is listed with its
error and refused by name, never imported again in the same process.

A built-in name cannot be taken by a plugin: the plugin is listed as shadowed and not used.
"""

from __future__ import annotations

import importlib
import re
from collections.abc import Callable
from dataclasses import dataclass
from importlib import metadata
from typing import Any, Literal

from sar_viz.planner.policies.protocol import (
    MOTION_GROUP,
    SEARCH_GROUP,
    MotionPolicy,
    PolicyError,
    PolicySetup,
    SearchPolicy,
)

Role = Literal["search", "motion"]
POLICY_NAME = re.compile(r"[a-z][a-z0-9_\-]{0,39}\Z")
"""What a policy's name may be: lower case, digits, `_` and `-`, at most 40 characters (it is
a TOML value, a CLI argument, a dropdown entry and a column of the leaderboard)."""
DEFAULT_SEARCH = "auction"
DEFAULT_MOTION = "mpc"

_BUILTIN_SEARCH: dict[str, str] = {
    "auction": "sar_viz.planner.policies.auction_search:AuctionSearch",
    "greedy": "sar_viz.planner.policies.baselines.greedy:GreedySearch",
    "hungarian": "sar_viz.planner.policies.baselines.hungarian:HungarianSearch",
    "lawnmower": "sar_viz.planner.policies.baselines.lawnmower:LawnmowerSearch",
    "frontier": "sar_viz.planner.policies.baselines.frontier:FrontierSearch",
    "random": "sar_viz.planner.policies.baselines.random_search:RandomSearch",
}
_BUILTIN_MOTION: dict[str, str] = {
    "mpc": "sar_viz.planner.policies.mpc_motion:MPCMotion",
    "direct": "sar_viz.planner.policies.baselines.direct:DirectMotion",
}


@dataclass(frozen=True)
class PolicyInfo:
    """One registered policy."""

    name: str
    role: Role
    target: str
    """`module:attribute` of its factory."""
    origin: str
    """`built-in`, or the distribution that registered it (`my-package 0.1`)."""
    problem: str | None = None
    """Why it cannot be used (failed to import, shadowed, a bad name), else None."""

    @property
    def builtin(self) -> bool:
        return self.origin == "built-in"

    def description(self) -> str:
        """The first line of the factory's docstring (its `description` attribute wins)."""
        if self.problem is not None:
            return self.problem
        try:
            factory = _load(self)
        except PolicyError as exc:
            return str(exc)
        text = getattr(factory, "description", None) or (factory.__doc__ or "").strip()
        first = str(text).strip().splitlines()
        return first[0] if first else "(no description)"


_loaded: dict[tuple[Role, str], Callable[..., Any]] = {}
_failed: dict[tuple[Role, str], str] = {}
_plugins: dict[Role, list[PolicyInfo]] | None = None


def _entry_points(group: str) -> list[metadata.EntryPoint]:
    return list(metadata.entry_points(group=group))


def _scan_plugins() -> dict[Role, list[PolicyInfo]]:
    global _plugins
    if _plugins is None:
        found: dict[Role, list[PolicyInfo]] = {"search": [], "motion": []}
        roles: tuple[tuple[Role, str, dict[str, str]], ...] = (
            ("search", SEARCH_GROUP, _BUILTIN_SEARCH), ("motion", MOTION_GROUP, _BUILTIN_MOTION))
        for role, group, builtins in roles:
            seen: set[str] = set()
            for ep in sorted(_entry_points(group), key=lambda e: e.name):
                dist = ep.dist
                origin = (f"{dist.metadata['Name']} {dist.version}" if dist is not None
                          else "an entry point")
                problem = None
                if not POLICY_NAME.match(ep.name):
                    problem = (f"not usable: the name {ep.name[:60]!r} is not lower case letters, "
                               "digits, _ and - (at most 40)")
                elif ep.name in builtins:
                    problem = f"not usable: shadowed by the built-in {role} policy {ep.name!r}"
                elif ep.name in seen:
                    problem = f"not usable: {ep.name!r} is registered twice"
                seen.add(ep.name)
                found[role].append(PolicyInfo(ep.name, role, ep.value, origin, problem))
        _plugins = found
    return _plugins


def refresh() -> None:
    """Read the entry points again (after installing a plugin into a running interpreter)."""
    global _plugins
    _plugins = None
    _failed.clear()
    importlib.invalidate_caches()


def policies(role: Role) -> tuple[PolicyInfo, ...]:
    """Every registered policy of a role: the built-ins in their order, then the plugins by
    name."""
    builtins = _BUILTIN_SEARCH if role == "search" else _BUILTIN_MOTION
    infos = [PolicyInfo(n, role, t, "built-in") for n, t in builtins.items()]
    return (*infos, *_scan_plugins()[role])


def names(role: Role) -> tuple[str, ...]:
    """The names of the usable policies of a role (what a scenario, flag or dropdown accepts)."""
    return tuple(p.name for p in policies(role) if p.problem is None)


def info(role: Role, name: str) -> PolicyInfo:
    """The policy of that role and name; PolicyError naming the choices otherwise."""
    for p in policies(role):
        if p.name == name:
            if p.problem is not None:
                raise PolicyError(f"{role} policy {name!r} ({p.origin}): {p.problem}")
            return p
    shown = name if len(name) <= 60 else name[:57] + "..."
    raise PolicyError(f"unknown {role} policy {shown!r} (expected one of "
                      f"{', '.join(names(role))})")


def _load(p: PolicyInfo) -> Callable[..., Any]:
    key = (p.role, p.name)
    if key in _loaded:
        return _loaded[key]
    if key in _failed:
        raise PolicyError(_failed[key])
    module, _, attr = p.target.partition(":")
    try:
        obj: Any = importlib.import_module(module)
        for part in attr.split("."):
            obj = getattr(obj, part)
    except Exception as exc:  # a plugin's import may raise anything
        message = (f"{p.role} policy {p.name!r} ({p.origin}): cannot load {p.target}: "
                   f"{type(exc).__name__}: {str(exc)[:200]}")
        _failed[key] = message
        raise PolicyError(message) from None
    if not callable(obj):
        message = f"{p.role} policy {p.name!r} ({p.origin}): {p.target} is not callable"
        _failed[key] = message
        raise PolicyError(message)
    _loaded[key] = obj
    loaded: Callable[..., Any] = obj
    return loaded


def make_search(name: str, setup: PolicySetup) -> SearchPolicy:
    """A new search policy of that name; PolicyError naming it if it cannot be made."""
    p = info("search", name)
    policy = _make(p, setup)
    if not callable(getattr(policy, "choose", None)) or not callable(
            getattr(policy, "reset", None)):
        raise PolicyError(f"search policy {name!r} ({p.origin}): its factory returned "
                          f"{type(policy).__name__}, which has no choose() and reset()")
    return policy  # type: ignore[no-any-return]


def make_motion(name: str, setup: PolicySetup) -> MotionPolicy:
    """A new motion policy of that name; PolicyError naming it if it cannot be made."""
    p = info("motion", name)
    policy = _make(p, setup)
    if not all(callable(getattr(policy, m, None)) for m in ("solve", "reset", "close")):
        raise PolicyError(f"motion policy {name!r} ({p.origin}): its factory returned "
                          f"{type(policy).__name__}, which has no solve(), reset() and close()")
    return policy  # type: ignore[no-any-return]


def _make(p: PolicyInfo, setup: PolicySetup) -> Any:
    factory = _load(p)
    try:
        return factory(setup)
    except Exception as exc:  # a plugin's constructor may raise anything
        raise PolicyError(f"{p.role} policy {p.name!r} ({p.origin}): could not be made: "
                          f"{type(exc).__name__}: {str(exc)[:200]}") from None
