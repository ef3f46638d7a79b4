"""QP backends of the linear MPC (``stack.mpc.MPC``), behind one interface.

Each backend takes a ``stack.horizon.HorizonProblem`` and its option record
and owns its solver state (a workspace per run) and its multipliers' layout:

* ``"osqp"`` (``stack.qp.sparse``): the sparse states-and-controls QP on OSQP;
* ``"dense"`` (``stack.qp.dense``): the condensed QP (``stack.qp.condense``,
  ``stack.qp.daqp_qp``, row screening in ``stack.qp.screening``) on DAQP;
* ``"auto"`` (``stack.qp.auto.auto_backend``): dense up to the measured crossover.

``make_backend(name, problem, options)`` is the only place a name is read;
``register_backend(name, factory)`` plugs in another solver.
"""

from armstack.stack.qp.auto import AUTO_MAX_CONTROLS, AUTO_MAX_ROW_ENTRIES, auto_backend
from armstack.stack.qp.base import (ACTIVE_RTOL, OSQP_INFTY, Linearisation, MPCMemory, QPBackend, StepResult,
                                    Workspace, backend_names, bad_vectors, bound_activity, make_backend,
                                    register_backend, resolve_backend, same_memory, unregister_backend)
from armstack.stack.qp.condense import Condensed, DenseSolution, KnotRows, condense
from armstack.stack.qp.daqp_qp import DAQP_INFINITY, DenseQP
from armstack.stack.qp.dense import DenseBackend, DenseWorkspace
from armstack.stack.qp.options import DENSE_DEFAULTS, OSQP_DEFAULTS, DenseOptions, OSQPOptions
from armstack.stack.qp.sparse import OSQPBackend, OSQPWorkspace, RowBlock

__all__ = ["ACTIVE_RTOL", "AUTO_MAX_CONTROLS", "AUTO_MAX_ROW_ENTRIES", "Condensed", "DAQP_INFINITY",
           "DENSE_DEFAULTS", "DenseBackend", "DenseOptions", "DenseQP", "DenseSolution", "DenseWorkspace",
           "KnotRows", "Linearisation", "MPCMemory", "OSQPBackend", "OSQPOptions", "OSQPWorkspace", "OSQP_DEFAULTS",
           "OSQP_INFTY", "QPBackend", "RowBlock", "StepResult", "Workspace", "auto_backend", "backend_names",
           "bad_vectors", "bound_activity", "condense", "make_backend", "register_backend", "resolve_backend",
           "same_memory", "unregister_backend"]
