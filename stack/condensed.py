"""Compatibility names of the condensed dense QP, which lives in ``stack.qp``
(``stack.qp.condense``, ``stack.qp.daqp_qp``, ``stack.qp.screening``, ``stack.qp.auto``)."""

from armstack.stack.qp.auto import AUTO_MAX_CONTROLS, AUTO_MAX_ROW_ENTRIES, auto_backend
from armstack.stack.qp.base import ACTIVE_RTOL, bound_activity
from armstack.stack.qp.condense import Condensed, DenseSolution, KnotRows, condense
from armstack.stack.qp.daqp_qp import DAQP_INFINITY, MODES, DenseQP
from armstack.stack.qp.screening import SCREEN_SHRINK_STEPS, SCREEN_SLOTS

__all__ = ["ACTIVE_RTOL", "AUTO_MAX_CONTROLS", "AUTO_MAX_ROW_ENTRIES", "Condensed", "DAQP_INFINITY", "DenseQP",
           "DenseSolution", "KnotRows", "MODES", "SCREEN_SHRINK_STEPS", "SCREEN_SLOTS", "auto_backend",
           "bound_activity", "condense"]
