"""Faults for robustness studies, as Drake blocks and plant options.

``Faults`` collects what ``systems.diagram.build_closed_loop`` inserts:

    plant state --[MeasurementNoise]--[SensorDropout]--> controller
    controller --[ActuatorDelay]--> saturation --> plant (+ disturbances)

and what changes the plant itself (viscous joint friction the controller's
model lacks, an unmodelled payload).  All randomness is seeded and a function
of the sample index only, so a run is reproducible wherever it executes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from armstack.models.errors import ParameterError


def _floats(value) -> np.ndarray | None:
    """``value`` as a float array, or None if it is not numeric."""
    if isinstance(value, bool):
        return None
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return None


def _sample_rng(seed: int, k: int) -> np.random.Generator:
    """The generator of sample k of a seeded stream (independent of call order)."""
    return np.random.default_rng([int(seed), int(k)])


@dataclass(frozen=True)
class Faults:
    """Faults of one closed-loop run.

    Attributes:
        noise_std: [nx] or scalar std of additive Gaussian measurement noise.
        noise_seed: seed of the noise and dropout streams.
        noise_period: period at which the noise is resampled (s).
        dropout_probability: probability that a sample is lost (the last
            delivered measurement is held instead).
        delay_steps: actuator delay in controller periods.
        friction: [nv] or scalar viscous joint friction of the plant (N·m·s/rad).
        payload: (mass kg, [3] offset m) unmodelled end-effector payload.
        disturbances: ``TorquePulse`` s (use a long one for a steady load).
    """

    noise_std: float | tuple = 0.0
    noise_seed: int = 0
    noise_period: float = 0.001
    dropout_probability: float = 0.0
    delay_steps: int = 0
    friction: float | tuple = 0.0
    payload: tuple | None = None
    disturbances: tuple = field(default_factory=tuple)

    def __post_init__(self):
        """Check every field before any of it reaches Drake.

        Raises:
            ParameterError: a field out of its range, named with its value.
            TypeError: a disturbance that is not a ``TorquePulse`` (each pulse
                checks its own fields when made).
        """
        from armstack.systems.diagram import TorquePulse

        if not (0.0 <= self.dropout_probability < 1.0):
            raise ParameterError(f"dropout_probability: expected in [0, 1), got {self.dropout_probability!r}")
        if (isinstance(self.delay_steps, bool) or not isinstance(self.delay_steps, (int, np.integer, float))
                or not np.isfinite(self.delay_steps) or int(self.delay_steps) != self.delay_steps
                or self.delay_steps < 0):
            raise ParameterError(f"delay_steps: expected an integer >= 0, got {self.delay_steps!r}")
        if isinstance(self.noise_seed, bool) or not isinstance(self.noise_seed, (int, np.integer)):
            raise ParameterError(f"noise_seed: expected an integer, got {self.noise_seed!r}")
        for name in ("noise_std", "friction"):
            value = getattr(self, name)
            arr = _floats(value)
            if arr is None or arr.ndim > 1 or not np.all(np.isfinite(arr)) or np.any(arr < 0):
                raise ParameterError(f"{name}: expected finite values >= 0 (a scalar or a vector), got {value!r}")
        period = _floats(self.noise_period)
        if period is None or period.ndim != 0 or not (np.isfinite(period) and period > 0):
            raise ParameterError(f"noise_period: expected a finite period > 0 (s), got {self.noise_period!r}")
        disturbances = tuple(self.disturbances)
        for p in disturbances:
            if not isinstance(p, TorquePulse):
                raise TypeError(f"disturbances: expected TorquePulse entries, got {p!r}")
        object.__setattr__(self, "disturbances", disturbances)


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
        self._std = np.broadcast_to(np.asarray(std, dtype=float), (nx,)).copy()
        self._seed, self._period = int(seed), float(period)
        self._in = self.DeclareVectorInputPort("state", nx)
        self.DeclareVectorOutputPort("measured_state", nx, self._calc)
        self.set_name("measurement_noise")

    def noise(self, t: float) -> np.ndarray:
        k = int(np.floor(t / self._period + 1e-9))
        return self._std * _sample_rng(self._seed, k).standard_normal(len(self._std))

    def _calc(self, context, output):
        output.SetFromVector(self._in.Eval(context) + self.noise(context.get_time()))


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
        self._n, self._d, self._p, self._seed = n, int(delay_steps), float(dropout_probability), int(seed) + 7919
        self._period = float(period)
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
        if self._p > 0 and _sample_rng(self._seed, k).random() < self._p:
            u = buf[-1]  # lost: the last delivered sample again
        buf = np.vstack((buf[1:], u[None]))
        discrete_state.set_value(self._buf, buf.ravel())
        discrete_state.set_value(self._y, buf[0])
