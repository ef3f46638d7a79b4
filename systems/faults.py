"""Sensor and actuator faults as Drake blocks.

``systems.diagram.build_closed_loop`` inserts them as its
``systems.scenario.PlantScenario`` asks:

    plant state --[MeasurementNoise]--[SensorDropout]--> controller
    controller --[ActuatorDelay]--> saturation --> plant

(dropout and delay are both a ``SampleAndHold``).  All randomness is seeded and
a function of the sample index only, so a run is reproducible wherever it
executes.  The seed is a parameter of the block's Context (the one
given when the block is made is its default): one built loop serves runs with
different seeds, each setting its own (``set_seed``) in a fresh Context.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import Value
from pydrake.systems.framework import BasicVector, LeafSystem

from armstack.models.checks import as_floats, expect_int
from armstack.models.errors import ParameterError
from armstack.systems.scenario import MAX_NOISE_STD, MAX_SEED, check_delay_steps, check_noise_period


def _check_seed(seed, name: str = "seed") -> int:
    """``seed`` as an int in [0, 2**63 - 1]."""
    seed = expect_int(seed, name)
    if seed > MAX_SEED:
        raise ParameterError(f"{name}: expected an integer in [0, 2**63 - 1], got {seed!r}")
    return seed


def _check_period(period, name: str = "period") -> float:
    """A sample period in (0, 1] s."""
    value = as_floats(period)
    if value is None or value.ndim != 0 or not (np.isfinite(value) and 0 < value <= 1.0):
        raise ParameterError(f"{name}: expected a period in (0, 1] s, got {period!r}")
    return float(value)


def _seed_parameter(system, seed: int) -> int:
    """Declare ``seed`` as an abstract parameter of ``system`` (a Python int, exact at any size)."""
    return system.DeclareAbstractParameter(Value[object](int(seed)))


def _sample_rng(seed: int, k: int) -> np.random.Generator:
    """The generator of sample k of a seeded stream (independent of call order)."""
    return np.random.default_rng([int(seed), int(k)])


class MeasurementNoise(LeafSystem):
    """y = x + n_k, n_k ~ N(0, diag(std²)) drawn afresh every ``period`` from a
    seeded stream (k = floor(t / period)).

    .. pydrake_system::

        name: MeasurementNoise
        input_ports:
        - state
        output_ports:
        - measured_state
    """

    def __init__(self, nx: int, std, seed: int, period: float):
        super().__init__()
        std_arr = as_floats(std)
        if std_arr is None or std_arr.ndim > 1 or not np.all(np.isfinite(std_arr)) or np.any(std_arr < 0) \
                or np.any(std_arr > MAX_NOISE_STD):
            raise ParameterError(f"std: expected values in [0, {MAX_NOISE_STD:g}] (a scalar or [{nx}]), got {std!r}")
        if std_arr.ndim == 1 and std_arr.shape != (nx,):
            raise ParameterError(f"std: expected a scalar or ({nx},), got {std_arr.shape}")
        self._std = np.broadcast_to(std_arr, (nx,)).copy()
        self._seed, self._period = _check_seed(seed), check_noise_period(period, "period")
        self._seed_index = _seed_parameter(self, self._seed)
        self._in = self.DeclareVectorInputPort("state", nx)
        self.DeclareVectorOutputPort("measured_state", nx, self._calc)
        self.set_name("measurement_noise")

    def noise(self, t: float, seed: int | None = None) -> np.ndarray:
        """The noise [nx] added at time t (s) by the stream ``seed`` (default: the block's)."""
        k = int(np.floor(t / self._period + 1e-9))
        seed = self._seed if seed is None else seed
        return self._std * _sample_rng(seed, k).standard_normal(len(self._std))

    def set_seed(self, context, seed: int) -> None:
        """Seed the noise stream of the run in ``context`` (this block's own Context)."""
        context.get_mutable_abstract_parameter(self._seed_index).set_value(_check_seed(seed))

    def _calc(self, context, output):
        seed = context.get_abstract_parameter(self._seed_index).get_value()
        output.SetFromVector(self._in.Eval(context) + self.noise(context.get_time(), seed))


class SampleAndHold(LeafSystem):
    """Samples its input every ``period`` and holds it: with
    ``dropout_probability`` a sample is lost and the previous one repeated
    (sensor dropout); with ``delay_steps`` = d the output is the sample taken
    d periods earlier (actuator delay).

    .. pydrake_system::

        name: SampleAndHold
        input_ports:
        - u
        output_ports:
        - y
    """

    def __init__(self, n: int, period: float, *, delay_steps: int = 0, dropout_probability: float = 0.0,
                 seed: int = 0, initial=None, name: str = "sample_and_hold"):
        super().__init__()
        if not 0.0 <= dropout_probability < 1.0:  # NaN fails too
            raise ParameterError(f"dropout_probability: expected in [0, 1), got {dropout_probability!r}")
        self._n, self._d, self._p = n, check_delay_steps(delay_steps), float(dropout_probability)
        self._period = _check_period(period)
        self._seed_index = _seed_parameter(self, _check_seed(seed))
        init = np.zeros(n) if initial is None else np.asarray(initial, dtype=float)
        self._in = self.DeclareVectorInputPort("u", n)
        # The last d + 1 delivered samples, oldest first; the output is the oldest.
        self._buf = self.DeclareDiscreteState(BasicVector(np.tile(init, self._d + 1)))
        self._y = self.DeclareDiscreteState(BasicVector(init.copy()))
        self.DeclareStateOutputPort("y", self._y)
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._update)
        self.set_name(name)

    def _update(self, context, discrete_state):
        buf = context.get_discrete_state(self._buf).get_value().reshape(self._d + 1, self._n)
        u = self._in.Eval(context)
        k = int(np.floor(context.get_time() / self._period + 1e-9))
        # The dropout stream is offset from the noise stream of the same seed.
        seed = context.get_abstract_parameter(self._seed_index).get_value() + 7919
        if self._p > 0 and _sample_rng(seed, k).random() < self._p:
            u = buf[-1]  # lost: the last delivered sample again
        buf = np.vstack((buf[1:], u[None]))
        discrete_state.set_value(self._buf, buf.ravel())
        discrete_state.set_value(self._y, buf[0])

    def set_seed(self, context, seed: int) -> None:
        """Seed the dropout stream of the run in ``context`` (this block's own Context)."""
        context.get_mutable_abstract_parameter(self._seed_index).set_value(_check_seed(seed))
