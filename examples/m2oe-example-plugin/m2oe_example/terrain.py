"""A terrain kind: terraces of set heights along x, climbing ``count`` steps and coming back down."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from m2oe.terrains import Terrain


@dataclass(frozen=True)
class Steps(Terrain):
    name: ClassVar[str] = "steps"
    summary: ClassVar[str] = "terraces along x: count steps of step_height up, then down, each step_length long"

    step_height: float = 0.04
    """m: the rise of one step"""
    step_length: float = 1.0
    """m: the run of one step, along x"""
    count: int = 3
    """steps up before the terraces come down again"""

    def __post_init__(self) -> None:
        self.finite("step_height", 0.0)
        self.finite("step_length", 0.0, low_inclusive=False)
        self.require(
            "count",
            isinstance(self.count, int) and not isinstance(self.count, bool) and self.count >= 1,
            "an integer >= 1",
        )

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        level = np.floor(np.asarray(x) / self.step_length) % (2 * self.count)
        level = np.minimum(level, 2 * self.count - level)
        return np.broadcast_to(self.step_height * level, np.broadcast(x, y).shape)

    @property
    def relief(self) -> float:
        return self.step_height * self.count

    @property
    def cell(self) -> float | None:
        return self.step_length / 16
