"""Planning the mission in the browser: the edit state, ray casting, validation glue.

Nothing here imports viser: the `panel.Editor` draws this state and turns clicks and widgets into
the edit commands of `app.commands`; the tick thread applies them (`Editor.handle`), so the one
edit state on the server is what every browser sees, and two browsers editing at once take turns.

- `EditState` holds what a scenario file says about where things are: the robots' start poses,
  the subjects (where they hide, or drawn near a belief point), the belief points, the wind
  zones and R, each under a stable key (`robot:3`); the rest of the scenario is kept as it was.
- `ray_hit_heightfield` intersects a click's ray with the terrain estimate (the GP-mean height
  field the scene draws): march along the ray inside the map, then bisect the first crossing.
- `validated` builds the edited scenario through the scenario loader itself: the scenario is
  written as TOML (`scenario_to_toml`, what `Save scenario` downloads), parsed and checked by
  `scenario_from_dict`, so an invalid edit gets exactly the message `sar-viz check` would print
  for the saved file, and what runs is what the file says.
- `scenario_from_upload` checks an uploaded file the same way (size, UTF-8, TOML, the loader),
  from its bytes: nothing is read from or written to disk by name.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from sar_viz.app.commands import (
    EDIT_COMMANDS,
    ApplyEdits,
    DeleteSelected,
    DiscardEdits,
    EditClick,
    EditCommand,
    EditProps,
    MoveItem,
    OpenScenario,
    PlaceProps,
    SaveScenario,
    SetEditMode,
    SetLiveWind,
    UploadRefused,
)
from sar_viz.config import (
    ROBOT_KINDS,
    BeliefPointConfig,
    RobotConfig,
    Scenario,
    SubjectConfig,
    WindZoneConfig,
)
from sar_viz.grids import bilinear
from sar_viz.scenario import ScenarioError, scenario_from_dict, scenario_to_toml
from sar_viz.simulator.world import draw_belief_points, draw_subject_positions

FloatArray = NDArray[np.float64]

PlaceKind = Literal["subject", "belief point", "wind zone", "robot start", "R"]
PLACE_KINDS: tuple[PlaceKind, ...] = ("subject", "belief point", "wind zone", "robot start", "R")
"""What a click on the terrain places (the `Place` dropdown)."""
EDITED_SOURCE = "edited scenario"
"""`source` of a scenario built from edits: the loader's messages start with it."""
MAX_UPLOAD_BYTES = 256 * 1024
"""Largest scenario file `Open scenario` takes (the guard refuses larger uploads earlier)."""
PICK_RADIUS_M = 0.6
"""A click whose ray passes this close to an item (on a 20 m map; it grows with the map like
the scene's symbols) selects the item instead of placing a new one [m]."""
RAY_STEPS_PER_CELL = 2
"""Ray-marching samples per grid cell: a crossing cannot hide between two samples unless the
surface folds within half a cell (the GP mean is smooth over its lengthscale, 1.75 m)."""
BISECTIONS = 50
SAVE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,95}\.toml")
"""A file name `Save scenario` may write on the server: a bare name in the working directory."""


class EditError(ValueError):
    """An edit that cannot be made (one line, shown in the Edit folder)."""


# ---------------------------------------------------------------------------------------------
# Ray casting onto the terrain estimate


