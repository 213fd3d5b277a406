"""Terrain kinds: a ground height ``height(x, y) -> z`` with its parameters, as a frozen dataclass.

A kind is what every backend builds, one layer per morphology: it samples :meth:`Terrain.height`
on a regular grid of :attr:`Terrain.cell` metres into a heightfield (or lays a flat box or plane
where :attr:`Terrain.cell` is ``None``), and starts each robot :attr:`Terrain.relief` above its
standing height, so that no wheel starts inside the ground.  Parameters are the dataclass's
fields; every field has a default, so a kind can be named alone (``--terrain rough``) or with
some of them (``--terrain rough:amplitude=0.1,seed=3``, :func:`m2oe.terrains.parse`).

The built-in kinds are registered through the entry-point group ``m2oe.terrains`` as a plugin's
are (:mod:`m2oe.terrains.registry`).
"""

from __future__ import annotations

import abc
import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np


@dataclass(frozen=True)
class Terrain(abc.ABC):
    """A terrain kind: subclass it as a frozen dataclass whose fields (each with a default, none
    named as a member here, e.g. ``height``) are the parameters, set ``name`` and ``summary``, and
    write :meth:`height`, :attr:`relief` and :attr:`cell`.  ``__post_init__`` checks the
    parameters with :meth:`require` or :meth:`finite`."""

    name: ClassVar[str] = ""
    """The name the kind is registered under (``--terrain NAME``)."""
    summary: ClassVar[str] = ""
    """One line for ``m2oe terrains``."""

    @abc.abstractmethod
    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Ground height (m) above the layer's base at ``(x, y)`` (m, float64 arrays that
        broadcast together), in numpy: the one field every backend samples."""

    @property
    @abc.abstractmethod
    def relief(self) -> float:
        """An upper bound of the highest minus the lowest ground height (m): how far above its
        standing height a robot starts, since a wheel a metre from the env origin may stand that
        much higher than the origin."""

    @property
    @abc.abstractmethod
    def cell(self) -> float | None:
        """Spacing (m) of the heightfield samples every backend takes of :meth:`height`; ``None``
        for level ground at ``z = 0``, which backends build as a box or a plane."""

    def require(self, parameter: str, ok: bool, expected: str) -> None:
        """Refuse a bad parameter in one line naming the kind, the parameter, its value and its range."""
        if not ok:
            value = getattr(self, parameter)
            raise ValueError(f"terrain {self.name!r}: {parameter} = {value!r} is invalid; expected {expected}")

    def finite(self, parameter: str, low: float, low_inclusive: bool = True) -> None:
        """Require a finite real number ``>= low`` (or ``> low``)."""
        value = getattr(self, parameter)
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        ok = ok and (value >= low if low_inclusive else value > low)
        self.require(parameter, ok, f"a finite number {'>=' if low_inclusive else '>'} {low:g}")

    def parameters(self) -> dict[str, Any]:
        """The parameters and their values, in field order."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def __str__(self) -> str:
        """The text :func:`m2oe.terrains.parse` reads back: ``name:p=v,…`` with every parameter."""
        params = ",".join(f"{k}={v}" for k, v in self.parameters().items())
        return f"{self.name}:{params}" if params else self.name


@dataclass(frozen=True)
class Flat(Terrain):
    """Level ground at ``z = 0``."""

    name: ClassVar[str] = "flat"
    summary: ClassVar[str] = "level ground (Table III's terrain; a box on Newton, a plane on MuJoCo)"

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return np.zeros(np.broadcast(x, y).shape)

    @property
    def relief(self) -> float:
        return 0.0

    @property
    def cell(self) -> float | None:
        return None


@dataclass(frozen=True)
class Wave(Terrain):
    """The paper's zero-shot test terrain (Fig. 8): ``h = amplitude · sin(2πx/λ) · cos(2πy/λ)``."""

    name: ClassVar[str] = "wave"
    summary: ClassVar[str] = (
        "the paper's zero-shot wave, amplitude * sin(2 pi x / wavelength) * cos(2 pi y / wavelength)"
    )
    SAMPLES_PER_WAVELENGTH: ClassVar[int] = 16
    """Heightfield samples per wavelength: the sampled wave's peak within 2 % of the analytic one
    (cos(π/16) = 0.98), few enough that a 2048-world layer stays a few MiB."""

    amplitude: float = 0.08
    """m"""
    wavelength: float = 3.0
    """m"""

    def __post_init__(self) -> None:
        self.finite("amplitude", 0.0)
        self.finite("wavelength", 0.0, low_inclusive=False)

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        k = 2.0 * math.pi / self.wavelength
        return self.amplitude * np.sin(k * x) * np.cos(k * y)

    @property
    def relief(self) -> float:
        return 2.0 * self.amplitude

    @property
    def cell(self) -> float | None:
        return self.wavelength / self.SAMPLES_PER_WAVELENGTH


@dataclass(frozen=True)
class Rough(Terrain):
    """Seeded random rough ground (value noise): heights drawn uniformly in ``±amplitude`` at the
    points of a square lattice ``feature_size`` apart, blended between them with smoothstep
    weights (so the ground has no kinks), the lattice repeating every ``PERIOD`` points.  One
    seed gives the same ground on every backend and every run."""

    name: ClassVar[str] = "rough"
    summary: ClassVar[str] = "seeded random rough ground: bumps of +-amplitude, feature_size apart"
    PERIOD: ClassVar[int] = 256
    """Lattice points before the pattern repeats (256 m at a 1 m feature size)."""
    SAMPLES_PER_FEATURE: ClassVar[int] = 8
    """Heightfield samples per lattice spacing: linear interpolation between them is off by at
    most ``1.5 · amplitude / 8²``, 2.3 % of the amplitude (the wave's samples: 2 %)."""

    amplitude: float = 0.05
    """m: the largest height above or below the base"""
    feature_size: float = 1.0
    """m: the lattice spacing, about the width of one bump"""
    seed: int = 0

    def __post_init__(self) -> None:
        self.finite("amplitude", 0.0)
        self.finite("feature_size", 0.0, low_inclusive=False)
        ok = isinstance(self.seed, int) and not isinstance(self.seed, bool) and 0 <= self.seed < 2**32
        self.require("seed", ok, "an integer in [0, 2**32)")

    @functools.cached_property
    def _lattice(self) -> np.ndarray:
        return np.random.default_rng(self.seed).uniform(-self.amplitude, self.amplitude, (self.PERIOD, self.PERIOD))

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        u, v = np.asarray(x) / self.feature_size, np.asarray(y) / self.feature_size
        i, j = np.floor(u), np.floor(v)
        s, t = _smoothstep(u - i), _smoothstep(v - j)
        i, j = i.astype(np.int64) % self.PERIOD, j.astype(np.int64) % self.PERIOD
        i1, j1 = (i + 1) % self.PERIOD, (j + 1) % self.PERIOD
        lattice = self._lattice  # indexed [row along y, column along x]
        low = lattice[j, i] * (1.0 - s) + lattice[j, i1] * s
        high = lattice[j1, i] * (1.0 - s) + lattice[j1, i1] * s
        return low * (1.0 - t) + high * t

    @property
    def relief(self) -> float:
        return 2.0 * self.amplitude

    @property
    def cell(self) -> float | None:
        return self.feature_size / self.SAMPLES_PER_FEATURE


def _smoothstep(t: np.ndarray) -> np.ndarray:
    return t * t * (3.0 - 2.0 * t)
