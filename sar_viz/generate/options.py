"""What `sar-viz generate` is asked for: `GenerateOptions`, checked when made, and the one error.

An option out of range is refused here, before anything is drawn, with one line naming the
flag and the value (`--bipeds: expected an integer in [0, 24], got 30`). The same options come
from the command line (`options_from_flags`, text) or from a table such as a benchmark suite's
`{generate = {size = "60x40", bipeds = 3}}` (`options_from_table`, typed values).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from sar_viz.config import MAX_MAP_SIDE_M, MAX_ROBOTS, MAX_SEED, MAX_SUBJECTS
from sar_viz.keys import did_you_mean, show_value

__all__ = [
    "DEFAULT_ROUGHNESS",
    "MAX_ROUGHNESS",
    "MIN_SIDE_M",
    "GenerateError",
    "GenerateOptions",
    "options_from_flags",
    "options_from_table",
    "parse_size",
]

MIN_SIDE_M = 10.0
"""Smallest map side generated: the subjects keep `belief.min_start_distance_m` (8 m) from the
team's starts in a corner, inside the belief margins (10 % of each side); `tiny` (10 x 10 m) is
the smallest bundled map that leaves room for that."""
MAX_SIDE_M = MAX_MAP_SIDE_M
"""Largest map side: the loader's bound."""
DEFAULT_ROUGHNESS = 0.5
"""The bundled scenarios' terrain: paper_default's density of hills and ridges, their heights."""
MAX_ROUGHNESS = 1.0
"""Twice the bundled density, twice as tall (about 18 % of the ground steeper than the
`environment.slope_limit` of 0.6, against ~4 % for `rugged`)."""
MIN_WIND_BIPEDS = 2
MIN_WIND_QUADROTORS = 1
"""The wind branch of the paper's S1 hands a rescue from one quadrotor to a pair of bipeds:
`--wind` only matters (and is only accepted) for a team that can staff both."""

_FLAGS = {"size_m": "size"}
"""Option fields whose command-line flag is not the field's name."""
_SIZE = re.compile(r"^\s*([0-9.eE+-]+)\s*[xX]\s*([0-9.eE+-]+)\s*$")


class GenerateError(ValueError):
    """An option that cannot be generated; `str()` is the one line the CLI prints.

    `option` is the field of `GenerateOptions` (`bipeds`, `size_m`), `flag` the command-line
    flag (`--bipeds`, `--size`), `detail` what was expected and what was given.
    """

    def __init__(self, option: str, detail: str) -> None:
        self.option = option
        self.detail = detail
        super().__init__(f"{self.flag}: {detail}")

    @property
    def flag(self) -> str:
        return "--" + _FLAGS.get(self.option, self.option).replace("_", "-")


def _expect(option: str, expected: str, got: Any) -> GenerateError:
    return GenerateError(option, f"expected {expected}, got {show_value(got)}")


_SIZE_EXPECTED = (f"WxH in metres, each side in [{MIN_SIDE_M:g}, {MAX_SIDE_M:g}] "
                  "(e.g. 60x40)")
_COUNTS = {
    "bipeds": (0, MAX_ROBOTS),
    "quadrotors": (0, MAX_ROBOTS),
    "subjects": (1, MAX_SUBJECTS),
    "seed": (0, MAX_SEED),
}


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