def ray_hit_heightfield(origin: Sequence[float], direction: Sequence[float], xs: FloatArray,
                        ys: FloatArray, z: FloatArray) -> FloatArray | None:
    """Where the ray `origin + t direction` (t >= 0) first meets the height field z(x, y)
    (`grids.bilinear` over the uniform grid `xs` x `ys`, `z` of shape (len(ys), len(xs))), or
    None when it misses it (passes beside the map, above the highest point, or points away).

    The ray is clipped to the grid's box and to the field's height range (slab method), sampled
    `RAY_STEPS_PER_CELL` times a cell, and the first sign change of ray height minus surface
    height is bisected. A ray that starts below the surface hits where it first comes out
    above it is never reported: only a downward crossing (from above) counts.
    """
    o = np.asarray(origin, dtype=np.float64).reshape(3)
    d = np.asarray(direction, dtype=np.float64).reshape(3)
    xs = np.asarray(xs, dtype=np.float64)
    ys = np.asarray(ys, dtype=np.float64)
    z = np.asarray(z, dtype=np.float64)
    if len(xs) < 2 or len(ys) < 2 or z.shape != (len(ys), len(xs)):
        return None
    if not (np.all(np.isfinite(o)) and np.all(np.isfinite(d)) and np.all(np.isfinite(z))):
        return None
    norm = float(np.linalg.norm(d))
    if not norm > 0.0 or not math.isfinite(norm):
        return None
    d = d / norm
    # The box around the height field, 1 m higher and lower: a far origin (a camera 1e15 m
    # away) loses that much precision in o + t d, so the ray is clipped to the box, moved to
    # where it enters it, and clipped again from there with numbers of the map's size.
    lo = np.array([xs[0], ys[0], float(z.min()) - 1.0])
    hi = np.array([xs[-1], ys[-1], float(z.max()) + 1.0])
    clipped = _clip_to_box(o, d, lo, hi)
    if clipped is None:
        return None
    o = o + clipped[0] * d
    clipped = _clip_to_box(o, d, lo - 1e-9, hi + 1e-9)
    if clipped is None:
        return None
    t0, t1 = clipped
    cell = min(float(np.min(np.diff(xs))), float(np.min(np.diff(ys))))
    horizontal = math.hypot(d[0], d[1])
    # A step moves at most half a cell sideways; a (nearly) vertical ray needs only two samples.
    step = cell / RAY_STEPS_PER_CELL / max(horizontal, 1e-9)
    n = int(min(max(2, math.ceil((t1 - t0) / step) + 1), 200_000))
    ts = np.linspace(t0, t1, n)
    pts = o + ts[:, None] * d
    gap = pts[:, 2] - bilinear(xs, ys, z, pts[:, :2])
    above = gap > 0.0
    down = np.nonzero(above[:-1] & ~above[1:])[0]
    if not len(down):
        return None
    a, b = float(ts[down[0]]), float(ts[down[0] + 1])
    for _ in range(BISECTIONS):
        mid = 0.5 * (a + b)
        p = o + mid * d
        g = p[2] - float(bilinear(xs, ys, z, p[None, :2])[0])
        if g > 0.0:
            a = mid
        else:
            b = mid
    hit: FloatArray = o + b * d
    return hit


def _clip_to_box(o: FloatArray, d: FloatArray, lo: FloatArray, hi: FloatArray
                 ) -> tuple[float, float] | None:
    """The ray's parameter interval [t0, t1] (t >= 0) inside the box (slab method)."""
    t0, t1 = 0.0, math.inf
    for k in range(3):
        if abs(d[k]) < 1e-15:
            if not lo[k] <= o[k] <= hi[k]:
                return None
            continue
        a, b = (lo[k] - o[k]) / d[k], (hi[k] - o[k]) / d[k]
        t0, t1 = max(t0, min(a, b)), min(t1, max(a, b))
    if not t0 <= t1 or not math.isfinite(t1):
        return None
    return t0, t1


def ray_point_distance(origin: Sequence[float], direction: Sequence[float],
                       points: FloatArray) -> FloatArray:
    """Distance from each point (M, 3) to the ray (behind the origin: to the origin)."""
    o = np.asarray(origin, dtype=np.float64).reshape(3)
    d = np.asarray(direction, dtype=np.float64).reshape(3)
    d = d / max(float(np.linalg.norm(d)), 1e-300)
    rel = np.asarray(points, dtype=np.float64).reshape(-1, 3) - o
    t = np.maximum(rel @ d, 0.0)
    out: FloatArray = np.linalg.norm(rel - t[:, None] * d, axis=1)
    return out


# ---------------------------------------------------------------------------------------------
# The edit state


@dataclass(frozen=True)
class ItemView:
    """One item as it is drawn."""

    key: str
    """Stable key (`robot:3`, `subject:1`, `belief:0`, `wind:2`, `rescue`)."""
    kind: PlaceKind
    xy: tuple[float, float]
    """Where it is [m] (a subject without a position: where it will be drawn)."""
    label: str
    radius_m: float = 0.0
    """Belief confidence radius or wind radius [m] (0: none)."""
    heading_rad: float = 0.0
    robot_kind: str = ""
    drawn: bool = False
    """A subject whose position is drawn near a belief point, or a belief point drawn from
    the seed: shown where this seed puts it."""


def _finite_pair(xy: Sequence[float]) -> tuple[float, float]:
    x, y = float(xy[0]), float(xy[1])
    if not (math.isfinite(x) and math.isfinite(y)):
        raise EditError(f"({x}, {y}) is not a point")
    return x, y


