"""PD + gravity compensation built from Drake's own C++ systems.

``DrakePDController(pid, arm)`` is the Diagram

    state ──┬─> PidController(kp, 0, kd) ──> Adder ──> Saturation(±u_max) ──> ZeroOrderHold(dt) ──> torque
            └─> InverseDynamics(kGravityCompensation) ──┘
    desired_state ──> PidController

with the ports of a ``systems.PIDController`` (``state``, ``desired_state``,
``torque``) and what ``build_closed_loop`` reads of a controller (``nx``,
``nu``, ``period``, ``needs_reference``).  For the one configuration those
primitives compute exactly -- a PD on every joint (no integral, the measured
velocity as derivative, no filter, no feed-forward) with the arm's own
gravity compensation, sampled every ``pid.dt`` -- it gives the
``PIDController`` block's trace (to 1e-9: tests/systems/test_drake_pd.py)
with every sample in C++; ``PIDController`` stays the block for everything
else (integral, filters, underactuation, feed-forward, ``compute_time``).
``scripts/bench_systems.py`` times both against Drake's unsampled loop.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.controllers import InverseDynamics, PidController
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Adder, Saturation, ZeroOrderHold

from armstack.models.errors import ParameterError
from armstack.systems.plant import make_arm_plant

__all__ = ["DrakePDController"]


class DrakePDController(Diagram):
    """``PIDController(pid)`` as Drake's C++ PidController + InverseDynamics.

    .. pydrake_system::

        name: DrakePDController
        input_ports:
        - state
        - desired_state
        output_ports:
        - torque

    Args:
        pid: a ``stack.PID`` on every joint of ``arm`` with ki = 0,
            derivative "velocity", no derivative filter, gravity either
            ``arm.gravity`` (``PID.for_arm``'s) or none.
        arm: the controller's ``models.Arm`` (its MultibodyPlant computes the
            gravity torques).
        name: the Diagram's name.

    Raises:
        ParameterError: a configuration those primitives do not compute, naming it.
    """

    def __init__(self, pid, arm, *, name: str = "pd_drake"):
        n = arm.nv
        why = []
        if pid.n != n or pid.nu != n:
            why.append(f"a PID on every joint of {arm.name!r} ({n}), got n = {pid.n}, nu = {pid.nu}")
        if np.any(np.asarray(pid.ki) > 0):
            why.append("no integral (ki = 0)")
        if pid.derivative != "velocity" or pid.tau_d:
            why.append("the measured velocity as derivative, unfiltered (derivative='velocity', tau_d = 0)")
        if pid.gravity is not None and pid.gravity != arm.gravity:
            why.append(f"gravity compensation by {arm.name!r}'s own model (arm.gravity) or none")
        if why:
            raise ParameterError("DrakePDController: Drake's PidController + InverseDynamics compute a PD with "
                                 "gravity compensation only; expected " + "; ".join(why)
                                 + " -- use systems.PIDController for the rest")
        self.pid, self.arm = pid, arm
        self.nx, self.nu, self.period, self.needs_reference = 2 * n, n, float(pid.dt), True
        builder = DiagramBuilder()
        pd = builder.AddNamedSystem("pid", PidController(np.asarray(pid.kp, dtype=float), np.zeros(n),
                                                         np.asarray(pid.kd, dtype=float)))
        sat = builder.AddNamedSystem("saturation", Saturation(-np.asarray(pid.u_max, dtype=float),
                                                              np.asarray(pid.u_max, dtype=float)))
        zoh = builder.AddNamedSystem("zero_order_hold", ZeroOrderHold(self.period, n))
        builder.ExportInput(pd.get_input_port_desired_state(), "desired_state")
        if pid.gravity is not None:
            # InverseDynamics keeps a reference to the plant: the Diagram keeps it alive.
            self._model_plant = make_arm_plant(arm)
            grav = builder.AddNamedSystem("gravity", InverseDynamics(
                self._model_plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
            add = builder.AddNamedSystem("adder", Adder(2, n))
            builder.Connect(pd.get_output_port_control(), add.get_input_port(0))
            builder.Connect(grav.get_output_port_generalized_force(), add.get_input_port(1))
            builder.Connect(add.get_output_port(), sat.get_input_port())
            builder.ConnectInput(builder.ExportInput(pd.get_input_port_estimated_state(), "state"),
                                 grav.get_input_port_estimated_state())
        else:
            builder.Connect(pd.get_output_port_control(), sat.get_input_port())
            builder.ExportInput(pd.get_input_port_estimated_state(), "state")
        builder.Connect(sat.get_output_port(), zoh.get_input_port())
        builder.ExportOutput(zoh.get_output_port(), "torque")
        super().__init__()
        builder.BuildInto(self)
        self.set_name(name)

    def get_state_input_port(self):
        return self.GetInputPort("state")

    def get_desired_state_input_port(self):
        return self.GetInputPort("desired_state")

    def get_torque_output_port(self):
        return self.GetOutputPort("torque")
