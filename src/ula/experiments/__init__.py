"""Reproduction of the paper's comparisons: the grid of cells, a cached parallel runner, statistics, the report.

``reproduce(preset("quick"), Path("runs/repro"))`` does what ``ula reproduce`` does (docs/reproduce.md).
"""

from ula.experiments.cells import ENVIRONMENTS, METHODS, ReproduceConfig, preset
from ula.experiments.reproduce import reproduce

__all__ = ["ENVIRONMENTS", "METHODS", "ReproduceConfig", "preset", "reproduce"]
