"""The scenario of a closed-loop run: everything about the simulated world that
the controller does not choose, in one frozen, checked object.

``PlantScenario`` says which arm is simulated (by default the controller's
own), its plant time step, what the controller's model does not know (a
payload at the end effector, viscous joint friction), the external torques
that hit it (``TorquePulse`` s), the obstacles around it (a ``models.scene.Scene``,
welded into the plant with the arm's collision geometry) and the sensor and
actuator faults between plant and controller.  ``systems.diagram.build_closed_loop`` turns it into
the diagram::

    plant state --[MeasurementNoise]--[SensorDropout]--> controller
    controller --[ActuatorDelay]--> saturation --> plant (+ disturbances)

All randomness is seeded and a function of the sample index only, so a run is
reproducible wherever it executes.  The checks run when the scenario is made,
before anything reaches Drake.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armstack.models.checks import as_floats, expect_finite
from armstack.models.errors import ParameterError, ShapeError
from armstack.models.scene import Scene


#: The ranges of the scenario's fields (and of the fault blocks'), each far
#: beyond any run armstack makes and well inside what Drake and memory take.
MAX_PULSE_START = 1e6  # s: eleven days of simulated time
MAX_PULSE_DURATION = 1e9  # s, when finite (``TorquePulse.steady``'s "no end"); inf is allowed too
MAX_NOISE_STD = 100.0  # rad, rad/s
MAX_FRICTION = 1e3  # N·m·s/rad, as models.urdf.MAX_JOINT_DAMPING
MAX_NOISE_PERIOD = 1.0  # s
MAX_DELAY_STEPS = 1000  # controller periods (the delay line holds d + 1 samples)
MAX_SEED = 2**63 - 1


def check_seed(seed, name: str = "noise_seed") -> int:
    """``seed`` as an int in [0, ``MAX_SEED``] (numpy's ``default_rng`` takes no negative seed).

    Raises:
        ParameterError: naming the field, the range and the value.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ParameterError(f"{name}: expected an integer, got {seed!r}")
    if not 0 <= seed <= MAX_SEED:
        raise ParameterError(f"{name}: expected an integer in [0, 2**63 - 1], got {seed!r}")
    return int(seed)


def check_delay_steps(delay_steps, name: str = "delay_steps") -> int:
    """``delay_steps`` as an int in [0, ``MAX_DELAY_STEPS``] (a whole float is taken).

    Raises:
        ParameterError: naming the field, the range and the value.
    """
    if (isinstance(delay_steps, bool) or not isinstance(delay_steps, (int, np.integer, float))
            or not np.isfinite(delay_steps) or int(delay_steps) != delay_steps or delay_steps < 0):
        raise ParameterError(f"{name}: expected an integer >= 0, got {delay_steps!r}")
    if delay_steps > MAX_DELAY_STEPS:
        raise ParameterError(f"{name}: expected an integer in [0, {MAX_DELAY_STEPS}] (controller periods), "
                             f"got {delay_steps!r}")
    return int(delay_steps)


def check_noise_period(period, name: str = "noise_period") -> float:
    """``period`` as a float in (0, ``MAX_NOISE_PERIOD``] (s).

    Raises:
        ParameterError: naming the field, the range and the value.
    """
    value = as_floats(period)
    if value is None or value.ndim != 0 or not (np.isfinite(value) and value > 0):
        raise ParameterError(f"{name}: expected a finite period > 0 (s), got {period!r}")
    if value > MAX_NOISE_PERIOD:
        raise ParameterError(f"{name}: expected a period in (0, {MAX_NOISE_PERIOD:g}] s, got {period!r}")
    return float(value)


@dataclass(frozen=True)
class TorquePulse:
    """An external joint torque ``tau`` [nv] (N·m) applied on [start, start + duration).

    Checked when made: ``start`` a time in [0, ``MAX_PULSE_START``] (s),
    ``duration`` in (0, ``MAX_PULSE_DURATION``] (s; ``inf`` for a load that never ends), ``tau`` a non-empty sequence of finite
    torques, stored as a tuple of floats; its length is checked against the
    plant's nv when the pulse is wired (``build_closed_loop``).

    Raises:
        ParameterError: a bad start or duration.  ShapeError, NonFiniteError:
            a bad tau.  (Each names the field and its value.)
    """

    start: float
    duration: float
    tau: tuple[float, ...]

    def __post_init__(self):
        start = _pulse_number(self.start, "start")
        duration = _pulse_number(self.duration, "duration")
        if not (np.isfinite(start) and start >= 0):
            raise ParameterError(f"TorquePulse.start: expected a finite time >= 0 (s), got {self.start!r}")
        if start > MAX_PULSE_START:
            raise ParameterError(f"TorquePulse.start: expected a time in [0, {MAX_PULSE_START:g}] s, "
                                 f"got {self.start!r}")
        if not duration > 0:  # NaN fails too
            raise ParameterError(f"TorquePulse.duration: expected a time > 0 (s; inf for no end), "
                                 f"got {self.duration!r}")
        if np.isfinite(duration) and duration > MAX_PULSE_DURATION:
            raise ParameterError(f"TorquePulse.duration: expected a time in (0, {MAX_PULSE_DURATION:g}] s "
                                 f"(or inf for no end), got {self.duration!r}")
        try:
            tau = np.asarray(self.tau, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ShapeError(f"TorquePulse.tau: expected a sequence of torques (N·m), got {self.tau!r}") from exc
        if tau.ndim != 1 or tau.size == 0:
            raise ShapeError(f"TorquePulse.tau: expected a non-empty sequence of torques (N·m), got shape {tau.shape}")
        expect_finite(tau, "TorquePulse.tau")
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "duration", duration)
        object.__setattr__(self, "tau", tuple(float(t) for t in tau))

    @classmethod
    def steady(cls, tau, start: float = 0.0) -> TorquePulse:
        """A steady load ``tau`` [nv] (N·m) from ``start`` on."""
        return cls(start, 1e9, tuple(tau))


def _pulse_number(value, field: str) -> float:
    if isinstance(value, bool):
        raise ParameterError(f"TorquePulse.{field}: expected a number of seconds, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"TorquePulse.{field}: expected a number of seconds, got {value!r}") from exc


def _scalar_or_tuple(arr: np.ndarray):
    """A checked scalar as a float, a checked vector as a tuple of floats."""
    return float(arr) if arr.ndim == 0 else tuple(float(a) for a in arr)


@dataclass(frozen=True)
class PlantScenario:
    """The simulated world of one closed-loop run.

    Attributes:
        plant_arm: the simulated ``models.Arm`` when it differs from the
            controller's (None: the controller's arm), e.g. a heavier link;
            its torque limits saturate the plant input.
        time_step: plant time step (s) in [0, ``systems.plant.MAX_TIME_STEP``]; 0 for a continuous plant.
        payload: (mass kg, [3] offset m in the ee frame): an unmodelled point
            mass at the plant arm's end effector, or None.
        friction: [nv] or scalar viscous joint friction of the plant
            (N·m·s/rad, in [0, ``MAX_FRICTION``]), unknown to the controller's model.
        disturbances: ``TorquePulse`` s added to the plant's generalized
            forces (``TorquePulse.steady`` for a steady load).
        noise_std: [nx] or scalar std of additive Gaussian measurement noise,
            in [0, ``MAX_NOISE_STD``].
        noise_seed: seed of the noise and dropout streams, in [0, 2**63 - 1].
        noise_period: period at which the noise is resampled (s), in (0, ``MAX_NOISE_PERIOD``].
        dropout_probability: probability that a sample is lost (the last
            delivered measurement is held instead), in [0, 1).
        delay_steps: actuator delay in controller periods, an integer in [0, ``MAX_DELAY_STEPS``].
        scene: the obstacles (``models.scene.Scene``) welded into the plant, with
            the plant arm's collision geometry (``systems.scene``), or None:
            no contact at all.

    Vectors are stored as tuples of floats, so a scenario compares and hashes
    by value (the scene by identity: a ``Scene`` compares as the object it is).

    Raises:
        ParameterError: a field out of its range, named with its value.
        TypeError: a disturbance that is not a ``TorquePulse`` (each pulse
            checks its own fields when made), a plant_arm that is not an arm,
            or a scene that is not a ``models.scene.Scene``.
    """

    plant_arm: object | None = None
    time_step: float = 0.0
    payload: tuple | None = None
    friction: float | tuple = 0.0
    disturbances: tuple = ()
    noise_std: float | tuple = 0.0
    noise_seed: int = 0
    noise_period: float = 0.001
    dropout_probability: float = 0.0
    delay_steps: int = 0
    scene: Scene | None = None

    def __post_init__(self):
        from armstack.systems.plant import check_payload, check_time_step

        if self.scene is not None and not isinstance(self.scene, Scene):
            raise TypeError(f"scene: expected a models.scene.Scene (or None for no obstacles), got {self.scene!r}")

        if self.plant_arm is not None and not all(hasattr(self.plant_arm, a) for a in ("nq", "nv", "torque_limits")):
            raise TypeError(f"plant_arm: expected a models.Arm (or None for the controller's), got {self.plant_arm!r}")
        object.__setattr__(self, "time_step", check_time_step(self.time_step))
        if self.payload is not None:
            object.__setattr__(self, "payload", check_payload(self.payload))
        if not (0.0 <= self.dropout_probability < 1.0):
            raise ParameterError(f"dropout_probability: expected in [0, 1), got {self.dropout_probability!r}")
        object.__setattr__(self, "delay_steps", check_delay_steps(self.delay_steps))
        object.__setattr__(self, "noise_seed", check_seed(self.noise_seed))
        for name, hi, unit in (("noise_std", MAX_NOISE_STD, "rad, rad/s"), ("friction", MAX_FRICTION, "N·m·s/rad")):
            value = getattr(self, name)
            arr = as_floats(value)
            if arr is None or arr.ndim > 1 or not np.all(np.isfinite(arr)) or np.any(arr < 0):
                raise ParameterError(f"{name}: expected finite values >= 0 (a scalar or a vector), got {value!r}")
            if np.any(arr > hi):
                raise ParameterError(f"{name}: expected values in [0, {hi:g}] ({unit}; a scalar or a vector), "
                                     f"got {value!r}")
            object.__setattr__(self, name, _scalar_or_tuple(arr))
        object.__setattr__(self, "noise_period", check_noise_period(self.noise_period))
        try:
            disturbances = tuple(self.disturbances)
        except TypeError:
            raise TypeError(f"disturbances: expected a sequence of TorquePulse, got {self.disturbances!r}") from None
        for p in disturbances:
            if not isinstance(p, TorquePulse):
                raise TypeError(f"disturbances: expected TorquePulse entries, got {p!r}")
        object.__setattr__(self, "disturbances", disturbances)
