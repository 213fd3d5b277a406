"""Parallel ridges across the x axis, ``h = height · sin²(πx / spacing)``: a terrain kind that
registers through the entry-point group ``m2oe.terrains`` and edits nothing in m2oe."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from m2oe.terrains import Terrain


@dataclass(frozen=True)
class Ridges(Terrain):
    name: ClassVar[str] = "ridges"
    summary: ClassVar[str] = "parallel ridges across x, height * sin^2(pi x / spacing)"

    height_m: float = 0.1
    """m: the ridges' height above the troughs"""
    spacing: float = 2.0
    """m: from one ridge to the next"""

    def __post_init__(self) -> None:
        self.finite("height_m", 0.0)
        self.finite("spacing", 0.0, low_inclusive=False)

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return np.broadcast_to(self.height_m * np.sin(math.pi * x / self.spacing) ** 2, np.broadcast(x, y).shape)

    @property
    def relief(self) -> float:
        return self.height_m

    @property
    def cell(self) -> float | None:
        return self.spacing / 16
