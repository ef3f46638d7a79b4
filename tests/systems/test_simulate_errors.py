"""``simulate`` keeps a block's own error as it is, and calls a run "ran away"
only for a state no arm can be in: non-finite, a joint faster than
RUNAWAY_SPEED, or a joint turned far beyond any plausible range."""

import numpy as np
import pytest

from armstack.models.errors import LimitError, SimulationError
from armstack.stack.lqr import Stabiliser
from armstack.stack.pid import PID
from armstack.systems.controllers import LQRController, PIDController
from armstack.systems.diagram import build_closed_loop, simulate
from armstack.systems.runaway import (RUNAWAY_TURNS_PAST_LIMIT, RUNAWAY_TURNS_UNBOUNDED, plausible, plausible_box,
                                      runaway, runaway_bounds)

pytestmark = pytest.mark.drake


class _Failing(PIDController):
    """A PD that raises ``error`` from its fourth sample on."""

    def __init__(self, arm, error):
        super().__init__(PID.for_arm(arm, 0.01, kp=5.0, kd=1.0), name="failing_pd")
        self.error = error

    def compute(self, t, x, x_ref, memory, **extra):
        if t > 0.025:
            raise self.error
        return super().compute(t, x, x_ref, memory, **extra)


@pytest.mark.parametrize("error", [RuntimeError("the controller's own bug"), ZeroDivisionError("a slip"),
                                   LimitError("u: a typed refusal")])
def test_a_blocks_own_error_passes_through_with_its_type_and_message(error, double_pendulum):
    arm = double_pendulum
    loop = build_closed_loop(arm, _Failing(arm, error), reference=np.zeros(4))
    with pytest.raises(type(error), match=str(error)) as caught:
        simulate(loop, x0=np.zeros(4), duration=0.2)
    assert not isinstance(caught.value, SimulationError), "a bug reported as a blow-up"


def test_runaway_bounds_widen_limits_by_turns(ur5, double_pendulum):
    pendulum = double_pendulum
    lo, hi = runaway_bounds(ur5)
    np.testing.assert_allclose(hi, ur5.position_upper + RUNAWAY_TURNS_PAST_LIMIT * 2 * np.pi)
    np.testing.assert_allclose(lo, ur5.position_lower - RUNAWAY_TURNS_PAST_LIMIT * 2 * np.pi)
    lo, hi = runaway_bounds(pendulum)  # unbounded joints
    np.testing.assert_allclose(hi, RUNAWAY_TURNS_UNBOUNDED * 2 * np.pi * np.ones(2))
    x = np.r_[ur5.reference_q, np.zeros(6)]
    assert runaway(ur5, x) is None
    x[2] = 20.0
    assert "joint 'elbow_joint' ran away to q = 20 rad" in runaway(ur5, x)
    x[2], x[6] = 0.0, np.nan
    assert "non-finite (x[6] = nan)" in runaway(ur5, x)


def test_the_plausible_box_is_where_runaway_finds_nothing(ur5, double_pendulum, rng):
    """``simulate``'s per-step test (``plausible``, in ``plausible_box``) says what
    ``runaway`` says, on seeded states scattered across the box's faces, NaN and inf included."""
    for arm in (ur5, double_pendulum):
        box = lo, hi = plausible_box(arm)
        assert lo.shape == hi.shape == (arm.nq + arm.nv,)
        for _ in range(400):
            x = lo + (hi - lo) * rng.uniform(-0.05, 1.05, lo.size)
            if rng.uniform() < 0.1:
                x[rng.integers(lo.size)] = rng.choice([np.nan, np.inf, -np.inf])
            as_lists = (lo.tolist(), hi.tolist())  # as simulate's monitor passes it
            assert plausible(box, x) == plausible(as_lists, x) == (runaway(arm, x) is None), (arm.name, x)


def test_an_lqr_designed_at_a_coarse_dt_runs_away_by_position(ur5):
    """The UR5 LQR designed at dt = 0.5 s (its own check switched off) drifts
    off by turns while every speed stays plausible: a runaway, not a result."""
    arm = ur5
    st = Stabiliser(arm.discretize(0.5), *arm.equilibrium(arm.reference_q), check_sampling=False)
    loop = build_closed_loop(arm, LQRController(st))
    with pytest.raises(SimulationError, match=r"ran away at t = [0-9.]+ s under controller 'lqr': joint '\w+' ran "
                                              r"away to q = -?[0-9.]+ rad, beyond the plausible range .* \(2 turns "
                                              r"past its limit .*last plausible state \(t = [0-9.]+ s\) \["):
        simulate(loop, x0=np.r_[arm.reference_q + 0.05, np.zeros(6)], duration=20.0)


def test_an_unbounded_joint_may_spin_but_not_for_a_thousand_turns(double_pendulum):
    """A continuous joint spins legitimately (the open-loop swing-up on a
    heavier pendulum ends at q = 188 rad, v = 503 rad/s); beyond
    RUNAWAY_TURNS_UNBOUNDED turns it has diverged."""
    arm = double_pendulum
    assert runaway(arm, np.array([164.9, -188.0, 287.3, -503.2])) is None
    far = RUNAWAY_TURNS_UNBOUNDED * 2 * np.pi + 1.0
    why = runaway(arm, np.array([0.0, -far, 0.0, 0.0]))
    assert why is not None and "joint 'joint2' ran away to q = -6284 rad" in why
    assert f"({RUNAWAY_TURNS_UNBOUNDED} turns from zero (no limit on that side))" in why


def test_foreseeable_mistakes_are_typed_errors_not_exits(double_pendulum):
    """Drake would stop the process (``SystemExit``) for a logger or event
    period <= 0 and for advancing a Context backwards; armstack says why first."""
    from armstack.models.errors import ParameterError

    arm = double_pendulum
    st = Stabiliser(arm.discretize(0.01), *arm.equilibrium([0.0, 0.0]))
    for period in (0.0, -0.01, float("nan")):
        with pytest.raises(ParameterError, match=rf"period: expected a finite sample period > 0 \(s\), got {period}"):
            LQRController(st, period=period)
    loop = build_closed_loop(arm, LQRController(st))
    context = loop.diagram.CreateDefaultContext()
    simulate(loop, x0=np.zeros(4), duration=0.05, context=context)
    with pytest.raises(ParameterError, match=r"context: expected a fresh Context at t = 0 s, got one at t = 0.05"):
        simulate(loop, x0=np.zeros(4), duration=0.02, context=context)
    other = build_closed_loop(arm, LQRController(st, name="other"))
    with pytest.raises(ParameterError, match="context: expected a Context of 'closed_loop_double_pendulum_lqr'"):
        simulate(loop, x0=np.zeros(4), duration=0.02, context=other.diagram.CreateDefaultContext())


def test_html_without_a_meshcat_is_a_typed_error_that_names_the_fix(double_pendulum, tmp_path):
    from armstack.errors import ParameterError

    arm = double_pendulum
    loop = build_closed_loop(arm, PIDController(PID.for_arm(arm, 0.01, kp=5.0, kd=1.0)), reference=np.zeros(4))
    path = tmp_path / "run.html"
    with pytest.raises(ParameterError, match=r"simulate\(html=.*run\.html.*\): .*built without meshcat.*"
                                             r"build_closed_loop\(\.\.\., meshcat=make_meshcat\(\)\)"):
        simulate(loop, x0=np.zeros(4), duration=0.01, html=path)
    assert not path.exists()
