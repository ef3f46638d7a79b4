"""Every signature of armstack's compiled kernels that the solvers use: the one
table the warm-up (``_jit.warm``, ``make install``) compiles.

{"module.kernel": [(argument type, ...), ...]}, each tuple the numba types of
one call from Python, as ``_jit.signature_source`` writes them
(``_jit.format_signatures`` writes the table).  A kernel called from Python with
other types compiles at run time and says so; tests/stack/test_compiled_kernels.py
runs the task paths after the warm-up and fails then, naming the signatures to
add (``_jit.signatures_in_use()`` lists those of a process).
"""

SIGNATURES: dict[str, list[tuple[str, ...]]] = {
    "armstack.models._collision_kernels.joint_frames_along": [
        ("int64[::1]", "float64[:, :, ::1]", "float64[:, ::1]", "float64[:, ::1]", "int64[::1]",
         "float64[:, ::1]", "float64[:, :, ::1]", "float64[:, ::1]", "float64[:, :, :, ::1]",
         "float64[:, :, ::1]", "float64[:, :, ::1]"),
    ],
    "armstack.models._collision_kernels.sphere_pairs": [
        ("float64[:, :, ::1]", "float64[::1]", "int64[::1]", "int64[::1]", "boolean[::1]", "int64[::1]",
         "float64[:, :, ::1]", "float64[:, ::1]", "float64[:, ::1]", "int64[::1]", "float64[::1]",
         "float64[:, ::1]", "float64[:, ::1]", "float64[:, ::1]"),
    ],
    "armstack.models._gjk_kernels.convex_pairs": [
        ("int64[::1]", "float64[:, ::1]", "int64[::1]", "int64[::1]", "float64[:, ::1]", "int64[::1]",
         "int64[::1]", "float64[:, ::1]", "int64[::1]", "float64[:, :, ::1]", "float64[:, ::1]",
         "float64[:, :, :, ::1]", "float64[:, :, ::1]", "int64[::1]", "int64[::1]", "int64[::1]",
         "int64[::1]", "float64[:, ::1]", "float64", "float64", "float64[::1]", "float64[:, ::1]",
         "float64[:, ::1]", "float64[:, ::1]", "boolean[::1]", "float64[:, :, :, ::1]", "float64[:, :, ::1]"),
    ],
    "armstack.models._gjk_kernels.pair_bounds": [
        ("float64[:, :, :, ::1]", "float64[:, :, ::1]", "int64[::1]", "float64[:, ::1]", "float64[::1]",
         "int64[::1]", "int64[::1]", "boolean[::1]", "float64[:, ::1]", "float64[:, :, ::1]",
         "float64[:, ::1]", "float64[:, ::1]", "float64[::1]", "float64[:, :, ::1]", "float64[:, ::1]"),
    ],
    "armstack.models._gjk_kernels.pair_gradients": [
        ("float64[:, :, ::1]", "int64[::1]", "int64[::1]", "int64[::1]", "int64[::1]", "int64[::1]",
         "boolean[::1]", "boolean[:, ::1]", "float64[:, ::1]", "float64[:, ::1]", "float64[:, ::1]",
         "float64[:, :, ::1]"),
    ],
    "armstack.models._kernels.constant_acceleration_jacobians": [
        ("float64[:, :, ::1]", "float64[:, :, ::1]", "float64"),
    ],
    "armstack.models._kernels.derivative_knot": [
        ("int64", "float64[:, ::1]", "float64[:, ::1]", "float64[:, ::1]", "int64[::1]", "float64[::1]",
         "float64[:, ::1]", "float64[:, ::1]", "float64[:, ::1]", "boolean[::1]", "float64[:, :, ::1]",
         "float64[:, :, ::1]", "float64[:, :, ::1]", "float64[:, :, ::1]", "float64"),
    ],
    "armstack.models._kernels.frame_jacobians_knot": [
        ("float64[:, ::1]", "int64", "float64[:, :, ::1]", "boolean[:, ::1]", "int64",
         "float64[:, :, :, ::1]"),
    ],
    "armstack.models._kernels.frame_point": [
        ("float64[:, ::1]", "float64[::1]", "float64[::1]", "float64[::1]"),
    ],
    "armstack.models._kernels.policy_knot": [
        ("int64", "float64[::1]", "float64[::1]", "float64[:, ::1]", "float64[::1]", "float64[::1]",
         "float64[:, ::1]", "float64[:, ::1]", "float64[:, ::1]", "float64[:, ::1]", "float64[:, ::1]",
         "float64[:, ::1]", "float64[:, :, ::1]", "float64[::1]", "float64[::1]", "float64", "int64[::1]",
         "float64[::1]", "float64[:, ::1]"),
    ],
    "armstack.models._kernels.same_entries": [
        ("float64[:, ::1]", "float64[:, ::1]"),
    ],
    "armstack.models._kernels.sie_jacobians": [
        ("float64[:, ::1]", "float64[:, ::1]", "float64[:, ::1]", "int64[::1]", "float64[::1]", "float64",
         "float64[::1]", "float64[::1]"),
        ("float64[:, ::1]", "float64[:, ::1]", "float64[:, ::1]", "int64[::1]", "float64[::1]", "float64",
         "float64[:]", "float64[::1]"),
    ],
    "armstack.models._kernels.sie_jacobians_along": [
        ("float64[:, :, ::1]", "float64[:, :, ::1]", "float64[:, :, ::1]", "int64[::1]", "float64[::1]",
         "float64", "float64[:, ::1]", "float64[:, ::1]", "float64[:, :, ::1]", "float64[:, :, ::1]"),
    ],
    "armstack.models._kernels.sie_knot": [
        ("int64", "float64[:, ::1]", "float64[:, ::1]", "float64[:, ::1]", "int64[::1]", "float64[::1]",
         "float64[:, :, ::1]", "float64[:, :, ::1]", "float64"),
    ],
    "armstack.models._kernels.sie_update": [
        ("float64[::1]", "float64[::1]", "float64"),
    ],
    "armstack.models._numerics.joint_torque": [
        ("int64[::1]", "float64[::1]", "float64[::1]", "float64[::1]", "float64[::1]"),
    ],
    "armstack.models._numerics.sie_step_along": [
        ("float64[:, ::1]", "float64[:, ::1]", "float64"),
    ],
    "armstack.models._rbd_derivatives.aba_derivatives_along": [
        ("int64[::1]", "float64[:, :, ::1]", "float64[:, ::1]", "float64[:, ::1]", "int64[::1]",
         "float64[:, :, ::1]", "float64[::1]", "float64[::1]", "int64[::1]", "float64[:, ::1]", "float64[:, ::1]",
         "float64[:, ::1]", "boolean", "float64[:, ::1]", "float64[:, :, ::1]", "float64[:, :, ::1]", "float64[:, :, ::1]"),
    ],
    "armstack.models._rbd_derivatives.gravity_derivatives_along": [
        ("int64[::1]", "float64[:, :, ::1]", "float64[:, ::1]", "float64[:, ::1]", "int64[::1]",
         "float64[:, :, ::1]", "float64[::1]", "int64[::1]", "float64[:, ::1]", "float64[:, :, ::1]"),
    ],
    "armstack.models._rbd_derivatives.sie_linearize_along": [
        ("int64[::1]", "float64[:, :, ::1]", "float64[:, ::1]", "float64[:, ::1]", "int64[::1]",
         "float64[:, :, ::1]", "float64[::1]", "float64[::1]", "int64[::1]", "float64[:, ::1]", "float64[:, ::1]",
         "float64[:, ::1]", "float64[:, ::1]", "int64[::1]", "float64[::1]", "float64", "int64[::1]",
         "float64[:, ::1]", "boolean[:, ::1]", "float64[:, :, ::1]", "float64[:, :, ::1]", "float64[:, :, :, ::1]"),
    ],
    "armstack.models._rbd_kernels.frame_points_along": [
        ("int64[::1]", "float64[:, :, ::1]", "float64[:, ::1]", "float64[:, ::1]", "int64[::1]",
         "int64[::1]", "float64[:, ::1]", "boolean[:, ::1]", "float64[:, ::1]", "boolean",
         "float64[:, :, ::1]", "float64[:, ::1]", "float64[:, :, ::1]", "float64[:, ::1]",
         "float64[:, :, ::1]", "float64[:, :, :, ::1]"),
    ],
    "armstack.models._rbd_kernels.gravity_along": [
        ("int64[::1]", "float64[:, :, ::1]", "float64[:, ::1]", "float64[:, ::1]", "int64[::1]",
         "float64[:, :, ::1]", "float64[::1]", "int64[::1]", "float64[:, ::1]", "float64[:, ::1]"),
    ],
    "armstack.models._rbd_kernels.point_velocities_along": [
        ("int64[::1]", "float64[:, :, ::1]", "float64[:, ::1]", "float64[:, ::1]", "int64[::1]", "int64[::1]",
         "float64[:, ::1]", "boolean[:, ::1]", "float64[:, ::1]", "float64[:, ::1]", "float64[:, :, ::1]",
         "float64[:, ::1]", "float64[:, :, ::1]", "float64[:, ::1]", "float64[:, :, ::1]", "float64[:, :, :, ::1]",
         "float64[:, :, ::1]", "float64[:, :, :, ::1]"),
    ],
    "armstack.models._rbd_kernels.place_all": [
        ("int64[::1]", "float64[:, ::1]", "float64[:, :, ::1]", "float64[:, ::1]", "float64[::1]",
         "float64[:, :, ::1]", "float64[:, ::1]"),
    ],
    "armstack.models._rbd_kernels.rollout_policy": [
        ("int64[::1]", "float64[:, :, ::1]", "float64[:, ::1]", "float64[:, ::1]", "int64[::1]",
         "float64[:, :, ::1]", "float64[::1]", "float64[::1]", "int64[::1]", "float64[:, ::1]",
         "float64[::1]", "float64[:, ::1]", "float64[:, ::1]", "float64[:, :, ::1]", "float64[::1]",
         "float64[::1]", "float64", "boolean", "float64[:, ::1]", "float64[:, ::1]", "float64[:, :, ::1]",
         "float64[:, ::1]", "int64[::1]", "float64[::1]", "float64",
         "float64[:, ::1]"),
    ],
    "armstack.stack._condensed_kernels.condense": [
        ("float64[:, :, ::1]", "float64[:, :, ::1]", "float64[:, ::1]", "float64[:, ::1]", "float64[:, ::1]"),
    ],
    "armstack.stack._condensed_kernels.factor": [
        ("float64[:, :, ::1]", "float64[:, :, ::1]", "float64[:, :, ::1]", "float64[:, ::1]", "float64[:, ::1]"),
    ],
    "armstack.stack._condensed_kernels.fill_slots": [
        ("float64[:, :, ::1]", "int64[::1]", "float64[:, ::1]", "float64[:, ::1]", "int64", "boolean",
         "float64[:, ::1]", "float64[::1]", "float64[::1]", "float64", "int32[::1]", "int64[::1]",
         "float64[::1]", "boolean", "int64", "int64"),
    ],
    "armstack.stack._condensed_kernels.knot_bounds": [
        ("float64[:, :, ::1]", "float64[:, ::1]", "float64[:, ::1]", "float64"),
    ],
    "armstack.stack._condensed_kernels.knot_check": [
        ("float64[:, :, ::1]", "float64[:, ::1]", "float64[:, ::1]", "float64", "int64[::1]", "boolean"),
    ],
    "armstack.stack._condensed_kernels.knot_matrix": [
        ("float64[:, :, ::1]", "int64[::1]", "int64", "float64[:, ::1]", "float64[:, ::1]", "int64"),
    ],
    "armstack.stack._condensed_kernels.lam_layout": [
        ("float64[::1]", "int64[::1]", "int64[::1]", "int64", "int64"),
    ],
    "armstack.stack._condensed_kernels.slot_sense": [
        ("int32[::1]", "int64[::1]", "int64[::1]", "float64[::1]", "boolean", "int64", "int64", "int64",
         "int64"),
    ],
    "armstack.stack._condensed_kernels.solution": [
        ("float64[:, ::1]", "float64[:, ::1]", "float64[::1]", "float64[:, ::1]", "float64[:, :, ::1]",
         "float64[:, ::1]", "float64[:, ::1]", "float64[:, ::1]", "float64[:, ::1]", "float64[:, ::1]",
         "float64[::1]",
         "float64[::1]", "float64[::1]", "float64[::1]", "int64[::1]", "boolean", "float64", "float64",
         "float64"),
    ],
    "armstack.stack._condensed_kernels.step_vectors": [
        ("float64[:, :, ::1]", "float64[:, :, ::1]", "float64[:, ::1]", "float64[:, :, ::1]", "float64[:, ::1]",
         "float64[:, ::1]", "float64[::1]", "float64[:, ::1]", "float64[:, ::1]", "float64[:, ::1]",
         "float64[:, ::1]",
         "float64[::1]", "float64[::1]", "int64[::1]", "boolean[::1]", "float64[::1]", "float64[::1]",
         "int64[::1]", "boolean[::1]", "boolean", "float64"),
    ],
    "armstack.stack._condensed_kernels.working_rows": [
        ("float64[:, :, ::1]", "float64[:, ::1]", "float64[:, ::1]", "float64", "boolean[::1]"),
    ],
    "armstack.stack._constraint_kernels.chord_rows": [
        ("float64[:, :, ::1]", "float64[:, :, :, ::1]", "float64[:, :, ::1]", "float64[:, :, :, ::1]",
         "float64[:, ::1]", "int64[::1]", "float64[:, ::1]", "float64[::1]", "float64[::1]", "int64[::1]",
         "int64", "boolean", "float64[:, ::1]", "float64[:, :, ::1]"),
    ],
    "armstack.stack._constraint_kernels.constraint_rows": [
        ("float64[:, ::1]", "int64", "float64[:, :, ::1]", "float64[:, :, :, ::1]", "float64[:, :, ::1]",
         "float64[:, :, :, ::1]", "boolean", "float64[:, ::1]", "boolean", "int64[::1]", "int64[::1]",
         "float64[::1]", "float64[::1]", "int64[::1]", "int64[::1]", "float64[:, ::1]", "float64[::1]",
         "int64[::1]", "int64[::1]", "float64[:, ::1]", "float64[::1]", "float64[:, ::1]",
         "float64[:, :, ::1]"),
    ],
    "armstack.stack._cost_kernels.extra_derivatives": [
        ("float64[:, ::1]", "float64[:, ::1]", "float64[:, :, ::1]", "float64[:, :, :, ::1]", "float64[:, ::1]",
         "float64[:, :, ::1]", "int64", "int64", "float64", "float64[:, :, ::1]", "float64[:, :, ::1]",
         "float64[:, :, ::1]", "float64[:, :, ::1]", "int64[::1]", "float64[:, :, ::1]", "float64[:, ::1]",
         "float64[::1]", "float64[:, ::1]", "float64[:, ::1]", "float64[:, ::1]", "float64[:, :, ::1]",
         "float64[:, :, ::1]"),
    ],
    "armstack.stack._cost_kernels.extra_sum": [
        ("float64[:, ::1]", "float64[:, ::1]", "float64[:, :, ::1]", "float64[:, ::1]", "int64", "int64",
         "float64", "float64[:, :, ::1]", "float64[:, :, ::1]", "float64[:, :, ::1]", "float64[:, :, ::1]",
         "int64[::1]", "float64[:, :, ::1]", "float64[:, ::1]", "float64[::1]", "float64[:, ::1]"),
    ],
    "armstack.stack._ilqr_kernels.backward": [
        ("float64[:, :, ::1]", "float64[:, :, ::1]", "float64[:, ::1]", "float64[:, ::1]",
         "float64[:, :, ::1]", "float64[:, :, ::1]", "float64[:, :, ::1]", "float64[::1]",
         "float64[:, ::1]", "float64[:, ::1]", "float64[::1]", "float64[::1]", "float64[:, ::1]", "float64",
         "boolean", "boolean", "int64", "float64", "float64", "float64[:, ::1]", "float64[:, :, ::1]",
         "boolean", "float64", "float64[:, :, ::1]"),
    ],
    "armstack.stack._ilqr_kernels.box_margin": [
        ("float64[:, ::1]", "float64[::1]", "float64[::1]", "float64[::1]"),
    ],
    "armstack.stack._ilqr_kernels.box_qp": [
        ("float64[:, ::1]", "float64[::1]", "float64[::1]", "float64[::1]", "float64[::1]", "int64",
         "float64", "float64"),
    ],
    "armstack.stack._ilqr_kernels.cost_derivatives": [
        ("float64[:, ::1]", "float64[:, ::1]", "float64[:, :, ::1]", "float64[:, :, :, ::1]",
         "float64[:, ::1]", "float64[:, :, ::1]", "int64", "int64", "float64", "float64[:, ::1]",
         "float64[:, ::1]", "float64[:, ::1]", "float64[:, ::1]", "float64[:, ::1]", "int64[::1]",
         "float64[:, ::1]", "float64[:, ::1]", "float64[:, ::1]", "float64[:, ::1]", "float64[:, :, ::1]",
         "float64[:, :, ::1]", "float64[:, :, ::1]"),
    ],
    "armstack.stack._ilqr_kernels.cost_sum": [
        ("float64[:, ::1]", "float64[:, ::1]", "float64[:, :, ::1]", "float64[:, ::1]", "int64", "int64",
         "float64", "float64[:, ::1]", "float64[:, ::1]", "float64[:, ::1]", "float64[:, ::1]",
         "float64[:, ::1]", "int64[::1]", "float64[:, ::1]", "float64[:, ::1]"),
    ],
    "armstack.stack._pid_kernels.pd_sample": [
        ("float64[::1]", "float64[::1]", "float64[:, ::1]", "float64[::1]", "boolean", "float64[::1]",
         "float64[::1]"),
    ],
    "armstack.stack._task_kernels.gauss_newton_terms": [
        ("float64[:, ::1]", "float64[:, :, ::1]", "float64[:, ::1]", "float64[:, ::1]", "float64[:, :, ::1]",
         "float64[:, ::1]"),
    ],
}

