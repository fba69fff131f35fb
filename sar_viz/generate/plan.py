"""Everything a generated scenario holds, drawn and rounded, before it is written as TOML."""

from __future__ import annotations

from dataclasses import dataclass

from sar_viz.config import TerrainConfig, WindZoneConfig
from sar_viz.generate.options import GenerateOptions
from sar_viz.generate.placement import BeliefLayout
from sar_viz.generate.scale import Scaled
from sar_viz.generate.team import Layout, Specification

__all__ = ["ScenarioPlan"]


@dataclass(frozen=True)
class ScenarioPlan:
    options: GenerateOptions
    layout: Layout
    terrain: TerrainConfig
    specification: Specification
    belief: BeliefLayout
    subject_formulas: tuple[str, ...]
    wind_zones: tuple[WindZoneConfig, ...]
    under_wind: tuple[int, ...]
    """Indices of the subjects a wind zone was placed over."""
    scaled: Scaled
    description: str
