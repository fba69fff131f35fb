"""A suite's generated scenarios: `{ generate = { size = "60x40", bipeds = 3 }, seed = 2 }`.

The one place the benchmark calls the procedural generator (`sar_viz.generate`): its options
are read from the entry's table by the generator itself (`options_from_table`, which checks
every value and names the option), and the checked `Scenario` made in memory
(`generated_scenario`), so a suite file holds a recipe, not a copy of the map.
"""

from __future__ import annotations

import importlib
from typing import Any

from sar_viz.config import Scenario
from sar_viz.keys import show_value
from sar_viz.sweeps.errors import SweepError

__all__ = ["GENERATE_KEY", "GENERATOR_MODULE", "generated_entry"]

GENERATE_KEY = "generate"
GENERATOR_MODULE = "sar_viz.generate"
_TABLE_KEY = {"size_m": "size"}
"""`GenerateOptions` fields whose key in the table is not the field's name."""


def generated_entry(table: Any, seed: Any, name: str | None) -> tuple[str, Scenario]:
    """(label, scenario) of a generated entry; SweepError whose key is the path inside the
    entry (`generate.bipeds`, `seed`) and whose detail is the generator's own message."""
    if not isinstance(table, dict):
        raise SweepError("", GENERATE_KEY, f"expected a table of generator options "
                                           f"(size, bipeds, quadrotors, subjects, roughness, "
                                           f"wind), got {show_value(table)}")
    if "seed" in table:
        raise SweepError("", f"{GENERATE_KEY}.seed", "the generator's seed is the entry's "
                                                     "seed = N, next to generate = { ... }")
    try:  # imported by name: the benchmark reads suites without generated entries without it
        generate: Any = importlib.import_module(GENERATOR_MODULE)
    except ImportError:
        raise SweepError("", GENERATE_KEY, f"generated scenarios need {GENERATOR_MODULE}, "
                                           "which this installation does not have") from None
    try:
        options = generate.options_from_table({**table, "seed": seed})
        label = name or str(options.default_name())
        scenario: Scenario = generate.generated_scenario(options, name=label)
    except generate.GenerateError as exc:
        option = str(exc.option)
        key = "seed" if option == "seed" else \
            f"{GENERATE_KEY}.{_TABLE_KEY.get(option, option)}"
        raise SweepError("", key, str(exc.detail)) from None
    return label, scenario
