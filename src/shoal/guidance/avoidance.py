"""Collision avoidance: a repulsive artificial potential field between the vessels and
towards static circular obstacles.

For a distance d to another vessel (centre to centre) or to an obstacle's edge
(||p - c|| - rho), with safety radius r and detection radius R > r, the potential is
(the avoidance function of Peng et al. and of the USV formation experiments' APF_usv.m)::

    V(d) = (min(0, (d^2 - R^2) / (d^2 - r^2)))^2       (r < d; infinite as d -> r)

zero beyond R and growing without bound towards r. The force on the vessel is
F = -k grad_p V, earth frame (N; k in N m)::

    F = k 4 d (R^2 - d^2) (R^2 - r^2) / (d^2 - r^2)^3  (p - p_o) / ||p - p_o||,  r < d < R

plus, with ``damping`` c > 0, a brake on the closing speed s = -d_dot > 0 (N)::

    F_c = c s (p - p_o) / ||p - p_o||,     d < R, s > 0

summed over the vessels and obstacles within R; at d <= r the field takes its value at
d = r + (R - r) / 1000, so it stays finite (the actuator clip bounds it anyway). It is
added to the controller's command in the body frame, tau_c[0:2] += R(psi)^T F, before the
clip: ``tau_c`` records the sum, ``tau_avoid`` the repulsion. The positions are the
vessels' measurements at the stage time (each vessel senses the others directly, by radar
or AIS, not over the network).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from shoal.engine.jit import kernel

__all__ = ["Obstacle", "Avoidance", "repulsion"]


def _real(owner: str, name: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ValueError(f"{owner}.{name} must be a finite number, got {v!r}")
    return float(v)


@dataclass(frozen=True)
class Obstacle:
    """A static circular obstacle: centre (x, y) (m, earth frame) and radius (m)."""

    x: float
    y: float
    radius: float

    def __post_init__(self) -> None:
        for name in ("x", "y", "radius"):
            _real("Obstacle", name, getattr(self, name))
        if not self.radius > 0:
            raise ValueError(f"Obstacle.radius must be positive (m), got {self.radius!r}")


@dataclass(frozen=True)
class Avoidance:
    """Repulsion between the vessels and from obstacles.

    Attributes:
        safety_radius: r (m): the distance the vessels must keep (centre to centre, or to
            an obstacle's edge); the time spent below it is reported.
        detection_radius: R (m) > r: beyond it nothing repels.
        gain: k (N m).
        obstacles: static circles.
        vessels: whether the vessels repel each other (else only the obstacles repel).
        collision_distance: below this distance (m) it counts as a collision; None: r / 2.
        damping: c (N s/m): a brake on the speed at which the vessel closes on another
            vessel or an obstacle within the detection radius (0: the potential field
            alone).
    """

    safety_radius: float
    detection_radius: float
    gain: float
    obstacles: tuple[Obstacle, ...] = ()
    vessels: bool = True
    collision_distance: float | None = None
    damping: float = 0.0

    def __post_init__(self) -> None:
        r = _real("Avoidance", "safety_radius", self.safety_radius)
        big = _real("Avoidance", "detection_radius", self.detection_radius)
        k = _real("Avoidance", "gain", self.gain)
        if not r > 0:
            raise ValueError(f"Avoidance.safety_radius must be positive (m), got {r!r}")
        if not big > r:
            raise ValueError(
                f"Avoidance.detection_radius ({big:g} m) must exceed safety_radius ({r:g} m)"
            )
        if not k >= 0:
            raise ValueError(f"Avoidance.gain must be >= 0 (N m), got {k!r}")
        if not _real("Avoidance", "damping", self.damping) >= 0:
            raise ValueError(f"Avoidance.damping must be >= 0 (N s/m), got {self.damping!r}")
        object.__setattr__(self, "obstacles", tuple(self.obstacles))
        for o in self.obstacles:
            if not isinstance(o, Obstacle):
                raise TypeError(f"Avoidance.obstacles must be Obstacle, got {o!r}")
        if self.collision_distance is not None:
            c = _real("Avoidance", "collision_distance", self.collision_distance)
            if not 0 < c <= r:
                raise ValueError(
                    f"Avoidance.collision_distance must be in (0, safety_radius = {r:g}] m, "
                    f"got {c!r}"
                )

    def summary(self) -> str:
        """The avoidance in words (for the command line): "safety 1 m, detection 3 m,
        gain 5 N m, 2 obstacles"."""
        k = len(self.obstacles)
        text = (f"safety {self.safety_radius:g} m, detection {self.detection_radius:g} m, "
                f"gain {self.gain:g} N m, {k or 'no'} obstacle{'s' * (k != 1)}")  # fmt: skip
        return text + ("" if self.vessels else ", vessels do not repel each other")

    @property
    def collision(self) -> float:
        """The collision distance (m)."""
        if self.collision_distance is None:
            return 0.5 * self.safety_radius
        return float(self.collision_distance)


@kernel(inline="always")
def repulsion(d, r, big):
    """|F| / k of the potential field at distance d (1/m): 4 d (R^2 - d^2)(R^2 - r^2) /
    (d^2 - r^2)^3 for r < d < R, 0 at d >= R, its value at r + (R - r)/1000 below."""
    if d >= big:
        return 0.0
    floor = r + 1.0e-3 * (big - r)
    if d < floor:
        d = floor
    d2 = d * d
    r2 = r * r
    b2 = big * big
    q = d2 - r2
    return 4.0 * d * (b2 - d2) * (b2 - r2) / (q * q * q)
