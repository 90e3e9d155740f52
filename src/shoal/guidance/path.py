"""Virtual-leader paths built of line and arc segments (Fu et al. 2021, Eq. 35).

The frame, for the whole of shoal: eta = (x, y, psi) in the paper's earth-fixed
north-east-down (NED) frame. x points north, y east (z down), and the heading
psi is measured from north, clockwise seen from above: psi = 0 heads north,
psi = pi/2 east. A positive yaw rate r, like a positive curvature or arc angle,
turns the bow to starboard (right, clockwise seen from above). Figures and
animations draw this frame as a chart: north (x) up, east (y) to the right,
one scale on both axes (``plot(y, x)``).

A path starts at a pose (x0, y0, psi0) and chains segments, each beginning
where the previous one ends with the same heading (so a path is continuous in
position and heading by construction). A segment has a length L (m) and a
curvature kappa (1/m; 0 for a line, +1/radius for a turn to starboard (right,
clockwise seen from above), -1/radius for a turn to port (left)). The leader
traverses it at constant speed U (m/s), so at arc length sigma into a segment
that starts at (xs, ys, psis)::

    psi_t      = psis + kappa sigma                 (continuous heading, rad)
    p_t        = ps + sigma [cos psis, sin psis]                      (line)
               = ps + [sin psi_t - sin psis, cos psis - cos psi_t] / kappa  (arc)
    p_t_dot    = U [cos psi_t, sin psi_t],  r_t = U kappa
    p_t_ddot   = U^2 kappa [-sin psi_t, cos psi_t],  r_t_dot = 0

Past the end the last segment is continued. The paper's U path (Eq. 35) is
:func:`paper_u_path`: a 40 pi m line north from (x, y) = (0, 50), a half-circle
of radius 20 m turning to port (psi from 0 to -pi, towards the west), and a
40 pi m line south, at 1 m/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shoal.engine.jit import kernel

__all__ = [
    "Line", "Arc", "Path", "paper_u_path", "straight_line", "circle", "SEG_SIZE", "LEADER_SIZE",
    "MAX_LENGTH", "MAX_TURN", "MIN_RADIUS", "MIN_SPEED", "MAX_SPEED",
]  # fmt: skip

# Bounds of a path's geometry. Beyond them float64 loses the resolution the engine
# needs (1e-7 m at 1e9 m, 1e-10 rad at 1e6 rad), or the numbers overflow.
MAX_LENGTH = 1.0e9
"""Longest path, line, radius and largest coordinate (m)."""
MAX_TURN = 1.0e6
"""Largest arc angle and heading magnitude (rad)."""
MIN_RADIUS = 1.0e-3
"""Smallest arc radius (m)."""
MIN_SPEED = 1.0e-6
"""Slowest leader (m/s)."""
MAX_SPEED = 1.0e3
"""Fastest leader (m/s)."""

# Segment row layout for the kernels.
SEG_S0, SEG_X0, SEG_Y0, SEG_PSI0, SEG_KAPPA, SEG_LENGTH, SEG_COS0, SEG_SIN0 = range(8)
SEG_SIZE = 8
LEADER_SIZE = 11  # eta_t, eta_t_dot, eta_t_ddot, cos psi_t, sin psi_t
_LINE_KAPPA = 1e-12  # below this |kappa| a segment is evaluated as a line


@dataclass(frozen=True)
class Line:
    """A straight segment of ``length`` metres."""

    length: float

    @property
    def curvature(self) -> float:
        return 0.0


@dataclass(frozen=True)
class Arc:
    """A circular arc of ``radius`` metres turning by ``angle`` radians.

    ``angle`` > 0 increases the heading: a turn to starboard (right, clockwise seen
    from above in the north-east-down frame); < 0 turns to port (left).
    """

    radius: float
    angle: float

    @property
    def length(self) -> float:
        return self.radius * abs(self.angle)

    @property
    def curvature(self) -> float:
        return math.copysign(1.0 / self.radius, self.angle)


@dataclass(frozen=True)
class Path:
    """A chain of :class:`Line` and :class:`Arc` segments traversed at ``speed`` m/s.

    Attributes:
        start: (x0, y0, psi0) in m, m, rad.
        segments: the segments in order.
        speed: leader speed U along the path (m/s).
    """

    start: tuple[float, float, float]
    segments: tuple[Line | Arc, ...]
    speed: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", tuple(float(v) for v in self.start))
        object.__setattr__(self, "segments", tuple(self.segments))
        if len(self.start) != 3 or not all(math.isfinite(v) for v in self.start):
            raise ValueError(
                f"path start must be three finite numbers (x, y, psi), got {self.start}"
            )
        x, y, psi = self.start
        if max(abs(x), abs(y)) > MAX_LENGTH or abs(psi) > MAX_TURN:
            raise ValueError(
                f"path start must be within {MAX_LENGTH:g} m and {MAX_TURN:g} rad of 0, "
                f"got {self.start}"
            )
        if not self.segments:
            raise ValueError("a path needs at least one segment")
        for i, seg in enumerate(self.segments):
            if isinstance(seg, Arc):
                if not (MIN_RADIUS <= seg.radius <= MAX_LENGTH):
                    raise ValueError(
                        f"segments[{i}]: arc radius must be in [{MIN_RADIUS:g}, {MAX_LENGTH:g}] "
                        f"m, got {seg.radius}"
                    )
                if not (seg.angle != 0 and abs(seg.angle) <= MAX_TURN):
                    raise ValueError(
                        f"segments[{i}]: arc angle must be non-zero and at most {MAX_TURN:g} rad "
                        f"in magnitude, got {seg.angle}"
                    )
            elif isinstance(seg, Line):
                if not (0 < seg.length <= MAX_LENGTH):
                    raise ValueError(
                        f"segments[{i}]: line length must be in (0, {MAX_LENGTH:g}] m, "
                        f"got {seg.length}"
                    )
            else:
                raise TypeError(f"segments[{i}] must be a Line or an Arc, got {type(seg).__name__}")
        if not (MIN_SPEED <= self.speed <= MAX_SPEED):
            raise ValueError(
                f"path speed must be in [{MIN_SPEED:g}, {MAX_SPEED:g}] m/s, got {self.speed}"
            )
        # the sum of bounded segments may still be absurd (or, unbounded, overflow to inf)
        if not self.length <= MAX_LENGTH:
            raise ValueError(
                f"the path is {self.length:.4g} m long; expected at most {MAX_LENGTH:g} m"
            )

    @property
    def length(self) -> float:
        """Total length (m)."""
        return sum(seg.length for seg in self.segments)

    @property
    def duration(self) -> float:
        """Time to traverse the path at ``speed`` (s)."""
        return self.length / self.speed

    def table(self) -> np.ndarray:
        """Segment table for the kernels: rows (s0, x0, y0, psi0, kappa, length, cos psi0,
        sin psi0)."""
        rows = np.empty((len(self.segments), SEG_SIZE))
        x, y, psi = self.start
        s0 = 0.0
        for i, seg in enumerate(self.segments):
            kappa, length = seg.curvature, seg.length
            rows[i] = (s0, x, y, psi, kappa, length, math.cos(psi), math.sin(psi))
            x, y, psi = _segment_pose(x, y, psi, kappa, length)
            s0 += length
        return rows

    def evaluate(self, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """eta_t, eta_t_dot, eta_t_ddot at time(s) t: arrays of shape (..., 3)."""
        table = self.table()
        t_arr = np.atleast_1d(np.asarray(t, dtype=float))
        out = np.empty((t_arr.size, LEADER_SIZE))
        for k, tk in enumerate(t_arr.ravel()):
            leader_state(table, table.shape[0], self.speed, tk, out[k])
        shape = np.shape(t) + (3,)
        return out[:, 0:3].reshape(shape), out[:, 3:6].reshape(shape), out[:, 6:9].reshape(shape)


def _segment_pose(x, y, psi, kappa, sigma):
    """Pose after ``sigma`` metres along a segment of curvature ``kappa`` from (x, y, psi)."""
    if abs(kappa) < _LINE_KAPPA:
        return x + sigma * math.cos(psi), y + sigma * math.sin(psi), psi
    psi1 = psi + kappa * sigma
    return (
        x + (math.sin(psi1) - math.sin(psi)) / kappa,
        y - (math.cos(psi1) - math.cos(psi)) / kappa,
        psi1,
    )


@kernel
def leader_state(table, n_seg, speed, t, out):
    """Write [eta_t, eta_t_dot, eta_t_ddot, cos psi_t, sin psi_t] (11 values) at time t (s).

    ``table`` rows are (s0, x0, y0, psi0, kappa, length, cos psi0, sin psi0); the first ``n_seg``
    rows are used. The segment holding arc length s = U t is found by a scan
    (paths have few segments); before 0 and past the end the first and last
    segments are extended.
    """
    s = speed * t
    k = 0
    while k < n_seg - 1 and s >= table[k + 1, SEG_S0]:
        k += 1
    sigma = s - table[k, SEG_S0]
    x0 = table[k, SEG_X0]
    y0 = table[k, SEG_Y0]
    psi0 = table[k, SEG_PSI0]
    kappa = table[k, SEG_KAPPA]
    psi = psi0 + kappa * sigma
    cp = math.cos(psi)
    sp = math.sin(psi)
    if abs(kappa) < _LINE_KAPPA:
        out[0] = x0 + sigma * table[k, SEG_COS0]
        out[1] = y0 + sigma * table[k, SEG_SIN0]
    else:
        out[0] = x0 + (sp - table[k, SEG_SIN0]) / kappa
        out[1] = y0 - (cp - table[k, SEG_COS0]) / kappa
    out[2] = psi
    out[3] = speed * cp
    out[4] = speed * sp
    out[5] = speed * kappa
    a = speed * speed * kappa
    out[6] = -a * sp
    out[7] = a * cp
    out[8] = 0.0
    out[9] = cp
    out[10] = sp


def paper_u_path() -> Path:
    """The paper's 'U' trajectory (Eq. 35) with a continuous heading.

    See docs/reading-of-the-paper.md#leader-heading.

    x = t, y = 50 for t < 40 pi; x = 40 pi + 20 sin 0.05t, y = 30 + 20 cos 0.05t
    for 40 pi <= t < 60 pi; x = 100 pi - t, y = 10 after. Heading 0, then
    turning at -0.05 rad/s, then -pi.
    """
    return Path(
        start=(0.0, 50.0, 0.0),
        segments=(Line(40 * math.pi), Arc(20.0, -math.pi), Line(40 * math.pi)),
        speed=1.0,
    )


def straight_line(start=(0.0, 0.0, 0.0), length: float = 300.0, speed: float = 1.0) -> Path:
    """A single straight segment."""
    return Path(start=start, segments=(Line(length),), speed=speed)


def circle(center=(0.0, 0.0), radius: float = 30.0, turns: float = 1.0, speed: float = 1.0) -> Path:
    """A circle to starboard (clockwise seen from above), starting west of ``center``
    (y = y_c - radius) heading north; ``center`` is (x, y) = (north, east) in m."""
    start = (center[0], center[1] - radius, 0.0)
    return Path(start=start, segments=(Arc(radius, 2 * math.pi * turns),), speed=speed)
