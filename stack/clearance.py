"""Clearance between the arm's own collision geometry and a scene (and between
its links): one constraint row per pair of shapes, on signed distances.

``Clearance(scene, margin=0.02)`` is a description for
``stack.constraints.ConstraintSet`` like ``HalfSpace`` or ``SphereClearance``;
its rows are, for each pair (a, b) of ``models.collision.CollisionModel``
(the arm's shapes against every obstacle, kind "scene"; pairs of the arm's
own links, kind "self"):

    g = margin_kind - phi_ab(q)          (m)
    dg/dq = -dphi/dq = -n' (J_b(p_b) - J_a(p_a))

phi the signed distance of the pair (negative in penetration), p_a, p_b its
witness points and n the unit normal from a to b, J_*(p) the Jacobian of
the witness point fixed on its link (``CollisionModel.distances_along``).

Pairs farther apart than ``activation`` (m) at the linearisation point are
left out of the QP: their distance is not queried, only bounded from below by
bounding volumes, and the row holds that bound with a zero gradient (so it
is inactive: 0 dx <= margin - bound < 0 never binds, and the dense backend's
row screening drops it).  Every step evaluates the rows again at the solved
plan (``MPCInfo.worst_violation``, ``worst_pair``): a pair that came closer
than ``activation`` is queried exactly there and enters the next step's QP.
``activation`` should exceed the distance a link moves over the horizon.

The pair with the smallest distance (``ConstraintSet.worst_pair``) and the
number of pairs within the activation distance are reported in ``MPCInfo``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armstack.models.checks import expect_number, expect_option
from armstack.models.errors import ParameterError

__all__ = ["Clearance", "ClearanceRows", "DEFAULT_ACTIVATION", "DEFAULT_CLEARANCE_MARGIN", "MAX_ACTIVATION"]

#: Default clearance margin between real geometry (m).
DEFAULT_CLEARANCE_MARGIN = 0.02
#: Default activation distance (m): pairs farther apart are left out of a QP.
DEFAULT_ACTIVATION = 0.15
#: The largest activation distance (m) and margin taken.
MAX_ACTIVATION = 10.0


@dataclass(frozen=True)
class Clearance:
    """Signed distance >= margin between the arm's collision shapes and the
    scene's obstacles, and (``self_collision``) between its own links.

    Attributes:
        scene: a ``models.scene.Scene`` (or None: self-collision only).
        margin: the smallest distance allowed between the arm and an obstacle (m, >= 0).
        self_collision: add the arm's self pairs (every pair of links except
            adjacent ones and those its SRDF disables).
        self_margin: the margin of the self pairs (m; default ``margin``).
        activation: pairs farther apart than this (m, >= the margins) are left
            out of the QP (module docstring).
        approximation: "hull" (the links' convex hulls) or "spheres" (a few
            spheres containing each hull: faster, conservative).
        srdf: "auto" (the arm's SRDF), a path, or None (drop the pairs in
            contact at the reference posture).
        disabled_pairs: (link, link) pairs left out.
        hard, weight, name: as every description (``stack.constraints``).
    """

    scene: object = None
    margin: float = DEFAULT_CLEARANCE_MARGIN
    self_collision: bool = True
    self_margin: float | None = None
    activation: float = DEFAULT_ACTIVATION
    approximation: str = "hull"
    srdf: object = "auto"
    disabled_pairs: tuple = ()
    hard: bool = True
    weight: float = 1e6
    name: str = "collision"


class ClearanceRows:
    """The rows of one ``Clearance`` on one arm: its ``CollisionModel`` and the
    per-row margins (m).

    Raises:
        TypeError: a scene that is not a ``models.scene.Scene``.
        ParameterError: a margin or activation out of range, an unknown approximation.
        SpecError: no pair at all (no scene and no self-collision).
    """

    def __init__(self, arm, c: Clearance, start: int = 0):
        from armstack.models.collision import CollisionModel
        from armstack.models.errors import SpecError
        from armstack.models.scene import Scene

        if c.scene is not None and not isinstance(c.scene, Scene):
            raise TypeError(f"{c.name}: scene: expected a models.scene.Scene or None, got {c.scene!r}")
        margin = _distance(c.margin, f"{c.name}: margin")
        self_margin = margin if c.self_margin is None else _distance(c.self_margin, f"{c.name}: self_margin")
        activation = _distance(c.activation, f"{c.name}: activation")
        if activation < max(margin, self_margin if c.self_collision else 0.0):
            raise ParameterError(f"{c.name}: activation: expected a distance >= the margins ({margin:g} m, "
                                 f"self {self_margin:g} m), got {c.activation!r}")
        approximation = expect_option(c.approximation, ("hull", "spheres"), f"{c.name}: approximation")
        self.model = CollisionModel(arm, c.scene, self_collision=bool(c.self_collision), srdf=c.srdf,
                                    disabled_pairs=tuple(c.disabled_pairs), approximation=approximation)
        if not self.model.n_pairs:
            raise SpecError(f"{c.name}: no pair of shapes to keep apart (scene {c.scene!r}, self_collision "
                            f"{c.self_collision!r}): expected a scene with obstacles or self-collision pairs")
        self.kinds = np.asarray(self.model.kinds)
        self.margins = np.where(self.kinds == "self", self_margin, margin)
        self.activation = activation
        self.names = tuple(f"{c.name}: {p.name}" for p in self.model.pairs)
        self.pair_names = tuple(p.name for p in self.model.pairs)
        self.nq = arm.nq
        #: the rows' indices in their ConstraintSet (from ``start``)
        self.rows = np.arange(start, start + len(self.names))

    @property
    def m(self) -> int:
        return len(self.names)

    def fill(self, xs, rows, g, G, jacobians: bool):
        """Write the rows ``rows`` [m] of g [K, m_all] (and G [K, m_all, nx]) at xs [K, nx]."""
        qs = np.ascontiguousarray(xs[:, : self.nq])
        phi, J, _ = self.model.distances_along(qs, jacobians=jacobians, activation=self.activation)
        g[:, rows] = self.margins[None, :] - phi
        if jacobians:
            G[:, rows, :] = 0.0
            G[:, rows, : self.nq] = -J

    def distances(self, xs) -> np.ndarray:
        """phi [K, m] at xs [K, nx] (m; pairs beyond the activation distance hold a lower bound)."""
        phi, _, _ = self.model.distances_along(np.ascontiguousarray(xs[:, : self.nq]), activation=self.activation)
        return phi


def _distance(value, name: str) -> float:
    x = expect_number(value, name, nonneg=True, unit=" (m)")
    if x > MAX_ACTIVATION:
        raise ParameterError(f"{name}: expected a distance in [0, {MAX_ACTIVATION:g}] m, got {value!r}")
    return x
