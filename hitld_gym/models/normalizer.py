"""Per-dimension min-max normalisation to [-1, 1] (DP3's "limits" mode), with its statistics as JSON.

Three fields are normalised: the action (the 6-D rotation), the state (hand position) and the point
xyz. Colour is already in [0, 1] and is mapped to [-1, 1] by a fixed affine map, so a scene whose
colours do not span the range in the demonstration is not stretched.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

FIELDS = ("action", "state", "xyz")

#: Below this half-range a dimension counts as constant: it is centred, not scaled (no division by ~0).
RANGE_EPS = 1e-4


@dataclass
class _Limits:
    low: torch.Tensor
    high: torch.Tensor

    def __post_init__(self) -> None:
        self.center = (self.high + self.low) / 2
        half = (self.high - self.low) / 2
        self.half_range = torch.where(half < RANGE_EPS, torch.ones_like(half), half)


class Normalizer:
    """Min-max statistics for action, state and point xyz; `normalize_*` maps the data range to [-1, 1]."""

    def __init__(self, limits: dict[str, tuple[np.ndarray, np.ndarray]]) -> None:
        missing = [k for k in FIELDS if k not in limits]
        if missing:
            raise ValueError(f"Normalizer needs limits for {list(FIELDS)}; missing {missing}")
        self._limits: dict[str, _Limits] = {}
        for name in FIELDS:
            low, high = (np.asarray(v, dtype=np.float32).reshape(-1) for v in limits[name])
            if low.shape != high.shape or low.size == 0:
                raise ValueError(
                    f"Normalizer '{name}' limits need equal, non-empty shapes: {low.shape}, {high.shape}"
                )
            if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))) or np.any(high < low):
                raise ValueError(f"Normalizer '{name}' limits must be finite with max >= min")
            self._limits[name] = _Limits(torch.from_numpy(low), torch.from_numpy(high))

    @classmethod
    def fit(cls, action: np.ndarray, state: np.ndarray, xyz: np.ndarray) -> Normalizer:
        """Statistics from data: each array is (..., D) and is reduced over every leading dimension."""
        limits = {}
        for name, data in (("action", action), ("state", state), ("xyz", xyz)):
            flat = np.asarray(data, dtype=np.float64).reshape(-1, np.shape(data)[-1])
            limits[name] = (flat.min(axis=0), flat.max(axis=0))
        return cls(limits)

    def dim(self, name: str) -> int:
        """Number of dimensions of a field."""
        return int(self._limits[name].low.numel())

    def to(self, device: torch.device | str) -> Normalizer:
        """Move the statistics to a device (in place) and return self."""
        for lim in self._limits.values():
            for attr in ("low", "high", "center", "half_range"):
                setattr(lim, attr, getattr(lim, attr).to(device))
        return self

    def normalize(self, name: str, x: torch.Tensor) -> torch.Tensor:
        """Map a field's data range to [-1, 1] (values outside the range land outside [-1, 1])."""
        lim = self._limits[name]
        return (x - lim.center) / lim.half_range

    def unnormalize(self, name: str, x: torch.Tensor) -> torch.Tensor:
        """Inverse of `normalize`."""
        lim = self._limits[name]
        return x * lim.half_range + lim.center

    @staticmethod
    def normalize_rgb(rgb: torch.Tensor) -> torch.Tensor:
        """Colour in [0, 1] to [-1, 1]."""
        return rgb * 2.0 - 1.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable statistics: {field: {"min": [...], "max": [...]}}."""
        return {
            name: {"min": lim.low.cpu().tolist(), "max": lim.high.cpu().tolist()}
            for name, lim in self._limits.items()
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Normalizer:
        """Inverse of `to_dict`; raises ValueError on missing fields or malformed limits."""
        if not isinstance(data, dict):
            raise ValueError(f"normaliser statistics must be a JSON object, got {type(data).__name__}")
        limits = {}
        for name in FIELDS:
            entry = data.get(name)
            if not isinstance(entry, dict) or "min" not in entry or "max" not in entry:
                raise ValueError(f"normaliser statistics lack '{name}' with 'min' and 'max' lists")
            limits[name] = (
                np.asarray(entry["min"], dtype=np.float32),
                np.asarray(entry["max"], dtype=np.float32),
            )
        return cls(limits)
