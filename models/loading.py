"""Loading an arm: where its files are, what armstack knows about it, and
building its ``Arm``.

Sources of a name (``load_arm``): the URDFs armstack ships (``BUNDLED``), the
curated arms of ``models.registry.ARMS``, every fixed-base robot of
example-robot-data's loader list; or any URDF path.  Mimic couplings are
resolved by locking, the inertia is checked at load (``models.inertia``), and
the reference posture, torque limits, actuation and damping are settled here.
"""

from __future__ import annotations

import hashlib
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from armstack.models import registry
from armstack.models import urdf as urdf_mod
from armstack.models.arm import Arm, check_actuated, check_torque_limits
from armstack.models.files import atomic_write_text
from armstack.models.errors import DampingWarning, LimitError, URDFError, UnknownNameError
from armstack.models.inertia import check_inertia

__all__ = ["BUNDLED", "BundledArm", "bundled_path", "load_arm", "with_scaled_link"]


@dataclass(frozen=True)
class BundledArm:
    """A URDF shipped with armstack (``models/robots/``), loaded by name like
    a curated arm but kept out of ``registry.ARMS`` (not an arm of the tuned
    catalogue).

    Attributes:
        file: the URDF's path inside ``models/robots``.
        torque_limits: [nu] limits of the actuated joints (N·m).
        ee_frame: end-effector frame name.
    """

    file: str
    torque_limits: tuple[float, ...]
    ee_frame: str

    @property
    def path(self) -> Path:
        """The URDF file."""
        return Path(__file__).resolve().parent / "robots" / self.file


BUNDLED: dict[str, BundledArm] = {
    # Drake's examples/acrobot/Acrobot.urdf (BSD-3-Clause, see robots/acrobot/LICENSE.txt):
    # the elbow alone is actuated (its <transmission>); the file gives no effort
    # limit, 20 N·m is armstack's choice for the swing-up task.
    "acrobot": BundledArm("acrobot/Acrobot.urdf", (20.0,), "lower_link"),
    # Drake's examples/pendulum/Pendulum.urdf (same licence): damping 0.1 N·m·s/rad.
    "pendulum": BundledArm("pendulum/Pendulum.urdf", (5.0,), "arm"),
}


def bundled_path(name: str) -> Path:
    """Path of a URDF armstack ships (``BUNDLED``)."""
    return BUNDLED[name].path


def _looks_like_path(s: str) -> bool:
    return s.endswith(".urdf") or "/" in s or "\\" in s or Path(s).exists()


# Substrings of the frame names example-robot-data's arms give their end
# effector (kinova "j2s6s200_end_effector", UR "tool0", xArm "link_eef", ...).
_EE_HINTS = ("end_effector", "tcp", "tool", "eef", "ee_link", "grasp")


class _Source:
    """Where an arm comes from: its URDF, SRDF and curated metadata (if any)."""

    def __init__(self, name, path, *, spec=None, srdf=None, posture=None, curated=False):
        self.name, self.path, self.spec = name, Path(path), spec
        self.srdf, self.posture, self.curated = srdf, posture, curated


def _source(name_or_urdf_path, urdf_override) -> _Source:
    key = str(name_or_urdf_path)
    by_name = not isinstance(name_or_urdf_path, Path)
    if by_name and key in BUNDLED and urdf_override is None:
        return _Source(key, bundled_path(key), curated=True)
    spec = registry.ARMS.get(key) if by_name else None
    erd = registry.erd_robots().get(key) if by_name and spec is None else None
    if spec is not None:
        robots = registry.robots_dir()
        src = _Source(spec.name, robots / spec.urdf, spec=spec, srdf=robots / spec.srdf if spec.srdf else None,
                      posture=spec.posture, curated=True)
    elif erd is not None:
        if erd.free_flyer:
            raise URDFError(
                f"robot {key!r} has a floating base: example-robot-data's {erd.loader.__name__} adds a "
                "free-flyer root joint (free_flyer = True), and armstack arms are fixed-base; "
                f"fixed-base robots: {', '.join(registry.erd_fixed_base_names())}"
            )
        if erd.urdf is None:
            raise URDFError(f"robot {key!r} is described by an SDF file ({erd.loader.sdf_filename!r}); "
                            "armstack reads URDF")
        try:
            path = erd.urdf_path()
        except OSError as exc:
            raise URDFError(f"robot {key!r}: example-robot-data has no file {erd.urdf!r}") from exc
        src = _Source(key, path, srdf=erd.srdf_path(), posture=erd.posture)
    elif _looks_like_path(key):
        if urdf_override is not None:
            raise URDFError(f"urdf={str(urdf_override)!r} needs a robot name, got the path {key!r}")
        return _Source(Path(key).stem, Path(key))
    else:
        raise UnknownNameError(
            f"unknown arm {key!r}; known arms: {', '.join(registry.registered_names())}; "
            f"shipped with armstack: {', '.join(BUNDLED)}; "
            f"example-robot-data fixed-base robots: {', '.join(registry.erd_fixed_base_names())} "
            "(or pass a path to a .urdf file)"
        )
    if urdf_override is not None:
        if not registry.urdf_agrees(src.name, urdf_override):
            raise URDFError(
                f"robot {src.name!r} and URDF {str(urdf_override)!r} disagree: {src.name!r} is "
                f"{registry.name_urdf(src.name)!r} in example-robot-data's robots folder (a copy "
                "keeps its file name)"
            )
        path = Path(urdf_override)
        if not path.is_absolute() and not path.exists() and (registry.robots_dir() / path).is_file():
            path = registry.robots_dir() / path
        src.path = path
    return src