class EditState:
    """The positions of a scenario being edited; everything else stays as in `base`."""

    def __init__(self, base: Scenario, seed: int) -> None:
        self.base = base
        self.seed = int(seed)
        self._next = 0
        self.robots: dict[str, RobotConfig] = {self._key("robot"): r for r in base.robots}
        self.subjects: dict[str, SubjectConfig] = {self._key("subject"): s
                                                   for s in base.subjects}
        self.belief_points: dict[str, BeliefPointConfig] = {
            self._key("belief"): p for p in base.belief.points}
        self.belief_drawn = not base.belief.points
        """The belief points are drawn from the seed (`belief.n_random_points`)."""
        self.wind_zones: dict[str, WindZoneConfig] = {
            self._key("wind"): z for z in base.environment.wind_zones}
        self.rescue_xy_m: tuple[float, float] = base.map.rescue_xy_m

    def _key(self, prefix: str) -> str:
        self._next += 1
        return f"{prefix}:{self._next}"

    # -- the scenario -------------------------------------------------------------------------

    def to_scenario(self) -> Scenario:
        """The edited scenario (not yet checked: see `validated`), with the running seed: what
        a saved file says is the mission the browser showed."""
        b = self.base
        belief = b.belief if self.belief_drawn else replace(
            b.belief, points=tuple(self.belief_points.values()))
        return replace(
            b, seed=self.seed,
            robots=tuple(self.robots.values()), subjects=tuple(self.subjects.values()),
            belief=belief,
            environment=replace(b.environment, wind_zones=tuple(self.wind_zones.values())),
            map=replace(b.map, rescue_xy_m=self.rescue_xy_m))

    @property
    def changed(self) -> bool:
        """Something differs from the running scenario (run with this seed)."""
        return self.to_scenario() != replace(self.base, seed=self.seed)

    def drawn_belief_points(self) -> tuple[BeliefPointConfig, ...]:
        """The belief points the mission will use (drawn from the seed when not explicit)."""
        rng = np.random.default_rng(self.seed)
        return draw_belief_points(self.to_scenario(), rng)

    def subject_positions(self) -> dict[str, tuple[float, float] | None]:
        """Where each subject will hide, by key: explicit, or drawn as `Mission.reset` draws it
        (the same generator, the same order: belief points, then the subjects); None when it
        cannot be drawn (its `near_belief` names no belief point)."""
        sc = self.to_scenario()
        rng = np.random.default_rng(self.seed)
        points = draw_belief_points(sc, rng)
        try:
            xy = draw_subject_positions(sc, points, rng)
        except ValueError:
            return {k: s.position_m for k, s in self.subjects.items()}
        return {k: (float(p[0]), float(p[1])) for k, p in zip(self.subjects, xy, strict=True)}

    def items(self) -> list[ItemView]:
        out: list[ItemView] = []
        for key, r in self.robots.items():
            out.append(ItemView(key, "robot start", (r.start[0], r.start[1]), r.id,
                                heading_rad=r.start[2], robot_kind=r.kind))
        hide = self.subject_positions()
        for key, s in self.subjects.items():
            xy = hide.get(key)
            if xy is not None:
                out.append(ItemView(key, "subject", xy, s.id if s.position_m is not None
                                    else f"{s.id} (drawn near belief point {s.near_belief})",
                                    drawn=s.position_m is None))
        if self.belief_drawn:
            for i, p in enumerate(self.drawn_belief_points()):
                out.append(ItemView(f"drawn-belief:{i}", "belief point", p.position_m,
                                    f"belief {i} (drawn)", radius_m=p.confidence_m, drawn=True))
        else:
            for i, (key, p) in enumerate(self.belief_points.items()):
                out.append(ItemView(key, "belief point", p.position_m, f"belief {i}",
                                    radius_m=p.confidence_m))
        for key, z in self.wind_zones.items():
            out.append(ItemView(key, "wind zone", z.center_m, "wind (O_E1)", radius_m=z.radius_m))
        out.append(ItemView("rescue", "R", self.rescue_xy_m, "R (safe)"))
        return out

    def item(self, key: str) -> ItemView | None:
        return next((i for i in self.items() if i.key == key), None)

    def props_of(self, key: str, props: PlaceProps) -> PlaceProps:
        """`props` with the selected item's own properties."""
        if key in self.robots:
            r = self.robots[key]
            return replace(props, robot_id=r.id, robot_kind=r.kind,
                           heading_deg=math.degrees(r.start[2]))
        if key in self.subjects:
            s = self.subjects[key]
            return replace(props, subject_id=s.id, formula=s.formula)
        if key in self.belief_points:
            return replace(props, confidence_m=self.belief_points[key].confidence_m)
        if key in self.wind_zones:
            return replace(props, wind_radius_m=self.wind_zones[key].radius_m)
        return props

    # -- edits ----------------------------------------------------------------------------------

    @staticmethod
    def _unique(wanted: str, taken: set[str], prefix: str, first: int) -> str:
        """`wanted`, or the first `<prefix><n>` (n >= first) nobody has when it is taken."""
        if wanted and wanted not in taken:
            return wanted
        n = first
        while f"{prefix}{n}" in taken:
            n += 1
        return f"{prefix}{n}"

    def _materialize_belief(self) -> None:
        """Drawn belief points become explicit ones, where this seed put them (editing one of
        them, or adding one, must not move the others)."""
        if self.belief_drawn:
            self.belief_points = {self._key("belief"): p for p in self.drawn_belief_points()}
            self.belief_drawn = False

    def place(self, kind: str, xy: Sequence[float], props: PlaceProps) -> str:
        """Place a new item of `kind` at `xy` (R moves); returns its key."""
        x, y = _finite_pair(xy)
        if kind == "subject":
            sid = self._unique(props.subject_id.strip(),
                               {s.id for s in self.subjects.values()}, "S", 1)
            key = self._key("subject")
            self.subjects[key] = SubjectConfig(sid, props.formula, (x, y))
            return key
        if kind == "belief point":
            self._materialize_belief()
            key = self._key("belief")
            self.belief_points[key] = BeliefPointConfig((x, y), float(props.confidence_m))
            return key
        if kind == "wind zone":
            key = self._key("wind")
            self.wind_zones[key] = WindZoneConfig((x, y), float(props.wind_radius_m))
            return key
        if kind == "robot start":
            robot_kind = props.robot_kind if props.robot_kind in ROBOT_KINDS else "biped"
            prefix = "quad_" if robot_kind == "quadrotor" else "biped_"
            rid = self._unique(props.robot_id.strip(), {r.id for r in self.robots.values()},
                               prefix, 0)
            key = self._key("robot")
            self.robots[key] = RobotConfig(rid, robot_kind,  # type: ignore[arg-type]
                                           (x, y, math.radians(float(props.heading_deg))))
            return key
        if kind == "R":
            self.rescue_xy_m = (x, y)
            return "rescue"
        raise EditError(f"{str(kind)[:40]!r} is not something to place "
                        f"(one of {', '.join(PLACE_KINDS)})")

    def move(self, key: str, xy: Sequence[float]) -> None:
        x, y = _finite_pair(xy)
        if key in self.robots:
            r = self.robots[key]
            self.robots[key] = replace(r, start=(x, y, r.start[2]))
        elif key in self.subjects:
            self.subjects[key] = replace(self.subjects[key], position_m=(x, y))
        elif key.startswith("drawn-belief:") and self.belief_drawn:
            index = int(key.split(":")[1])
            self._materialize_belief()
            key = list(self.belief_points)[index]
            self.move(key, (x, y))
        elif key in self.belief_points:
            self.belief_points[key] = replace(self.belief_points[key], position_m=(x, y))
        elif key in self.wind_zones:
            self.wind_zones[key] = replace(self.wind_zones[key], center_m=(x, y))
        elif key == "rescue":
            self.rescue_xy_m = (x, y)
        else:
            raise EditError(f"nothing to move: {key[:40]!r} is not an item")

    def delete(self, key: str) -> None:
        if key.startswith("drawn-belief:") and self.belief_drawn:
            index = int(key.split(":")[1])
            self._materialize_belief()
            key = list(self.belief_points)[index]
        for table in (self.robots, self.subjects, self.belief_points, self.wind_zones):
            if key in table:
                del table[key]
                return
        if key == "rescue":
            raise EditError("R cannot be deleted (every mission delivers to it): move it")
        raise EditError(f"nothing to delete: {key[:40]!r} is not an item")

    def set_props(self, key: str, props: PlaceProps) -> None:
        """Give the item `key` the properties in `props` that apply to its kind."""
        if key in self.robots:
            r = self.robots[key]
            kind = props.robot_kind if props.robot_kind in ROBOT_KINDS else r.kind
            self.robots[key] = RobotConfig(props.robot_id.strip(), kind,  # type: ignore[arg-type]
                                           (r.start[0], r.start[1],
                                            math.radians(float(props.heading_deg))))
        elif key in self.subjects:
            self.subjects[key] = replace(self.subjects[key], id=props.subject_id.strip(),
                                         formula=props.formula)
        elif key in self.belief_points:
            self.belief_points[key] = replace(self.belief_points[key],
                                              confidence_m=float(props.confidence_m))
        elif key in self.wind_zones:
            self.wind_zones[key] = replace(self.wind_zones[key],
                                           radius_m=float(props.wind_radius_m))

    def pick(self, origin: Sequence[float], direction: Sequence[float],
             height_at: object, map_scale_m: float) -> str | None:
        """The item whose marker the ray passes closest to, within the pick radius."""
        items = self.items()
        if not items:
            return None
        xy = np.array([i.xy for i in items], dtype=np.float64)
        z = np.asarray(height_at(xy), dtype=np.float64)  # type: ignore[operator]
        dist = ray_point_distance(origin, direction, np.column_stack([xy, z]))
        best = int(np.argmin(dist))
        radius = PICK_RADIUS_M * max(1.0, map_scale_m / 20.0)
        return items[best].key if dist[best] <= radius else None


