"""State constraints of an arm, their evaluation along a trajectory and their
linearisation: joint velocity bounds, half-spaces on points of the arm,
clearance from sphere obstacles, and (``Clearance``, ``stack.clearance``)
signed distances between the arm's own collision geometry and a scene.

Every constraint is written g(x) <= 0, one row per scalar condition, with
x = [q, v] [nx] (nq = nv):

    velocity bounds     g = [ v_i - vmax_i ;  -v_i - vmax_i ]              (rad/s)
    half-space          g = n' p(q) - d              for each point p      (m)
    sphere clearance    g = margin - (|p(q) - c| - r)  for each sphere (c, r)
                                                     and each point p      (m)
    collision           g = margin - phi_ab(q)       for each pair (a, b) of shapes (m)

A ``ConstraintSet`` stacks the rows of a list of descriptions for one arm in
a fixed order (``names`` labels each row); its number of rows ``m`` never
changes, so a QP built on it keeps its sparsity.  Along a trajectory
xs [K, nx] it gives

    evaluate(xs)   -> g [K, m]
    linearize(xs)  -> (g [K, m], G [K, m, nx]),   G_k = dg/dx at xs[k]
    rows(xs)       -> (G [K, m, nx], h [K, m]),   h_k = -g(xs[k])

so that, for a deviation dx_k = x_k - xs[k] from a predicted trajectory, the
linearised constraint is ``G_k dx_k <= h_k`` (first order: g(xs[k] + dx_k) =
g(xs[k]) + G_k dx_k + O(|dx_k|²)).  Each row depends on q only (half-space,
clearance: G's v columns are zero) or on v only (velocity: one entry ±1);
``pattern`` [m, nx] gives the structural non-zeros.  ``hard`` [m] and
``weights`` [m] carry each row's description: a hard row is a constraint
(a QP row without slack), a soft one a penalised violation (slack, or a
penalty cost such as ``stack.costs.ConstraintPenalty``) whose penalty weight
is ``weights``.

Descriptions (what a Drake user would expect: positions in the world frame,
metres, seconds):

- ``VelocityBounds(limits=None, fraction=1.0)``: |v_i| <= fraction *
  limits_i; by default the limits are the URDF's (``Arm.velocity_limits``);
  joints without a limit (inf) get no rows.
- ``HalfSpace(normal, d, points=None)``: n' p <= d, n [3] in the world frame
  (normalised, so g is a distance in metres) and d (m), for each ``ArmPoint``
  in ``points`` (default: the end-effector frame's origin).  "Stay above the
  table at z = h" is ``HalfSpace((0, 0, -1), -h)``.
- ``SphereClearance(spheres, points=None, margin=0.05)``: the signed distance
  |p - c| - r of each point to each ``Sphere(center, radius)`` (world frame,
  m) stays >= margin.  The margin (default 5 cm) stands for the link's own
  thickness plus a safety distance: the points are on the links' centre lines.
- An ``ArmPoint(frame, offset=(0, 0, 0), toward=None, s=0.0)`` is a point
  fixed on the arm: the origin of ``frame`` plus ``offset`` [3] (m, in the
  frame's own axes), moved a fraction s of the way to the origin of the frame
  ``toward`` (on the same body, or its child joint's origin):
  p = (1 - s) p_F + s p_T + R_WF offset.
- The default points of a clearance (``arm_points``): on every link, between
  the origins of consecutive joints (and from the last joint to the
  end-effector frame), ``per_link`` = 3 points at s = 1/3, 2/3, 1; segments
  shorter than 1 cm are skipped.  A joint's origin is fixed on its parent's
  body, so these are exact rigid points of the links.

Each description is hard (``hard=True``, default) or soft, and has a penalty
``weight`` (used for the soft rows of a QP and by the nonlinear MPC's
penalties, ``stack.nmpc``).

Positions and Jacobians come from ``models.Arm`` (``frame_position``,
``frames_along``: the analytic LOCAL_WORLD_ALIGNED Jacobians of Pinocchio), never finite differences.  An
offset point adds -[R_WF offset]x J_w to the translational rows J_v.  Where a
point lies exactly at a sphere's centre, the distance has no gradient; the
direction +z is used there.  The rows and their Jacobians at all knots are
filled in one compiled pass (``stack._constraint_kernels.constraint_rows``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from armstack.models.checks import expect_number, expect_numbers
from armstack.models.errors import LimitError, NonFiniteError, ParameterError, ShapeError, SpecError
from armstack.stack import _constraint_kernels
from armstack.stack.clearance import Clearance, ClearanceRows
from armstack.stack.descriptions import (MAX_BETWEEN_KNOTS, ArmPoint, HalfSpace, Sphere, SphereClearance,
                                         VelocityBounds, arm_points)

__all__ = ["ArmPoint", "Clearance", "ConstraintSet", "HalfSpace", "Sphere", "SphereClearance", "VelocityBounds",
           "arm_points"]


# ------------------------------------------------------------------ the stacked rows
@dataclass
class _Points:
    """Resolved points: frame ids, weights and offsets, for vectorised kinematics."""

    labels: list = field(default_factory=list)
    frame: list = field(default_factory=list)
    toward: list = field(default_factory=list)
    s: list = field(default_factory=list)
    offset: list = field(default_factory=list)


class ConstraintSet:
    """The rows g(x) <= 0 of a list of constraint descriptions on one arm.

    Args:
        arm: the ``models.Arm`` (its own kinematics; the controller's model).
        constraints: ``VelocityBounds``, ``HalfSpace``, ``SphereClearance``,
            ``Clearance`` descriptions, stacked in this order.

    Attributes:
        m: number of rows.  names: [m] row labels.  group: [m] index of the
        description each row comes from.  hard: [m] bool.  weights: [m]
        penalty weights.  pattern: [m, nx] structural non-zeros of G.
        kinds: [len(constraints)] "velocity" / "half_space" / "clearance" / "collision".

    Raises:
        TypeError: an entry that is not a description.
        UnknownNameError: a frame the arm does not have.
        ShapeError, NonFiniteError: a normal, centre, offset or limits of the
            wrong size or not finite.
        ParameterError: a negative radius or margin, a weight <= 0, a fraction
            outside (0, 1], an s outside [0, 1].
        LimitError: a velocity limit <= 0 or NaN.
        SpecError: a zero normal, an empty list of points or spheres.
    """

    def __init__(self, arm, constraints=()):
        self.arm = arm
        self.nq, self.nv = arm.nq, arm.nv
        self.nx = arm.nq + arm.nv
        self.descriptions = tuple(constraints)
        self._pts = _Points()
        self._point_index: dict = {}
        names, group, hard, weights, kinds = [], [], [], [], []
        # Row kinds, as index arrays into the rows (filled by the builders below).
        self._vel_rows, self._vel_joint, self._vel_sign, self._vel_limit = [], [], [], []
        self._hs_rows, self._hs_point, self._hs_normal, self._hs_d = [], [], [], []
        self._cl_rows, self._cl_point, self._cl_center, self._cl_reach, self._cl_margin = [], [], [], [], []
        # SphereClearance rows between knots (``_between_knots``): row, point, centre, reach, h.
        self._chord = ([], [], [], [], [])
        self._collision = []  # (row indices, stack.clearance.ClearanceRows) of each Clearance
        for gi, c in enumerate(self.descriptions):
            if not isinstance(c, (VelocityBounds, HalfSpace, SphereClearance, Clearance)):
                raise TypeError(f"constraints[{gi}]: expected a VelocityBounds, HalfSpace, SphereClearance or "
                                f"Clearance, got {c!r}")
            weight = expect_number(c.weight, f"{c.name}: weight", positive=True)
            start = len(names)
            if isinstance(c, VelocityBounds):
                kinds.append("velocity")
                self._velocity_rows(c, names)
            elif isinstance(c, HalfSpace):
                kinds.append("half_space")
                self._half_space_rows(c, names)
            elif isinstance(c, Clearance):  # pairs of collision shapes (stack.clearance)
                kinds.append("collision")
                rows = ClearanceRows(self.arm, c, start=len(names))
                self._collision.append((rows.rows, rows))
                names += rows.names
            else:
                kinds.append("clearance")
                self._clearance_rows(c, names)
            n = len(names) - start
            group += [gi] * n
            hard += [bool(c.hard)] * n
            weights += [weight] * n
        self.m = len(names)
        self.names = tuple(names)
        self.kinds = tuple(kinds)
        self.group = np.array(group, dtype=int)
        self.hard = np.array(hard, dtype=bool)
        self.weights = np.array(weights, dtype=float)
        for attr in ("_vel_rows", "_vel_joint", "_hs_rows", "_hs_point", "_cl_rows", "_cl_point"):
            setattr(self, attr, np.array(getattr(self, attr), dtype=int))
        self._vel_sign = np.array(self._vel_sign, dtype=float)
        self._vel_limit = np.array(self._vel_limit, dtype=float)
        self._hs_normal = np.array(self._hs_normal, dtype=float).reshape(-1, 3)
        self._hs_d = np.array(self._hs_d, dtype=float)
        self._cl_center = np.array(self._cl_center, dtype=float).reshape(-1, 3)
        self._cl_reach = np.array(self._cl_reach, dtype=float)  # r + margin
        self._cl_margin = np.array(self._cl_margin, dtype=float)
        self._chord = tuple(np.array(a, dtype=t) for a, t in zip(self._chord, (int, int, float, float, float)))
        self._chord[2].shape = (-1, 3)
        p = self._pts
        self.point_labels = tuple(p.labels)
        self._p_frame = np.array(p.frame, dtype=int)
        self._p_toward = np.array(p.toward, dtype=int)
        self._p_s = np.array(p.s, dtype=float)
        self._p_offset = np.array(p.offset, dtype=float).reshape(-1, 3)
        self._p_has_offset = np.any(self._p_offset != 0, axis=1)
        # Frames whose kinematics a knot needs (ids into arm.frame_names), and the
        # rows of each point's frames in that list.
        needed = sorted(set(p.frame) | {t for t in p.toward if t >= 0})
        self._frames = [self.arm.frame_names[i] for i in needed]
        self._frame_row = {fi: j for j, fi in enumerate(needed)}
        self._angular = {fi for fi, has in zip(p.frame, self._p_has_offset) if has}
        #: Frames whose origins place every point, in the order of the ``frame_p``
        #: arguments of ``evaluate``/``linearize``.
        self.frames = tuple(self._frames)
        #: Whether some point has an offset (then the frames' rotations are needed
        #: and the rows are always computed from the arm's own kinematics).
        self.needs_rotation = bool(self._p_has_offset.any())
        # p_points = A p_frames (+ R offset): A [n_points, n_frames].
        A = np.zeros((len(p.labels), len(needed)))
        for j in range(len(p.labels)):
            A[j, self._frame_row[p.frame[j]]] += 1.0 - p.s[j]
            if p.toward[j] >= 0:
                A[j, self._frame_row[p.toward[j]]] += p.s[j]
        self._A = A
        # The compiled kernel's row tables, and stand-ins for the arrays a call does not read.
        self._tables = (self._vel_rows, self._vel_joint, self._vel_sign, self._vel_limit, self._hs_rows,
                        self._hs_point, self._hs_normal, self._hs_d, self._cl_rows, self._cl_point, self._cl_center,
                        self._cl_reach)
        self._has_points = bool(len(self._hs_rows) or len(self._cl_rows))
        self._unused_P, self._unused_J = np.zeros((1, 1, 3)), np.zeros((1, 1, 3, self.nv))
        self._unused_G = np.zeros((1, 1, 1))
        pattern = np.zeros((self.m, self.nx), dtype=bool)
        pattern[self._vel_rows, self.nq + self._vel_joint] = True
        pattern[np.r_[self._hs_rows, self._cl_rows].astype(int), : self.nq] = True
        pattern[self._chord[0]] = True  # on q and v
        self._chord_plan = self._point_plan() if len(self._chord[0]) else None
        for rows, _ in self._collision:
            pattern[rows, : self.nq] = True
        self.pattern = pattern
        #: The rows of the ``Clearance`` descriptions (pairs of collision shapes), their margins (m) and kinds.
        self.collision_rows, self.collision_margins, self.collision_kinds = (
            np.concatenate([getattr(c, a) for r, c in self._collision] or [np.zeros(0, t)])
            for a, t in (("rows", int), ("margins", float), ("kinds", str)))

    # ---------------------------------------------------------------- building
    def _point(self, point, where: str) -> int:
        """Index of ``point`` (an ``ArmPoint`` or a frame name) among the resolved points."""
        if isinstance(point, str):
            point = ArmPoint(point)
        if not isinstance(point, ArmPoint):
            raise TypeError(f"{where}: expected an ArmPoint or a frame name, got {point!r}")
        names = self.arm.frame_names
        self.arm.frame_id(point.frame)  # UnknownNameError naming the frame
        offset = expect_numbers(point.offset, 3, f"{where}: offset", unit=" (m)")
        s = expect_number(point.s, f"{where}: s")
        if not 0.0 <= s <= 1.0:
            raise ParameterError(f"{where}: s: expected a fraction in [0, 1], got {point.s!r}")
        toward = -1
        if point.toward is not None:
            self.arm.frame_id(point.toward)
            toward = names.index(point.toward)
        key = (point.frame, tuple(offset), point.toward, s)
        if key not in self._point_index:
            p = self._pts
            self._point_index[key] = len(p.labels)
            p.labels.append(point.label)
            p.frame.append(names.index(point.frame))
            p.toward.append(toward)
            p.s.append(s if toward >= 0 else 0.0)
            p.offset.append(offset)
        return self._point_index[key]

    def _points(self, points, default, where: str) -> list[int]:
        points = default if points is None else tuple(points)
        if not points:
            raise SpecError(f"{where}: points: expected at least one point on the arm, got {points!r}")
        return [self._point(p, f"{where}: points[{i}]") for i, p in enumerate(points)]

    def _velocity_rows(self, c: VelocityBounds, names):
        arm = self.arm
        limits = arm.velocity_limits if c.limits is None else c.limits
        lim = expect_numbers(limits, arm.nv, f"{c.name}: limits", unit=" (rad/s)", finite=False)
        bad = np.isnan(lim) | (lim <= 0)
        if bad.any():
            i = int(np.argmax(bad))
            raise LimitError(f"{c.name}: limits[{i}] ({arm.joint_names[i]}): expected a velocity limit > 0 "
                             f"(rad/s, inf for none), got {float(lim[i])!r}")
        fraction = expect_number(c.fraction, f"{c.name}: fraction")
        if not 0.0 < fraction <= 1.0:
            raise ParameterError(f"{c.name}: fraction: expected a number in (0, 1], got {c.fraction!r}")
        for i in np.flatnonzero(np.isfinite(lim)):
            for sign, side in ((1.0, "max"), (-1.0, "min")):
                self._vel_rows.append(len(names))
                self._vel_joint.append(int(i))
                self._vel_sign.append(sign)
                self._vel_limit.append(fraction * lim[i])
                names.append(f"{c.name}: {arm.joint_names[i]} {side}")

    def _half_space_rows(self, c: HalfSpace, names):
        raw = expect_numbers(c.normal, 3, f"{c.name}: normal", unit=" (m)")
        d = expect_number(c.d, f"{c.name}: d", unit=" (m)")
        # Normalise in two steps, by the largest entry and then by the norm, so
        # that squaring neither a huge entry (1e308**2 = inf) nor a tiny one
        # (1e-200**2 = 0) decides: only an exactly zero normal is zero.
        big = float(np.max(np.abs(raw)))
        if big == 0.0:
            raise SpecError(f"{c.name}: normal: expected a non-zero vector, got {raw.tolist()!r}")
        n = raw / big
        norm = float(np.linalg.norm(n))
        n, d = n / norm, d / big / norm
        if not (np.all(np.isfinite(n)) and np.isfinite(d)):
            raise SpecError(f"{c.name}: the plane n' p <= d with normal {raw.tolist()!r} and d = {c.d!r} has no finite "
                            f"normalised form (d / |n| = {d!r}): expected |d| / |normal| to be a finite distance (m)")
        for j in self._points(c.points, (self.arm.ee_frame,), c.name):
            self._hs_rows.append(len(names))
            self._hs_point.append(j)
            self._hs_normal.append(n)
            self._hs_d.append(d)
            names.append(f"{c.name}: {self._pts.labels[j]}")

    def _clearance_rows(self, c: SphereClearance, names):
        margin = expect_number(c.margin, f"{c.name}: margin", nonneg=True, unit=" (m)")
        spheres = tuple(c.spheres) if c.spheres is not None else ()
        if not spheres:
            raise SpecError(f"{c.name}: spheres: expected at least one Sphere(center, radius), got {c.spheres!r}")
        resolved = []
        for i, sph in enumerate(spheres):
            if isinstance(sph, Sphere):
                center, radius, label = sph.center, sph.radius, sph.name or f"sphere {i}"
            else:
                try:
                    center, radius = sph
                except (TypeError, ValueError) as exc:
                    raise SpecError(f"{c.name}: spheres[{i}]: expected a Sphere or (center, radius), "
                                    f"got {sph!r}") from exc
                label = f"sphere {i}"
            center = expect_numbers(center, 3, f"{c.name}: spheres[{i}].center", unit=" (m)")
            radius = expect_number(radius, f"{c.name}: spheres[{i}].radius", nonneg=True, unit=" (m)")
            resolved.append((center, radius, label))
        points = self._points(c.points, arm_points(self.arm), c.name)
        h = 0.5 * expect_number(c.between_knots, f"{c.name}: between_knots", nonneg=True, unit=" (s)")
        if h > 0.5 * MAX_BETWEEN_KNOTS:
            raise ParameterError(f"{c.name}: between_knots: expected the knots' time step in [0, {MAX_BETWEEN_KNOTS:g}] "
                                 f"s, got {c.between_knots!r}")
        for center, radius, label in resolved:
            for j in points:
                self._cl_rows.append(len(names))
                self._cl_point.append(j)
                self._cl_center.append(center)
                self._cl_reach.append(radius + margin)
                self._cl_margin.append(margin)
                names.append(f"{c.name}: {self._pts.labels[j]} / {label}")
        for center, radius, label in resolved if h > 0 else ():
            for j in points:
                for column, value in zip(self._chord, (len(names), j, center, radius + margin, h)):
                    column.append(value)
                names.append(f"{c.name}: {self._pts.labels[j]} / {label} between knots")

    # ---------------------------------------------------------------- kinematics
    def _check_xs(self, xs) -> np.ndarray:
        xs = np.asarray(xs, dtype=float)
        if xs.ndim == 1:
            xs = xs[None]
        if xs.ndim != 2 or xs.shape[1] != self.nx:
            raise ShapeError(f"xs: expected (K, {self.nx}), got {np.shape(xs)}")
        if not np.all(np.isfinite(xs)):
            k = int(np.argmax(~np.all(np.isfinite(xs), axis=1)))
            raise NonFiniteError(f"xs: expected finite states, got {xs[k].tolist()!r} at knot {k}")
        return xs

    def _frame_kinematics(self, xs, jacobians: bool):
        """The arm's own kinematics at xs [K, nx]: frame origins Pf [K, nf, 3]
        (m), with ``jacobians`` their dPf/dq [K, nf, 3, nv], and for the points
        with an offset their terms R_WF offset [K, n_points, 3] (and
        -[R_WF offset]x J_w [K, n_points, 3, nv]), zero elsewhere."""
        arm, nq, nv = self.arm, self.nq, self.nv
        K, nf, n = len(xs), len(self._frames), len(self.point_labels)
        Pf, Jf = np.zeros((K, nf, 3)), (np.zeros((K, nf, 3, nv)) if jacobians else None)
        Ro, JRo = np.zeros((K, n, 3)), (np.zeros((K, n, 3, nv)) if jacobians else None)
        with_offset = np.flatnonzero(self._p_has_offset)
        if not self._angular:
            # No offsets: every frame (and its Jacobian) at every knot in one
            # compiled pass of the arm's own kinematics.
            kin = arm.frames_along(xs[:, :nq], self._frames, jacobian=jacobians)
            Pf, Jf = kin if jacobians else (kin, None)
            return Pf, Jf, Ro, JRo
        rows = list(self._frame_row)  # arm.frame_names indices, in row order
        for k, x in enumerate(xs):
            q = x[:nq]
            rot, jw = {}, {}
            if not jacobians:
                Pf[k], R = arm.frame_position(q, self._frames, rotation=True)  # one forward kinematics pass
                rot = {fi: R[j] for j, fi in enumerate(rows) if fi in self._angular}
            else:
                for j, (fi, name) in enumerate(zip(rows, self._frames)):
                    if fi in self._angular:
                        Pf[k, j], J6, rot[fi] = arm.frame_position(q, name, jacobian=True, rotation=True)
                        Jf[k, j], jw[fi] = J6[:3], J6[3:]
                    else:
                        Pf[k, j], Jf[k, j] = arm.frame_position(q, name, jacobian=True)
            for i in with_offset:
                fi = self._p_frame[i]
                r = rot[fi] @ self._p_offset[i]
                Ro[k, i] = r
                if jacobians:
                    JRo[k, i] = -_skew(r) @ jw[fi]  # d(R r)/dt = omega x (R r)
        return Pf, Jf, Ro, JRo

    def point_positions(self, q, jacobians: bool = False):
        """World positions of the points at q [nq]: P [n_points, 3] (m), and
        with ``jacobians`` also dP/dq [n_points, 3, nv] (``point_labels`` order)."""
        x = np.concatenate((np.asarray(q, dtype=float), np.zeros(self.nv)))
        P, JP = self._points_at(self._check_xs(x), None, None, jacobians)
        return (P[0], JP[0]) if jacobians else P[0]

    def _points_at(self, xs, frame_p, frame_J, jacobians: bool):
        """(P [K, n_points, 3], JP [K, n_points, 3, nv] or None): from the given
        frame origins (frame_p [K, nf, 3], frame_J [K, nf, 3, nv], in ``frames``
        order) where there are no offsets, else from the arm's kinematics."""
        K, nv = len(xs), self.nv
        if not len(self.point_labels):
            return np.zeros((K, 0, 3)), (np.zeros((K, 0, 3, nv)) if jacobians else None)
        if frame_p is None or self.needs_rotation or (jacobians and frame_J is None):
            Pf, Jf, Ro, JRo = self._frame_kinematics(xs, jacobians)
        else:
            Pf, Jf, Ro, JRo = np.asarray(frame_p, dtype=float), frame_J, 0.0, 0.0
            if Pf.shape != (K, len(self._frames), 3):
                raise ShapeError(f"frame_p: expected ({K}, {len(self._frames)}, 3), got {Pf.shape}")
        P = np.matmul(self._A, Pf) + Ro  # p_points = A p_frames, knot by knot
        JP = None
        if jacobians:
            JP = np.matmul(self._A, Jf.reshape(K, Jf.shape[1], -1)).reshape(K, -1, 3, nv) + JRo
        return P, JP

    # ---------------------------------------------------------------- rows
    def evaluate(self, xs, frame_p=None) -> np.ndarray:
        """g [K, m] at the states xs [K, nx] (or one state [nx]: [1, m]).

        Args:
            xs: [K, nx] states.
            frame_p: optional [K, len(frames), 3] world origins (m) of
                ``frames`` at xs, already computed (e.g. a rollout's tracked
                frames); used when no point has an offset.
        """
        xs = self._check_xs(xs)
        g, _ = self._rows(xs, frame_p, None, False)
        return g

    def linearize(self, xs, frame_p=None, frame_J=None) -> tuple[np.ndarray, np.ndarray]:
        """(g [K, m], G [K, m, nx]) at the states xs [K, nx]: the rows and
        their exact derivatives dg/dx (``frame_p``, ``frame_J`` [K, nf, 3, nv]:
        optional precomputed frame origins and their dp/dq, see ``evaluate``)."""
        xs = self._check_xs(xs)
        return self._rows(xs, frame_p, frame_J, True)

    def rows(self, xs) -> tuple[np.ndarray, np.ndarray]:
        """(G [K, m, nx], h = -g [K, m]): G_k dx_k <= h_k linearised about xs [K, nx]."""
        g, G = self.linearize(xs)
        return G, -g

    def violation(self, xs) -> np.ndarray:
        """[K] worst row max(0, g) per knot (m or rad/s; 0 when all hold)."""
        g = self.evaluate(xs)
        return np.maximum(g.max(axis=1, initial=-np.inf), 0.0) if self.m else np.zeros(len(g))

    def clearance(self, xs) -> np.ndarray:
        """[K] smallest signed distance (m) over the clearance rows: |p - c| - r of
        the points and spheres, and the collision pairs' distances (the margins
        not subtracted); inf without such rows."""
        xs = self._check_xs(xs)
        rows = np.r_[self._cl_rows, self.collision_rows].astype(int)
        margins = np.r_[self._cl_margin, self.collision_margins]
        if not len(rows):
            return np.full(len(xs), np.inf)
        # g = margin + r - |p - c| (g = margin - phi), so the distance is margin - g.
        return np.min(margins[None, :] - self.evaluate(xs)[:, rows], axis=1)

    def worst_pair(self, g) -> tuple[str, float]:
        """(name, distance (m)) of the collision pair closest over the rows g
        [K, m] (``evaluate``'s), or ("", inf) without ``Clearance`` rows."""
        if not len(self.collision_rows):
            return "", float("inf")
        d = self.collision_margins[None, :] - np.asarray(g)[:, self.collision_rows]
        k, j = np.unravel_index(int(np.argmin(d)), d.shape)
        return self.names[self.collision_rows[j]], float(d[k, j])

    def _rows(self, xs, frame_p, frame_J, jacobians: bool):
        """(g [K, m], G [K, m, nx] or None) at xs [K, nx], in one compiled pass
        (``_constraint_kernels.constraint_rows``) over the frames' kinematics:
        the given ``frame_p``/``frame_J`` where there are no offsets, else the
        arm's own (``_frame_kinematics``, with the offsets' terms)."""
        K = len(xs)
        xs = np.ascontiguousarray(xs)
        g = np.empty((K, self.m))
        G = np.empty((K, self.m, self.nx)) if jacobians else self._unused_G
        Pf, Jf, Ro, JRo, offsets = self._unused_P, self._unused_J, self._unused_P, self._unused_J, False
        if self._has_points:
            if self.needs_rotation:
                Pf, Jf, Ro, JRo = self._frame_kinematics(xs, jacobians)
                offsets = True
            elif frame_p is None or (jacobians and frame_J is None):
                kin = self.arm.frames_along(xs[:, : self.nq], self._frames, jacobian=jacobians)
                Pf, Jf = kin if jacobians else (kin, None)
            else:
                shape = (K, len(self._frames), 3)
                Pf = np.ascontiguousarray(frame_p, dtype=float)
                if Pf.shape != shape:
                    raise ShapeError(f"frame_p: expected {shape}, got {Pf.shape}")
                if jacobians:
                    Jf = np.ascontiguousarray(frame_J, dtype=float)
                    if Jf.shape != shape + (self.nv,):
                        raise ShapeError(f"frame_J: expected {shape + (self.nv,)}, got {Jf.shape}")
            if Jf is None or not jacobians:
                Jf = self._unused_J
            if JRo is None:
                JRo = self._unused_J
        _constraint_kernels.constraint_rows(xs, self.nq, Pf, Jf, Ro, JRo, offsets, self._A, jacobians, *self._tables,
                                            g, G)
        if len(self._chord[0]):
            self._between_knots(xs, g, G, jacobians)
        for rows, clearance in self._collision:
            clearance.fill(xs, rows, g, G, jacobians)
        return g, (G if jacobians else None)

    def _point_plan(self):
        """(plan, B): rigid anchors of the compiled point kinematics
        (``CompiledModel.point_velocities_along``) -- the frames, then one per
        point with an offset (its frame's joint, the offset moved into the joint
        frame) -- and B [n_points, n_anchors] with points = B anchors."""
        arm, comp = self.arm, self.arm.compiled
        if comp.rigid_body is None:
            raise SpecError(f"{arm.name}: between_knots needs the compiled kinematics (revolute and prismatic "
                            "joints); this arm has a joint they do not take")
        anchors = [comp.anchor(arm.frame_id(f)) for f in self._frames]
        B = np.zeros((len(self.point_labels), len(anchors) + int(self._p_has_offset.sum())))
        B[:, : len(anchors)] = self._A
        for i in np.flatnonzero(self._p_has_offset):
            fid = int(self._p_frame[i])
            a = comp.anchor(fid)
            a.offset[:] += arm.model.frames[fid].placement.rotation @ self._p_offset[i]
            B[i, len(anchors)] += 1.0
            B[i, self._frame_row[fid]] -= 1.0  # p = A p_frames + (p_F + R_F o) - p_F
            anchors.append(a)
        return comp.plan_of_anchors(anchors), B

    def _between_knots(self, xs, g, G, jacobians: bool) -> None:
        """The rows of ``SphereClearance.between_knots``: with the point's
        velocity pdot = J v and h half the knots' step,

            g = sqrt((r + margin)² + h² |pdot|²) - |p - c|,
            dg/dq = h² pdot' dpdot/dq / s - u' J,    dg/dv = h² pdot' J / s

        (s the square root, u = (p - c) / |p - c|, +z where p = c)."""
        nq = self.nq
        rows, point, center, reach, half = self._chord
        plan, B = self._chord_plan
        Pa, Ja, Pda, dPda = self.arm.compiled.point_velocities_along(
            np.ascontiguousarray(xs[:, :nq]), np.ascontiguousarray(xs[:, nq:]), plan)
        _constraint_kernels.chord_rows(Pa, Ja, Pda, dPda, B, point, center, reach, half, rows, nq, jacobians, g,
                                       G if jacobians else self._unused_G)


def _skew(r) -> np.ndarray:  # [r]x: _skew(r) @ w = r x w
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])