def load_arm(
    name_or_urdf_path: str | Path,
    *,
    urdf: str | Path | None = None,
    locked_joints: dict[str, float] | None = None,
    torque_limits=None,
    ee_frame: str | None = None,
    actuated_joints=None,
    joint_damping: bool | None = None,
) -> Arm:
    """Load an arm by name, or any fixed-base URDF.

    Names are the curated arms (``models.ARMS``: "ur5", "panda", ...) and every
    fixed-base robot of example-robot-data's loader list ("kinova",
    "talos_arm", ...; see ``models.registry``).  A curated arm brings its
    metadata; another example-robot-data robot gets defaults: the URDF effort
    limits, the first frame named like an end effector ("end_effector",
    "tcp", "tool", ...) or else the last frame, and its loader's SRDF
    reference posture when it has one.

    Mimic couplings are resolved by locking (``models.urdf.mimic_locks``): a
    joint that mimics another is welded with its leader, and the joints so
    locked are listed in ``Arm.locked_joints`` with the requested ones.

    Actuation: the actuated joints are ``actuated_joints``, else the joints the
    URDF's ``<transmission>`` elements drive (those of the model: locked or
    absent joints are skipped), else every joint; u [nu] drives them through
    ``Arm.actuation_matrix``.  The Drake plant gets actuators on those joints only.

    Damping: the URDF's viscous ``<dynamics damping>`` is honoured by default,
    in the dynamics, their derivatives and the compiled rollouts, as Drake's
    parser honours it in the plant; ``joint_damping=False`` drops it on both
    sides and warns (``DampingWarning``) naming the joints; the default is
    True, except for a curated arm whose ``ArmSpec.joint_damping`` is False
    (the double pendulum, undamped as the seed's tasks and problem specs
    are; xarm7, z1), which is dropped without a warning: the registry
    documents it (``ArmSpec.notes``).  Dry friction
    (``<dynamics friction>``) is modelled on neither side.

    Inertia is checked at load: a moving link whose inertia no rigid body can
    have (``models.urdf.check_inertials``), a joint whose subtree carries no
    inertia, or a mass matrix that is not positive definite at the reference
    posture (``check_inertia``) is a ``URDFError`` naming the link.

    Args:
        name_or_urdf_path: a robot name or a URDF path (a ``Path`` is always a path).
        urdf: with a robot name, a URDF file to load in place of the name's own
            (a copy or an edit of it, with the same file name, e.g.
            ``ur5_robot.urdf`` for "ur5"); the name's metadata is kept.
            A relative path is looked up from the working folder, then in
            example-robot-data's robots folder.
        locked_joints: joint name -> value to weld; default the registry's
            (Panda fingers, Z1 gripper), none otherwise.
        torque_limits: [nu] torque limits (N·m), or one number for every joint,
            overriding the URDF's; default the registry's curated limits, else
            the URDF effort limits.
        ee_frame: end-effector frame; default as above.
        actuated_joints: names of the actuated joints (any order; u follows q
            order), or "all"; default the URDF's transmissions, else all.
        joint_damping: honour the URDF's joint damping, or drop it; default
            True (the registry's ``joint_damping`` for a curated arm).

    Raises:
        UnknownNameError: unknown arm name, locked joint, frame or actuated joint.
        URDFError: missing or malformed file, floating-base robot, a name and a
            URDF that disagree, no movable joint, unsupported joints, a mimic of
            a missing joint, a moving link with a physically invalid inertia, a
            joint that moves no inertia, a mass matrix that is not positive
            definite.
        LimitError: torque limits of the wrong length, negative, zero or NaN.
    """
    return Arm(**_arm_fields(name_or_urdf_path, urdf, locked_joints, torque_limits, ee_frame, actuated_joints,
                             joint_damping))