# ---------------------------------------------------------------------------------------------
# Through the loader


def validated(scenario: Scenario, source: str = EDITED_SOURCE) -> Scenario:
    """`scenario` as the loader reads it back from its TOML (what `Save scenario` writes);
    ScenarioError with the loader's one-line message when a file saying so would not load."""
    text = scenario_to_toml(scenario)
    return scenario_from_text(text, source, scenario.name)


def scenario_from_text(text: str, source: str, default_name: str) -> Scenario:
    """A scenario file's text, parsed and checked as `load_scenario` does a file."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:  # the loader's wording for the same problem
        raise ScenarioError(source, "", f"TOML syntax error: {exc}") from None
    except RecursionError:
        raise ScenarioError(source, "", "TOML nested too deeply") from None
    return scenario_from_dict(data, source=source, default_name=default_name)


def display_name(filename: str) -> str:
    """An uploaded file's name as messages show it: its last path part, printable, short."""
    base = re.split(r"[/\\]", filename)[-1]
    clean = "".join(c if c.isprintable() else "?" for c in base)[:64]
    return clean or "upload.toml"


def scenario_from_upload(filename: str, content: bytes) -> Scenario:
    """An uploaded scenario file, checked like one on disk (never touching the disk)."""
    name = display_name(filename)
    if len(content) > MAX_UPLOAD_BYTES:
        raise ScenarioError(name, "", f"expected a file of at most {MAX_UPLOAD_BYTES // 1024} "
                                      f"KiB, got {len(content)} bytes")
    try:
        text = content.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(name, "", f"cannot read the file: not UTF-8 text ({exc.reason} "
                                      f"at byte {exc.start})") from None
    stem = name[:-5] if name.endswith(".toml") else name
    return scenario_from_text(text, name, stem or "upload")


