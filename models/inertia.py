"""The inertia check at load: every joint moves some inertia, and the mass
matrix M(q) is positive definite (so ABA is defined)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from scipy.linalg import lapack

from armstack.models.errors import URDFError

__all__ = ["check_inertia"]


def check_inertia(model: pin.Model, q, child_links: dict[str, str] | None = None, source: str = "model") -> None:
    """Check that every joint moves some inertia and M(q) is positive definite.

    Pinocchio's ABA divides by D_i = S_i^T I^A_i S_i, the articulated inertia
    of joint i's subtree about its axis; D_i > 0 for every i exactly when
    M(q) is positive definite.  Two checks, both from one CRBA at q:

    - a joint whose subtree (its child link and every link it carries) has
      no mass and no rotational inertia about the axis, i.e. M_ii = 0 (links
      without ``<inertial>``, or with mass 0), names that child link;
    - otherwise a failed Cholesky factorisation of M(q) names the child link
      of the joint at the first non-positive pivot (e.g. an inertia tensor
      that is not positive definite).

    Args:
        model: a Pinocchio model with 1-dof joints.
        q: [nq] the posture to check at (the reference posture).
        child_links: joint name -> URDF child link (default: the joint's first body frame).
        source: names the file in messages.

    Raises:
        URDFError: naming the link, its joint and what is wrong.
    """
    data = model.createData()
    M = pin.crba(model, data, np.asarray(q, dtype=float))
    M = np.triu(M) + np.triu(M, 1).T

    def link_of(j: int) -> str:
        name = model.names[j]
        if child_links and name in child_links:
            return child_links[name]
        for f in model.frames:
            if f.type == pin.FrameType.BODY and f.parentJoint == j:
                return f.name
        return name

    diag = np.diag(M)
    tiny = np.finfo(float).eps * max(1.0, float(np.max(np.abs(diag), initial=0.0)))
    for j in range(1, model.njoints):
        i = model.joints[j].idx_v
        if not (diag[i] > tiny):
            mass = sum(model.inertias[k].mass for k in model.subtrees[j])
            what = ("neither it nor any link it carries has a mass (no <inertial>, or mass 0)"
                    if mass <= 0 else f"its subtree's mass ({mass:g} kg) lies on the joint axis, "
                    "with no rotational inertia about it")
            raise URDFError(
                f"{source}: link {link_of(j)!r} moves with joint {model.names[j]!r} but carries no "
                f"inertia: {what}, so M(q) is singular and forward dynamics (ABA) is undefined; "
                f"give {link_of(j)!r} an <inertial>, or lock {model.names[j]!r}"
            )
    _, info = lapack.dpotrf(M, lower=True)
    if info > 0:
        j = next(j for j in range(1, model.njoints) if model.joints[j].idx_v == info - 1)
        raise URDFError(
            f"{source}: the mass matrix M(q) is not positive definite at the reference posture: "
            f"the pivot of joint {model.names[j]!r} (link {link_of(j)!r}) is not positive; check the "
            f"<inertial> of {link_of(j)!r} and the links it carries (masses > 0, inertia tensors "
            "positive definite)"
        )