def _arm_fields(name_or_urdf_path, urdf, locked_joints, torque_limits, ee_frame, actuated_joints,
                joint_damping) -> dict:
    """The keyword arguments of the ``Arm`` that ``load_arm`` builds (its
    arguments, in order; a ``DampingWarning`` points at its caller)."""
    src = _source(name_or_urdf_path, urdf)
    spec, path = src.spec, src.path
    root = urdf_mod.read_urdf(path)
    where = repr(str(path))
    urdf_mod.check_arm_urdf(root, where)
    urdf_mod.check_joint_dynamics(root, where)  # before Pinocchio, whose error would not name the joint
    locked = dict(spec.locked_joints if (spec and locked_joints is None) else (locked_joints or {}))
    for jname, val in locked.items():
        if not np.isfinite(val):
            raise LimitError(f"locked joint {jname!r}: expected a finite value, got {val!r}")
    posture = _posture(src, root)
    locked = urdf_mod.mimic_locks(root, locked, posture, where)
    reduced_root = urdf_mod.normalized(root, locked)
    try:
        model = pin.buildModelFromXML(urdf_mod.to_string(reduced_root))
    except (RuntimeError, ValueError) as exc:
        raise URDFError(f"Pinocchio could not build a model from {str(path)!r}: {exc}") from exc
    if model.nq != model.nv:  # pragma: no cover - guarded by check_arm_urdf
        raise URDFError(f"{str(path)!r}: expected 1-dof joints only (nq == nv)")

    ref = _reference_q(model, posture)
    urdf_mod.check_inertials(reduced_root, where)
    check_inertia(model, ref, urdf_mod.child_links(reduced_root), where)

    joint_names = tuple(model.names[i] for i in range(1, model.njoints))
    if actuated_joints is None:
        driven = [j for j in urdf_mod.transmission_joints(reduced_root) if j in joint_names]
        actuated_joints = driven or None
    actuated = check_actuated(joint_names, actuated_joints, src.name)
    act_index = np.array([joint_names.index(j) for j in actuated], dtype=np.int64)
    damping_of = urdf_mod.joint_damping(reduced_root, where)
    damping = np.array([damping_of.get(j, 0.0) for j in joint_names])
    # A curated arm's documented default (``ArmSpec.joint_damping``) drops its
    # damping silently; a caller's own joint_damping=False is warned about.
    asked = joint_damping is not None
    if joint_damping is None:
        joint_damping = spec.joint_damping if spec is not None else True
    if not joint_damping and damping.any():
        if asked:
            warnings.warn(f"{src.name}: URDF joint damping dropped (joint_damping=False) on the model and the plant: "
                          + ", ".join(f"{j!r} {damping_of[j]:g} N·m·s/rad" for j in joint_names if j in damping_of),
                          DampingWarning, stacklevel=3)
        damping = np.zeros(len(joint_names))

    source = "urdf"
    bundled = BUNDLED.get(src.name) if src.curated and spec is None else None
    if torque_limits is None and spec is not None and spec.torque_limits is not None:
        torque_limits, source = spec.torque_limits, f"armstack registry ({src.name})"
        if len(torque_limits) == len(joint_names) != len(actuated):  # curated per joint: the actuated ones
            torque_limits = [torque_limits[i] for i in act_index]
    elif torque_limits is None and bundled is not None:
        torque_limits, source = bundled.torque_limits, f"armstack bundled ({src.name})"
    elif torque_limits is not None:
        source = "override"
    limits = check_torque_limits(
        model, model.effortLimit[act_index] if torque_limits is None else torque_limits, source, path, act_index
    )

    frame = ee_frame or (spec.ee_frame if spec else bundled.ee_frame if bundled else _default_ee_frame(model))
    return dict(name=src.name, urdf_path=path, model=model, locked_joints=locked, torque_limits=limits,
                torque_limit_source=source, ee_frame=frame, reference_q=ref, actuated_joints=actuated,
                damping=damping, srdf_path=_srdf_path(src))


