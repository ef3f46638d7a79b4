"""Sources of task-space targets for the MPC block's ``target`` port.

``build_closed_loop(..., target=)`` wires one into an ``MPCController`` whose
MPC has a ``stack.task.FrameTarget``: a pydrake ``Trajectory`` of the port's
size (a ``TrajectorySource``: the target's present value), or any ``System``
whose output 0 has that size -- e.g. a ``TrajectoryPreview``, the window of a
known motion at the MPC's knots for a ``target_window`` port.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem, System
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import Trajectory

from armstack.models.checks import expect_positive
from armstack.models.errors import ShapeError

__all__ = ["TrajectoryPreview", "target_source"]


class TrajectoryPreview(LeafSystem):
    """The window of a trajectory's values over a horizon: a moving target
    previewed for an MPC (``MPCController(..., target_window=True)``).

    .. pydrake_system::

        name: TrajectoryPreview
        output_ports:
        - window

    At time t the output is [p(t), p(t + dt), ..., p(t + N dt)] flattened
    ([m (N+1)], m the trajectory's rows; knot k in entries m k..m k + m - 1),
    each value the trajectory's (held at its end past it).  It depends on time
    only.

    Args:
        trajectory: a pydrake ``Trajectory`` [m, 1] (e.g. a ``PiecewisePolynomial``).
        N: the horizon (knots 1..N after the present one).
        dt: the knots' spacing (s), the MPC's model step.
    """

    def __init__(self, trajectory, N: int, dt: float, *, name: str = "target_preview"):
        super().__init__()
        if trajectory.cols() != 1:
            raise ShapeError(f"trajectory: expected a column trajectory ({trajectory.rows()}, 1), got "
                             f"({trajectory.rows()}, {trajectory.cols()})")
        self.trajectory, self.N = trajectory, int(N)
        self.dt = expect_positive(dt, "dt")
        self._m = trajectory.rows()
        self.DeclareVectorOutputPort("window", self._m * (self.N + 1), self._calc_window,
                                     prerequisites_of_calc={self.time_ticket()})
        self.set_name(name)

    def window(self, t: float) -> np.ndarray:
        """[N+1, m] the trajectory at t, t + dt, ..., t + N dt."""
        end = self.trajectory.end_time()
        return np.array([self.trajectory.value(min(t + k * self.dt, end))[:, 0] for k in range(self.N + 1)])

    def _calc_window(self, context, output):
        output.SetFromVector(self.window(context.get_time()).ravel())


def target_source(target, size: int):
    """A Drake system whose output 0 feeds a ``target`` port of ``size``: a pydrake
    ``Trajectory`` (a ``TrajectorySource``) or a ``System`` with one output of that size."""
    if isinstance(target, Trajectory):
        if (target.rows(), target.cols()) != (size, 1):
            raise ShapeError(f"target: expected a trajectory of shape ({size}, 1) for the target port, "
                             f"got ({target.rows()}, {target.cols()})")
        return TrajectorySource(target)
    if not isinstance(target, System) or target.num_output_ports() < 1:
        raise TypeError(f"target: expected a pydrake Trajectory or a System with an output port, got {target!r}")
    if target.get_output_port(0).size() != size:
        raise ShapeError(f"target: expected an output of size {size} for the target port, got "
                         f"{target.get_output_port(0).size()} ({target.get_name()!r})")
    return target
