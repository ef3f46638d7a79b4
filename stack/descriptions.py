"""The descriptions of an arm's state constraints (what a user writes; the
rows they become are ``stack.constraints.ConstraintSet``'s): joint velocity
bounds, half-spaces on points of the arm, clearance of points from sphere
obstacles, and the points on the arm themselves (``ArmPoint``, ``arm_points``).
``Clearance`` (signed distances between collision shapes) is in
``stack.clearance``.  Positions in the world frame, metres, seconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armstack.models.checks import expect_int

__all__ = ["DEFAULT_MARGIN", "DEFAULT_WEIGHT", "MAX_BETWEEN_KNOTS", "MIN_SEGMENT", "ArmPoint", "HalfSpace", "Sphere", "SphereClearance",
           "VelocityBounds", "arm_points"]

#: Default clearance margin (m): a link's half-thickness plus a safety distance.
DEFAULT_MARGIN = 0.05
#: Default penalty weight of a description (per unit² of violation: m², (rad/s)²).
#: Against the tracking weights of ``experiments.catalogue`` (1e3 per rad² of
#: position error) it keeps a violation near 1e3 / 1e6 = 1 mm where the two pull apart.
DEFAULT_WEIGHT = 1e6
#: Largest ``SphereClearance.between_knots`` (s): a knot step of a second.
MAX_BETWEEN_KNOTS = 1.0
#: Segments between joint origins shorter than this (m) get no points (``arm_points``).
MIN_SEGMENT = 0.01


# ------------------------------------------------------------------ descriptions
@dataclass(frozen=True)
class ArmPoint:
    """A point fixed on the arm: p = (1 - s) p_F + s p_T + R_WF offset.

    Attributes:
        frame: frame F whose origin (and axes, for ``offset``) place the point.
        offset: [3] offset from F's origin in F's axes (m).
        toward: optional frame T: the point moves a fraction ``s`` of the way
            from F's origin to T's (T on F's body, or the next joint's origin).
        s: that fraction, in [0, 1].
        name: a label (default built from the fields).
    """

    frame: str
    offset: tuple = (0.0, 0.0, 0.0)
    toward: str | None = None
    s: float = 0.0
    name: str | None = None

    @property
    def label(self) -> str:
        if self.name:
            return self.name
        text = self.frame if self.toward is None else f"{self.frame}->{self.toward}@{self.s:.2f}"
        if np.any(np.asarray(self.offset, dtype=float) != 0):
            text += "+[" + ", ".join(f"{o:g}" for o in np.asarray(self.offset, dtype=float)) + "]"
        return text


@dataclass(frozen=True)
class Sphere:
    """A sphere obstacle: ``center`` [3] in the world frame (m), ``radius`` (m, >= 0)."""

    center: tuple
    radius: float
    name: str | None = None


@dataclass(frozen=True)
class VelocityBounds:
    """|v_i| <= fraction * limits_i (rad/s); ``limits`` [nv] default the URDF's
    velocity limits (``Arm.velocity_limits``), inf for no bound."""

    limits: tuple | None = None
    fraction: float = 1.0
    hard: bool = True
    weight: float = DEFAULT_WEIGHT
    name: str = "velocity"


@dataclass(frozen=True)
class HalfSpace:
    """n' p <= d for every point p in ``points`` (default: the ee frame's origin);
    ``normal`` [3] in the world frame (normalised), ``d`` (m)."""

    normal: tuple
    d: float
    points: tuple | None = None
    hard: bool = True
    weight: float = DEFAULT_WEIGHT
    name: str = "half_space"


@dataclass(frozen=True)
class SphereClearance:
    """|p - c| - r >= margin (m) for every point p in ``points`` (default
    ``arm_points(arm)``) and every sphere (c, r) in ``spheres`` (``Sphere``
    or (center, radius) pairs).

    ``between_knots`` (s, default 0: the knots only): the time step of the
    knots the rows are imposed at (an MPC's dt).  Then every point and sphere
    gets a second row that keeps the straight path of the point over a step,
    a chord of length L = |pdot| dt, clear of the sphere: both ends of a chord
    at distance >= sqrt(rho² + L²/4) from the centre keep all of it at >= rho
    (rho = r + margin), so the row is

        sqrt(rho² + (dt/2)² |pdot|²) - |p - c| <= 0,    pdot = J(q) v,

    a function of the state with exact derivatives (d(pdot)/dq from the
    compiled point kinematics).  Without it a point passing a sphere fast can
    cut between two knots that both hold: a chord sinks about L²/(8 rho) into
    the sphere, 2.5 mm at 3.75 m/s, dt = 10 ms, rho = 7 cm.  At most
    ``MAX_BETWEEN_KNOTS``; needs an arm of revolute and prismatic joints."""

    spheres: tuple
    points: tuple | None = None
    margin: float = DEFAULT_MARGIN
    hard: bool = True
    weight: float = DEFAULT_WEIGHT
    name: str = "clearance"
    between_knots: float = 0.0


def arm_points(arm, per_link: int = 3) -> tuple[ArmPoint, ...]:
    """Points along the arm's links: ``per_link`` points at s = 1/per_link, ...,
    1 on each segment between consecutive joint origins (in q order) and from
    the last joint to the end-effector frame; segments shorter than
    ``MIN_SEGMENT`` (measured at the reference posture; they are rigid) are
    skipped.

    Raises:
        ParameterError: per_link not an integer >= 1.
    """
    expect_int(per_link, "per_link", minimum=1)
    chain = list(arm.joint_names) + [arm.ee_frame]
    q = arm.reference_q
    points = []
    for a, b in zip(chain[:-1], chain[1:]):
        if np.linalg.norm(arm.frame_position(q, b) - arm.frame_position(q, a)) < MIN_SEGMENT:
            continue
        for j in range(1, per_link + 1):
            points.append(ArmPoint(a, toward=b, s=j / per_link))
    return tuple(points)
