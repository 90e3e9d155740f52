"""Hull and above-water geometry of a vessel: what wind and wave loads need.

The hydrodynamic model (:class:`shoal.model.vessel.VesselParameters`) says how the vessel
responds to a force; the geometry says how large the forces of the wind and the waves are:
projected areas and lengths (Isherwood 1972; Blendermann 1994; MSS ``isherwood72``,
``blendermann94``) and the underwater box (length, beam, draft) of the Froude-Krylov wave
loads. All lengths in m, areas in m^2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

__all__ = ["Hull"]


@dataclass(frozen=True)
class Hull:
    """A vessel's main dimensions and wind areas.

    Attributes:
        length: length overall L_oa (m); also the wave-load box's length.
        beam: beam B (m).
        draft: draft T (m), the wave-load box's depth.
        frontal_area: frontal projected area above water A_Fw (m^2).
        lateral_area: lateral projected area above water A_Lw (m^2).
        superstructure_area: lateral projected area of the superstructure A_SS (m^2).
        lateral_perimeter: perimeter S of the lateral projection, without the waterline and
            slender bodies such as masts (m) (Isherwood).
        lateral_centroid: distance C from the bow to the centroid of the lateral projected
            area (m) (Isherwood).
        masts: number M of distinct groups of masts or king posts seen in the lateral
            projection (Isherwood).
        centroid_height: height s_H of the centroid of A_Lw above the waterline (m)
            (Blendermann's roll coefficient).
        centroid_offset: longitudinal position s_L of the centroid of A_Lw, from the main
            section (m, positive forward) (Blendermann's yaw coefficient).
        source: where the numbers come from.
    """

    length: float
    beam: float
    draft: float
    frontal_area: float
    lateral_area: float
    superstructure_area: float = 0.0
    lateral_perimeter: float = 0.0
    lateral_centroid: float = 0.0
    masts: int = 0
    centroid_height: float = 0.0
    centroid_offset: float = 0.0
    source: str = ""

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "source":
                continue
            value = getattr(self, f.name)
            if not (isinstance(value, int | float) and math.isfinite(value)):
                raise ValueError(f"Hull.{f.name} must be a finite number, got {value!r}")
        for name in ("length", "beam", "draft", "frontal_area", "lateral_area"):
            if not getattr(self, name) > 0:
                raise ValueError(f"Hull.{name} must be positive, got {getattr(self, name)!r}")
        for name in ("superstructure_area", "lateral_perimeter", "lateral_centroid", "masts",
                     "centroid_height"):  # fmt: skip
            if getattr(self, name) < 0:
                raise ValueError(f"Hull.{name} must be >= 0, got {getattr(self, name)!r}")
        if self.lateral_centroid > self.length:
            raise ValueError(
                f"Hull.lateral_centroid ({self.lateral_centroid} m from the bow) must not exceed "
                f"the length ({self.length} m)"
            )


CYBERSHIP2_HULL = Hull(
    length=1.255,
    beam=0.29,
    draft=0.08,
    frontal_area=0.045,
    lateral_area=0.13,
    superstructure_area=0.04,
    lateral_perimeter=1.8,
    lateral_centroid=0.6,
    masts=0,
    centroid_height=0.06,
    centroid_offset=0.0,
    source=(
        "CyberShip II (1:70 supply-vessel model, NTNU): L = 1.255 m, B = 0.29 m (Skjetne et "
        "al. 2004); draft and above-water areas estimated by shoal for the model's size"
    ),
)
"""The 1.255 m CyberShip II model's main dimensions (Skjetne et al. 2004) with draft and wind
areas estimated for its size (no published values): a default for wind and wave loads on the
paper's fleet."""