def _srdf_path(src: _Source) -> Path | None:
    """The source's SRDF (its disabled collision pairs): the curated or loader
    SRDF, else, for a curated arm without one, example-robot-data's loader's
    SRDF of the same name (UR5's ``ur5.srdf``), when the file exists."""
    path = src.srdf
    if path is None and src.spec is not None:
        erd = registry.erd_robots().get(src.name)
        try:
            path = erd.srdf_path() if erd is not None else None
        except OSError:
            path = None
    return Path(path) if path is not None and Path(path).is_file() else None


def _posture(src: _Source, root) -> dict[str, float] | None:
    """Joint name -> value of the source's reference posture: the registry's
    explicit one, else its SRDF posture (read on the model without locks), or None."""
    spec = src.spec
    if spec is not None and spec.reference_q is not None:
        # Curated postures list the joints of the curated arm (its locks applied), in q order.
        names = [n for n in urdf_mod.movable_joint_names(root) if n not in spec.locked_joints]
        if len(names) != len(spec.reference_q):  # pragma: no cover - registry consistency
            raise URDFError(f"registry arm {spec.name!r}: reference_q has {len(spec.reference_q)} values "
                            f"for {len(names)} joints")
        return dict(zip(names, map(float, spec.reference_q)))
    if src.srdf is None or not src.posture:
        return None
    full = pin.buildModelFromXML(urdf_mod.to_string(urdf_mod.normalized(root)))
    try:
        pin.loadReferenceConfigurations(full, str(src.srdf), False)
    except (RuntimeError, ValueError) as exc:
        raise URDFError(f"cannot read the reference postures of {str(src.srdf)!r}: {exc}") from exc
    configs = {e.key(): np.array(e.data(), dtype=float) for e in full.referenceConfigurations}
    if src.posture not in configs:
        if src.curated:
            raise URDFError(f"{str(src.srdf)!r} has no posture {src.posture!r}; postures: {sorted(configs)}")
        return None  # an example-robot-data default (e.g. "half_sitting") the SRDF lacks: neutral posture
    q_full = configs[src.posture]
    return {full.names[j]: float(q_full[full.joints[j].idx_q]) for j in range(1, full.njoints)}


def _reference_q(model: pin.Model, posture: dict[str, float] | None) -> np.ndarray:
    """[nq] the posture's values by joint name; joints it lacks (or every joint,
    without a posture) at the neutral posture moved inside their position limits."""
    names = [model.names[i] for i in range(1, model.njoints)]
    q = pin.neutral(model)
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    ok = lo < hi
    q[ok] = np.clip(q[ok], lo[ok], hi[ok])
    if posture is not None:
        q = np.array([posture.get(n, q[i]) for i, n in enumerate(names)], dtype=float)
    return np.array(q, dtype=float)


def _default_ee_frame(model: pin.Model) -> str:
    """The first body frame named like an end effector, else the last frame."""
    for f in model.frames:
        if f.type == pin.FrameType.BODY and any(h in f.name.lower() for h in _EE_HINTS):
            return f.name
    return model.frames[len(model.frames) - 1].name


def with_scaled_link(arm: Arm, link: str, factor: float, *, cache_dir=None) -> Arm:
    """The same arm with one link's mass and inertia scaled by ``factor``
    (e.g. 1.1: 10 % heavier), for a plant that differs from the controller's
    model.  The modified URDF is written beside the cache; locked joints,
    torque limits, ee frame and reference posture are kept.
    """
    if not (np.isfinite(factor) and factor > 0):
        raise ValueError(f"factor: expected a finite number > 0, got {factor!r}")
    root = urdf_mod.scaled_link_inertia(urdf_mod.read_urdf(arm.urdf_path), link, float(factor))
    text = urdf_mod.to_string(root)
    folder = Path(cache_dir) if cache_dir else Path.home() / ".cache" / "armstack" / "variants"
    digest = hashlib.sha1(text.encode()).hexdigest()[:12]
    path = folder / f"{arm.name}_{link}_x{factor:g}_{digest}.urdf"
    if not path.exists():
        atomic_write_text(path, text)
    with warnings.catch_warnings():  # the arm's own damping choice was warned about when it was loaded
        warnings.simplefilter("ignore", DampingWarning)
        fields = _arm_fields(path, None, arm.locked_joints, arm.torque_limits, arm.ee_frame, arm.actuated_joints,
                             bool(arm.damping.any()) or not urdf_mod.joint_damping(root))
    fields.update(name=f"{arm.name} ({link} x{factor:g})", reference_q=arm.reference_q, srdf_path=arm.srdf_path)
    return Arm(**fields)
