"""Clearance of a finished run, measured with Drake's own geometry queries.

For a run of a plant that holds a scene and the arm's collision geometry
(``systems.scene``), the monitor replays the logged postures q(t_k) of the
trace in a plant context and, for every pair (A, B) of the controller's
``models.collision.CollisionModel``, asks SceneGraph for the signed distance

    phi_AB(t_k) = QueryObject.ComputeSignedDistancePairClosestPoints(id_A, id_B).distance   (m)

positive apart, negative the penetration depth.  That query ignores collision
filters, so the robot's self pairs are measured although ``add_arm_collision``
excludes their contact.  Pairs of kind "scene" (robot shape, obstacle) and
"self" (two robot shapes) are reported apart: per kind the minimum over its
pairs at each sample, and the worst pair, its value and when.

Accuracy: Drake computes a sphere against a sphere, box, cylinder or capsule
in closed form and every other pair with FCL's GJK/EPA, which on separated
pairs stops early, above the true distance (by up to about 1e-3 m, rarely
1e-2 m, on the Panda; coal is exact there): a negative clearance is a real
contact, a near miss may read slightly too safe (docs/clearance.md).

Samples: every ``stride``-th logged sample, the last one always.  Each
sample costs one kinematics update plus one query per pair (Drake's GJK/EPA
through FCL for hulls; closed forms for spheres); measurements in
docs/clearance.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armstack.models.errors import ParameterError

__all__ = ["KINDS", "MeasuredClearance", "check_stride", "measure_clearance", "signed_distances"]

#: The kinds of pair, as ``models.collision.CollisionPair.kind``.
KINDS = ("scene", "self")


@dataclass(frozen=True)
class MeasuredClearance:
    """Drake's signed distances of every collision pair along a run.

    Attributes:
        t: [T] the sample times measured (s).
        names: [P] the pairs' names (``CollisionPair.name``), in the model's order.
        kinds: [P] each pair's kind, "scene" or "self".
        phi: [T, P] signed distance of each pair at each sample (m; < 0: penetration).
        stride: every how many logged samples one was measured.
    """

    t: np.ndarray
    names: tuple
    kinds: tuple
    phi: np.ndarray
    stride: int = 1

    def of_kind(self, kind: str) -> np.ndarray:
        """[T] the minimum over the pairs of ``kind`` at each sample (m); +inf where the kind has no pair.

        Raises:
            ParameterError: a kind other than "scene" or "self".
        """
        cols = self._columns(kind)
        return self.phi[:, cols].min(axis=1) if cols.size else np.full(len(self.t), np.inf)

    @property
    def min_scene(self) -> np.ndarray:
        """[T] the robot–scene clearance at each sample (m)."""
        return self.of_kind("scene")

    @property
    def min_self(self) -> np.ndarray:
        """[T] the robot's self clearance at each sample (m)."""
        return self.of_kind("self")

    def worst(self, kind: str) -> tuple[str | None, float, float | None]:
        """(pair name, phi (m), t (s)) of the smallest distance of any pair of
        ``kind`` over the run; (None, inf, None) where the kind has no pair."""
        cols = self._columns(kind)
        if not cols.size or not len(self.t):
            return None, float("inf"), None
        sub = self.phi[:, cols]
        k, j = np.unravel_index(int(np.argmin(sub)), sub.shape)
        return self.names[cols[j]], float(sub[k, j]), float(self.t[k])

    def summary(self) -> dict:
        """JSON-ready ``{"scene": {"min_m", "pair", "t_s"}, "self": {...}}``
        (None values for a kind without pairs), plus "samples" and "pairs" counts."""
        out = {}
        for kind in KINDS:
            pair, value, t = self.worst(kind)
            out[kind] = {"min_m": None if pair is None else value, "pair": pair, "t_s": t,
                         "pairs": int(self._columns(kind).size)}
        out["samples"] = int(len(self.t))
        out["stride"] = int(self.stride)
        return out

    def _columns(self, kind: str) -> np.ndarray:
        if kind not in KINDS:
            raise ParameterError(f"clearance kind: expected one of {', '.join(map(repr, KINDS))}, got {kind!r}")
        return np.flatnonzero(np.asarray(self.kinds) == kind)


def signed_distances(plant, plant_context, pairs, model_instance, qs) -> np.ndarray:
    """Drake's signed distance of each pair at each posture.

    Args:
        plant: a finalized ``MultibodyPlant`` connected to its SceneGraph.
        plant_context: its context inside a diagram context (the geometry
            query port must be connected); its positions are overwritten.
        pairs: [(name, kind, id_A, id_B)] (``systems.scene.PlantGeometry.pairs``).
        model_instance: the arm's ``ModelInstanceIndex``.
        qs: [T, nq] the arm's positions (rad).

    Returns:
        phi [T, P] (m).
    """
    qs = np.asarray(qs, dtype=float)
    ids = [(a, b) for _, _, a, b in pairs]
    phi = np.empty((len(qs), len(ids)))
    port = plant.get_geometry_query_input_port()
    for k, q in enumerate(qs):
        plant.SetPositions(plant_context, model_instance, q)
        query = port.Eval(plant_context)
        pair_distance = query.ComputeSignedDistancePairClosestPoints
        phi[k] = [pair_distance(a, b).distance for a, b in ids]
    return phi


def check_stride(stride) -> int:
    """``stride`` as an int >= 1.

    Raises:
        ParameterError: "clearance stride: expected an integer >= 1 ..., got 0".
    """
    if isinstance(stride, bool) or not isinstance(stride, (int, np.integer)) or stride < 1:
        raise ParameterError(f"clearance stride: expected an integer >= 1 (every how many logged samples), "
                             f"got {stride!r}")
    return int(stride)


def measure_clearance(loop, trace, *, stride: int = 1) -> MeasuredClearance:
    """The clearance of a finished run of ``loop`` (``systems.diagram.simulate``'s trace).

    Args:
        loop: a ``ClosedLoop`` built with a scene (``PlantScenario(scene=...)``).
        trace: its ``Trace`` (``trace.x`` [T, nx], ``trace.t`` [T]).
        stride: measure every ``stride``-th logged sample (the last always), an
            integer >= 1; 1 (the default) measures every one.

    Returns:
        The ``MeasuredClearance`` (``.summary()`` for a task's JSON).

    Raises:
        ParameterError: a loop without collision geometry, or a bad stride.
    """
    geometry = loop.geometry
    if geometry is None or not geometry.pairs:
        raise ParameterError(f"measure_clearance: {loop.diagram.get_name()!r} has no collision pairs; expected a "
                             f"loop built with PlantScenario(scene=...)")
    stride = check_stride(stride)
    n = len(trace.t)
    keep = np.unique(np.r_[np.arange(0, n, int(stride)), n - 1]) if n else np.zeros(0, dtype=int)
    context = loop.diagram.CreateDefaultContext()
    plant_context = loop.plant.GetMyMutableContextFromRoot(context)
    nq = loop.plant_arm.nq
    phi = signed_distances(loop.plant, plant_context, geometry.pairs, loop.model_instance, trace.x[keep, :nq])
    return MeasuredClearance(t=np.asarray(trace.t)[keep].copy(), names=tuple(p[0] for p in geometry.pairs),
                     kinds=tuple(p[1] for p in geometry.pairs), phi=phi, stride=int(stride))