#: The kernels an iLQR solve calls (the compiled policy rollout, the ABA
#: derivatives along it, the costs and their derivatives, the backward pass) and
#: the discretised arm's step and Jacobians: what ``stack.ilqr.solve`` loads
#: before it starts its clock (compiling them once into a cold cache), and what
#: ``python -m armstack.stack._warm --only ilqr`` (``make demo``) compiles.
ILQR_KERNELS: tuple[str, ...] = (
    "armstack.models._kernels.constant_acceleration_jacobians",
    "armstack.models._kernels.same_entries",
    "armstack.models._kernels.sie_jacobians",
    "armstack.models._kernels.sie_jacobians_along",
    "armstack.models._kernels.sie_update",
    "armstack.models._numerics.sie_step_along",
    "armstack.models._rbd_derivatives.aba_derivatives_along",
    "armstack.models._rbd_derivatives.gravity_derivatives_along",
    "armstack.models._rbd_derivatives.sie_linearize_along",
    "armstack.models._rbd_kernels.frame_points_along",
    "armstack.models._rbd_kernels.place_all",
    "armstack.models._rbd_kernels.rollout_policy",
    "armstack.stack._cost_kernels.extra_derivatives",
    "armstack.stack._cost_kernels.extra_sum",
    "armstack.stack._ilqr_kernels.backward",
    "armstack.stack._ilqr_kernels.box_margin",
    "armstack.stack._ilqr_kernels.cost_derivatives",
    "armstack.stack._ilqr_kernels.cost_sum",
)
