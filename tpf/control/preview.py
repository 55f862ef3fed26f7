"""Preview feed-forward: the proposed controller with the exact inverse of eq. (1) on the known trajectory.

The paper's feed-forward inverts eq. (1) causally, through the low-pass of
eq. (3) (``tau = 0.7 s``), because it sees the desired angle one sample at
a time. The tracking trajectory of section IV is known in advance, so the
inverse can be exact:

``dT_d(t) = (b dtheta_d/dt + k_s theta_d) / c``    (eq. 1 solved for dT)

(with a softening spring, :class:`~tpf.params.AngleModel`, the denominator is
``c + k_s beta theta_d``; any other structure of the angle model through
:meth:`tpf.models.AngleDynamics.inverse_rise`), with the trajectory's analytic derivative, evaluated ``lead_s`` ahead of
the sample to make up for the thermal lag between the command and the
fibre's temperature. Everything else is the proposed controller: the same
PI (eqs. 9, 10), the same eq. (7) estimator, the same eq. (8)/(11)
feed-forward through the thermal model, the same limits (eq. 13) and the
same interlock.

A controller that needs the trajectory in advance has a
``set_reference(reference, dt_s)`` method; :func:`tpf.loop.run` calls it
with the run's trajectory before the run starts. A :class:`Reference`
gives the angle and its rate at any time; :class:`SinusoidReference` is
the paper's trajectory with its analytic rate, :class:`SampledReference`
any trajectory given as samples (rate by finite differences).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from .. import paper
from ..errors import ParameterError
from ..experiments import desired_angle_deg
from ..models import AngleDynamics
from ..params import AngleModel, Bridge, ControllerConfig, ThermalModel
from ..rig.interface import Reading
from .estimate import EstimatorOptions, ModelEstimator
from .pi import EstimatedTemperatureController

__all__ = ["Reference", "SinusoidReference", "SampledReference", "as_reference", "PreviewInverse",
           "PreviewController", "make_preview_controller", "DEFAULT_LEAD_S"]

#: The lead of the preview chosen by the study in :mod:`tpf.analysis.predictive` on runs the sweep does
#: not score (other frequencies and noise seeds); see the chapter "Looking ahead".
DEFAULT_LEAD_S = 0.05


@runtime_checkable
class Reference(Protocol):
    """A desired trajectory known in advance: angle [deg] and its rate [deg/s] at times ``t`` [s]."""

    def angle_deg(self, t_s): ...

    def rate_deg_s(self, t_s): ...


@dataclass(frozen=True)
class SinusoidReference:
    """Section IV's trajectory ``-A cos(2 pi f (t - t_0)) + A`` after rest, with its analytic rate.

    Callable like the trajectory function :func:`tpf.loop.run` takes (angle in degrees).
    """

    frequency_Hz: float
    amplitude_deg: float = paper.TRAJECTORY_AMPLITUDE_DEG
    start_s: float = paper.TRAJECTORY_START_S

    def __post_init__(self) -> None:
        if not self.frequency_Hz > 0:
            raise ParameterError(f"frequency must be > 0 Hz, got {self.frequency_Hz}")

    def angle_deg(self, t_s):
        return desired_angle_deg(t_s, self.frequency_Hz, self.amplitude_deg, self.start_s)

    def rate_deg_s(self, t_s):
        """``d/dt`` of :meth:`angle_deg`: ``2 pi f A sin(2 pi f (t - t_0))`` after ``t_0``, 0 before."""
        t = np.asarray(t_s, dtype=float)
        w = 2.0 * np.pi * self.frequency_Hz
        out = np.where(t < self.start_s, 0.0, self.amplitude_deg * w * np.sin(w * (t - self.start_s)))
        return float(out) if out.ndim == 0 else out

    __call__ = angle_deg


@dataclass(frozen=True)
class SampledReference:
    """A trajectory given as one angle per sample [deg]; held at its last value beyond the end.

    The rate is the central difference of the samples (one-sided at the ends).
    """

    samples_deg: np.ndarray
    dt_s: float

    def __post_init__(self) -> None:
        s = np.asarray(self.samples_deg, dtype=float)
        if s.ndim != 1 or len(s) < 2 or not np.isfinite(s).all():
            raise ParameterError("a sampled reference needs at least two finite samples")
        if not self.dt_s > 0:
            raise ParameterError(f"dt_s must be > 0, got {self.dt_s}")
        object.__setattr__(self, "samples_deg", s)
        object.__setattr__(self, "_rate", np.gradient(s, self.dt_s))

    def _at(self, values: np.ndarray, t_s, hold_end: float):
        t = np.asarray(t_s, dtype=float)
        idx = np.arange(len(values)) * self.dt_s
        out = np.interp(t, idx, values, left=values[0], right=hold_end)
        return float(out) if out.ndim == 0 else out

    def angle_deg(self, t_s):
        return self._at(self.samples_deg, t_s, self.samples_deg[-1])

    def rate_deg_s(self, t_s):
        return self._at(self._rate, t_s, 0.0)

    __call__ = angle_deg


def as_reference(trajectory, dt_s: float) -> Reference:
    """``trajectory`` as a :class:`Reference`: itself if it is one, else sampled (array) or sampled from a function."""
    if isinstance(trajectory, Reference):
        return trajectory
    if callable(trajectory):
        fn = trajectory

        @dataclass(frozen=True)
        class _FunctionReference:
            def angle_deg(self, t_s):
                return fn(t_s)

            def rate_deg_s(self, t_s):  # central difference over one sample
                t = np.asarray(t_s, dtype=float)
                return (np.asarray(fn(t + 0.5 * dt_s)) - np.asarray(fn(t - 0.5 * dt_s))) / dt_s

        return _FunctionReference()
    return SampledReference(np.asarray(trajectory, dtype=float), dt_s)


class PreviewInverse:
    """The exact inverse of eq. (1) on a known trajectory, ``lead_s`` ahead, as a per-sample filter.

    Has the interface of :class:`tpf.models.AngleInverse` (``reset``,
    ``step``), so that it can stand in for eq. (4) in the proposed
    controller: ``step`` ignores the angle it is given and returns
    ``(b dtheta_d/dt + k_s theta_d) / c`` [K] (with a softening spring
    ``(b dtheta_d/dt + k_s theta_d) / (c + k_s beta theta_d)``) at
    ``t_k + lead_s`` of its own clock (sample ``k`` since ``reset``).
    """

    def __init__(self, model: AngleModel, dt_s: float, lead_s: float = DEFAULT_LEAD_S) -> None:
        if not dt_s > 0:
            raise ParameterError(f"dt_s must be > 0, got {dt_s}")
        if not (math.isfinite(lead_s) and lead_s >= 0):
            raise ParameterError(f"lead_s must be >= 0, got {lead_s}")
        self.model = model
        self.dt_s = float(dt_s)
        self.lead_s = float(lead_s)
        self.reference: Reference | None = None
        self._dynamics = AngleDynamics(model, self.dt_s)
        self._k = 0
        self._slow = 0.0  # the slow mode's angle [rad] (models with a second time constant)
        self._table: np.ndarray | None = None

    def set_reference(self, reference: Reference) -> None:
        self.reference = reference
        self._table = None

    def desired_rise_K(self, t_s) -> np.ndarray:
        """``dT_d`` [K] of eq. (1) at times ``t_s`` (no lead).

        The inverse of the angle model (:meth:`tpf.models.AngleDynamics.inverse_rise`). A model with a
        slow mode has a state: ``t_s`` are then taken as consecutive samples from rest.
        """
        if self.reference is None:
            raise ParameterError("the preview controller needs the trajectory in advance: call set_reference "
                                 "(tpf.loop.run does)")
        th = np.radians(self.reference.angle_deg(t_s))
        dth = np.radians(self.reference.rate_deg_s(t_s))
        dyn = self._dynamics
        if not self.model.has_slow_mode:
            # b dtheta/dt + k_s (1 - beta dT) theta = c dT, solved for dT (beta = 0: the paper's eq. 1)
            return dyn.inverse_rise(th, dth)
        out, slow = np.empty(np.shape(th)), 0.0
        for i, (a, r) in enumerate(zip(np.ravel(th), np.ravel(dth))):
            out.flat[i] = d = dyn.inverse_rise(a, r, slow)
            slow = dyn.slow_next(slow, d)
        return float(out) if out.ndim == 0 else out

    def reset(self) -> None:
        self._k = 0
        self._slow = 0.0

    def step(self, theta_rad: float) -> float:  # noqa: ARG002 - the trajectory is known in advance
        k = self._k
        self._k = k + 1
        t = k * self.dt_s + self.lead_s
        if not self.model.has_slow_mode:
            return float(self.desired_rise_K(t))
        if self.reference is None:
            raise ParameterError("the preview controller needs the trajectory in advance: call set_reference "
                                 "(tpf.loop.run does)")
        dyn = self._dynamics
        d = float(dyn.inverse_rise(math.radians(float(self.reference.angle_deg(t))),
                                   math.radians(float(self.reference.rate_deg_s(t))), self._slow))
        self._slow = dyn.slow_next(self._slow, d)
        return d


class PreviewController(EstimatedTemperatureController):
    """The proposed controller (eqs. 7-13) with :class:`PreviewInverse` in place of eq. (4).

    Parameters
    ----------
    thermal, angle, bridge, config, estimator, max_rise_K, u_ff_limit
        As for :class:`~tpf.control.pi.EstimatedTemperatureController`.
    lead_s
        How far ahead of the sample the inverse of eq. (1) is evaluated [s].
    """

    def __init__(self, thermal: ThermalModel, angle: AngleModel, bridge: Bridge,
                 config: ControllerConfig | None = None, lead_s: float = DEFAULT_LEAD_S, **kwargs) -> None:
        # the parent's eq. (4) is replaced below, so it is built on the linear part of the angle model
        super().__init__(thermal, angle.eq1_part(), bridge, config=config, feedforward=True,
                         **kwargs)
        self.angle = angle
        self._inverse = PreviewInverse(angle, self.config.dt_s, lead_s)
        self.lead_s = float(lead_s)
        self.name = "preview"

    def set_reference(self, reference, dt_s: float | None = None) -> None:
        """The run's trajectory (a :class:`Reference`, a function of time, or samples)."""
        self._inverse.set_reference(as_reference(reference, dt_s if dt_s is not None else self.config.dt_s))

    def reset(self, first: Reading) -> None:
        if self._inverse.reference is None:
            raise ParameterError("the preview controller needs the trajectory in advance: call set_reference "
                                 "(tpf.loop.run does)")
        super().reset(first)


def make_preview_controller(thermal: ThermalModel, angle: AngleModel, rig, config: ControllerConfig | None = None,
                            *, lead_s: float = DEFAULT_LEAD_S, estimator_options: EstimatorOptions | None = None,
                            estimator=None, **kwargs) -> PreviewController:
    """The preview controller for ``rig`` (its bridge and sampling period), with the paper's eq. (7) estimator.

    ``estimator`` replaces the estimator (e.g. a Kalman filter from
    :func:`tpf.control.kalman.make_estimator`); ``kwargs`` go to
    :class:`PreviewController`.
    """
    config = config if config is not None else ControllerConfig(dt_s=rig.sample_period_s)
    if estimator is None:
        estimator = ModelEstimator(thermal, rig.bridge, config.v_min_V, config.dt_s,
                                   options=estimator_options if estimator_options is not None else EstimatorOptions())
    return PreviewController(thermal, angle, rig.bridge, config=config, lead_s=lead_s, estimator=estimator, **kwargs)