def save_name_problem(name: str) -> str | None:
    """Why `name` (typed in a browser) may not be written in the server's working directory:
    a bare `*.toml` name of letters, digits, `.`, `_`, `-`; no path, no `..`."""
    if ".." in name:
        return f"{name[:60]!r}: a file name may not contain '..'"
    if "/" in name or "\\" in name:
        return f"{name[:60]!r}: a bare file name, no folders (it is written in the server's " \
               "working directory)"
    if not SAVE_NAME.fullmatch(name):
        return f"{name[:60]!r}: expected a name like my_scenario.toml (letters, digits, . _ -; " \
               "ending in .toml)"
    return None


def scenario_fields_equal(a: Scenario, b: Scenario) -> bool:
    """Equal except for `source` (a file's path is not part of what runs)."""
    return dataclasses.replace(a, source="") == dataclasses.replace(b, source="")


__all__ = [
    "BISECTIONS", "EDITED_SOURCE", "MAX_UPLOAD_BYTES", "PICK_RADIUS_M", "PLACE_KINDS",
    "RAY_STEPS_PER_CELL", "SAVE_NAME", "EditError", "EditState", "ItemView", "PlaceKind",
    "display_name", "ray_hit_heightfield", "ray_point_distance", "save_name_problem",
    "scenario_fields_equal", "scenario_from_text", "scenario_from_upload", "validated",
    # the edit commands, defined with every other GUI command in `app.commands`
    "EDIT_COMMANDS", "ApplyEdits", "DeleteSelected", "DiscardEdits", "EditClick", "EditCommand",
    "EditProps", "MoveItem", "OpenScenario", "PlaceProps", "SaveScenario", "SetEditMode",
    "SetLiveWind", "UploadRefused",
]