@dataclass(frozen=True)
class GenerateOptions:
    """One generated scenario: its map, team, subjects, terrain, wind and seed.

    Everything the generator draws follows from these (same options, same TOML text byte for
    byte). Invalid values raise `GenerateError` here, so an instance is always one that can be
    generated (except a map too small for its team, which `generate_scenario` reports).
    """

    size_m: tuple[float, float] = (20.0, 20.0)
    """The map [0, W] x [0, H] [m]; each side in [MIN_SIDE_M, MAX_SIDE_M]."""
    bipeds: int = 2
    """Digit bipeds in the team (0 to 24; the team has 1 to 24 robots)."""
    quadrotors: int = 2
    """Quadrotors in the team (0 to 24)."""
    subjects: int = 2
    """Subjects to find and rescue (1 to 24)."""
    roughness: float = DEFAULT_ROUGHNESS
    """0 (a flat plane) to 1; scales the terrain's hills, ridges and tilt by 2 x roughness."""
    wind: bool = False
    """Wind zones over half of the subjects whose formula has a wind branch (paper's S1)."""
    seed: int = 0
    """Seed of every draw (and the scenario's default mission seed)."""

    def __post_init__(self) -> None:
        size = self.size_m
        if not (isinstance(size, tuple) and len(size) == 2 and all(map(_is_number, size))
                and all(MIN_SIDE_M <= float(v) <= MAX_SIDE_M for v in size)):
            raise _expect("size_m", _SIZE_EXPECTED, size)
        for name, (low, high) in _COUNTS.items():
            value = getattr(self, name)
            if not _is_int(value) or not low <= value <= high:
                raise _expect(name, f"an integer in [{low}, {high}]", value)
        team = self.bipeds + self.quadrotors
        if not 1 <= team <= MAX_ROBOTS:
            raise GenerateError("bipeds", f"expected a team of 1 to {MAX_ROBOTS} robots "
                                f"(--bipeds + --quadrotors), got {self.bipeds} + "
                                f"{self.quadrotors} = {team}")
        r = self.roughness
        if not _is_number(r) or not math.isfinite(r) or not 0.0 <= r <= MAX_ROUGHNESS:
            raise _expect("roughness", f"a number in [0, {MAX_ROUGHNESS:g}]", r)
        if not isinstance(self.wind, bool):
            raise _expect("wind", "true or false", self.wind)
        if self.wind and (self.bipeds < MIN_WIND_BIPEDS or self.quadrotors < MIN_WIND_QUADROTORS):
            raise GenerateError(
                "wind", f"expected a team of at least {MIN_WIND_BIPEDS} bipeds and "
                f"{MIN_WIND_QUADROTORS} quadrotor (wind hands S1's rescue from a quadrotor to "
                f"the bipeds; without both no formula has a wind branch), got {self.bipeds} "
                f"biped(s) and {self.quadrotors} quadrotor(s)")
        # one canonical value per option, so equal options give equal text
        object.__setattr__(self, "size_m", (float(size[0]), float(size[1])))
        object.__setattr__(self, "roughness", float(r))

    def command_line(self) -> str:
        """The `sar-viz generate` flags that give these options (without `--out`)."""
        w, h = self.size_m
        flags = (f"--size {w:g}x{h:g} --bipeds {self.bipeds} --quadrotors {self.quadrotors} "
                 f"--subjects {self.subjects} --roughness {self.roughness:g}")
        return flags + (" --wind" if self.wind else "") + f" --seed {self.seed}"

    def default_name(self) -> str:
        """A scenario name that differs whenever the options do (`gen-60x40-3b2q-4s-r0.5-s2`)."""
        w, h = self.size_m
        wind = "-wind" if self.wind else ""
        return (f"gen-{w:g}x{h:g}-{self.bipeds}b{self.quadrotors}q-{self.subjects}s-"
                f"r{self.roughness:g}{wind}-s{self.seed}")


def parse_size(text: str) -> tuple[float, float]:
    """`WxH` (`60x40`, `20.5x20`) -> (60.0, 40.0); GenerateError naming `--size` otherwise."""
    match = _SIZE.match(text) if isinstance(text, str) and len(text) <= 40 else None
    if match is None:
        raise _expect("size_m", _SIZE_EXPECTED, text)
    try:
        w, h = float(match.group(1)), float(match.group(2))
    except ValueError:
        raise _expect("size_m", _SIZE_EXPECTED, text) from None
    if not all(math.isfinite(v) and MIN_SIDE_M <= v <= MAX_SIDE_M for v in (w, h)):
        raise _expect("size_m", _SIZE_EXPECTED, text)
    return w, h


def options_from_flags(size: str = "20x20", bipeds: str = "2", quadrotors: str = "2",
                       subjects: str = "2", roughness: str = str(DEFAULT_ROUGHNESS),
                       wind: bool = False, seed: str = "0") -> GenerateOptions:
    """Options from command-line text: a value that is not a number is refused the way one
    out of range is (one GenerateError naming the flag)."""

    def integer(option: str, text: str) -> int:
        try:
            return int(text)
        except ValueError:
            low, high = _COUNTS[option]
            raise _expect(option, f"an integer in [{low}, {high}]", text) from None

    try:
        rough = float(roughness)
    except ValueError:
        raise _expect("roughness", f"a number in [0, {MAX_ROUGHNESS:g}]",
                      roughness) from None
    return GenerateOptions(size_m=parse_size(size), bipeds=integer("bipeds", bipeds),
                           quadrotors=integer("quadrotors", quadrotors),
                           subjects=integer("subjects", subjects), roughness=rough, wind=wind,
                           seed=integer("seed", seed))


_TABLE_KEYS = ("size", "bipeds", "quadrotors", "subjects", "roughness", "wind", "seed")


def options_from_table(table: Mapping[str, Any]) -> GenerateOptions:
    """Options from a parsed TOML table (`size = "60x40"` or `[60, 40]`, `bipeds = 3`, ...;
    keys left out keep their defaults). An unknown key or a bad value raises GenerateError
    whose `option` names the field."""
    for key in table:
        if key not in _TABLE_KEYS:
            raise GenerateError(str(key), f"unknown option{did_you_mean(str(key), _TABLE_KEYS)} "
                                f"(options: {', '.join(_TABLE_KEYS)})")
    values: dict[str, Any] = {k: v for k, v in table.items() if k != "size"}
    if "size" in table:
        size = table["size"]
        if isinstance(size, str):
            values["size_m"] = parse_size(size)
        elif isinstance(size, list | tuple) and len(size) == 2:
            values["size_m"] = tuple(size)
        else:
            raise _expect("size_m", _SIZE_EXPECTED, size)
    known = {f.name for f in fields(GenerateOptions)}
    return GenerateOptions(**{k: v for k, v in values.items() if k in known})
