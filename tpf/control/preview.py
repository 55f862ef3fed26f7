"""Preview feed-forward: the proposed controller with eq. (1) inverted exactly (not through eq. 3's low-pass),
``lead_s`` ahead, on the trajectory known in advance (:func:`tpf.loop.run` calls ``set_reference``)."""

from __future__ import annotations

import math
from collections.abc import Callable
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

#: The preview's lead [s], chosen by the book's predictive study on runs the sweep does not score.
DEFAULT_LEAD_S = 0.05
_NO_REFERENCE = "the preview controller needs the trajectory in advance: call set_reference (tpf.loop.run does)"


@runtime_checkable
class Reference(Protocol):
    """A desired trajectory known in advance: angle [deg] and its rate [deg/s] at times ``t`` [s]."""

    def angle_deg(self, t_s): ...

    def rate_deg_s(self, t_s): ...


@dataclass(frozen=True)
class SinusoidReference:
    """Section IV's trajectory ``A - A cos(2 pi f (t - t_0))`` [deg] after rest, analytic rate; ``f > 0``."""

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
        t, w = np.asarray(t_s, dtype=float), 2.0 * np.pi * self.frequency_Hz
        out = np.where(t < self.start_s, 0.0, self.amplitude_deg * w * np.sin(w * (t - self.start_s)))
        return float(out) if out.ndim == 0 else out

    __call__ = angle_deg


@dataclass(frozen=True)
class SampledReference:
    """A trajectory as one angle per sample [deg], held beyond the end; rate by central differences."""

    samples_deg: np.ndarray
    dt_s: float

    def __post_init__(self) -> None:
        s = np.asarray(self.samples_deg, dtype=float)
        if s.ndim != 1 or len(s) < 2 or not np.isfinite(s).all() or not self.dt_s > 0:
            raise ParameterError(f"a sampled reference needs two or more finite samples and dt_s > 0 "
                                 f"(got {s.size} samples, dt_s={self.dt_s})")
        object.__setattr__(self, "samples_deg", s)
        object.__setattr__(self, "_rate", np.gradient(s, self.dt_s))

    def _at(self, values: np.ndarray, t_s, end: float):
        out = np.interp(np.asarray(t_s, dtype=float), np.arange(len(values)) * self.dt_s, values, values[0], end)
        return float(out) if out.ndim == 0 else out

    def angle_deg(self, t_s):
        return self._at(self.samples_deg, t_s, self.samples_deg[-1])

    def rate_deg_s(self, t_s):
        return self._at(self._rate, t_s, 0.0)

    __call__ = angle_deg


@dataclass(frozen=True)
class _FunctionReference:
    fn: Callable
    dt_s: float

    def angle_deg(self, t_s):
        return self.fn(t_s)

    def rate_deg_s(self, t_s):  # central difference over one sample
        t, h = np.asarray(t_s, dtype=float), 0.5 * self.dt_s
        return (np.asarray(self.fn(t + h)) - np.asarray(self.fn(t - h))) / self.dt_s


def as_reference(trajectory, dt_s: float) -> Reference:
    """``trajectory`` as a :class:`Reference`: itself, or a function of time, or samples every ``dt_s``."""
    if isinstance(trajectory, Reference):
        return trajectory
    if callable(trajectory):
        return _FunctionReference(trajectory, dt_s)
    return SampledReference(np.asarray(trajectory, dtype=float), dt_s)


class PreviewInverse:
    """The exact inverse of eq. (1), ``lead_s`` [s] ahead, in place of eq. (4) (``reset`` and ``step`` as
    :class:`tpf.models.AngleInverse`): ``step`` ignores its angle, returns ``dT_d`` [K] at ``t_k + lead_s``."""

    def __init__(self, model: AngleModel, dt_s: float, lead_s: float = DEFAULT_LEAD_S) -> None:
        if not (dt_s > 0 and math.isfinite(lead_s) and lead_s >= 0):
            raise ParameterError(f"need dt_s > 0 and a finite lead_s >= 0, got dt_s={dt_s}, lead_s={lead_s}")
        self.model, self.dt_s, self.lead_s = model, float(dt_s), float(lead_s)
        self.reference: Reference | None = None
        self._dynamics = AngleDynamics(model, self.dt_s)
        self.reset()

    def set_reference(self, reference: Reference) -> None:
        self.reference = reference

    def _rise(self, t_s, slow: float = 0.0):
        ref = self.reference
        if ref is None:
            raise ParameterError(_NO_REFERENCE)
        return self._dynamics.inverse_rise(np.radians(ref.angle_deg(t_s)), np.radians(ref.rate_deg_s(t_s)), slow)

    def desired_rise_K(self, t_s) -> np.ndarray:
        """``dT_d`` [K] at times ``t_s`` (no lead); with a slow mode, ``t_s`` are consecutive samples from rest."""
        if not self.model.has_slow_mode:
            return self._rise(t_s)
        t = np.asarray(t_s, dtype=float)
        out, slow = np.empty(t.shape), 0.0
        for i, ti in enumerate(t.ravel()):
            out.flat[i] = d = self._rise(ti, slow)
            slow = self._dynamics.slow_next(slow, d)
        return float(out) if out.ndim == 0 else out

    def reset(self) -> None:
        self._k = 0
        self._slow = 0.0  # the slow mode's angle [rad] (models with a second time constant)

    def step(self, theta_rad: float) -> float:  # noqa: ARG002 - the trajectory is known in advance
        t = self._k * self.dt_s + self.lead_s
        self._k += 1
        d = float(self._rise(t, self._slow))
        if self.model.has_slow_mode:
            self._slow = self._dynamics.slow_next(self._slow, d)
        return d


class PreviewController(EstimatedTemperatureController):
    """The proposed controller (eqs. 7-13) with :class:`PreviewInverse`, ``lead_s`` [s] ahead, in place of
    eq. (4); other arguments as :class:`~tpf.control.pi.EstimatedTemperatureController`."""

    def __init__(self, thermal: ThermalModel, angle: AngleModel, bridge: Bridge,
                 config: ControllerConfig | None = None, lead_s: float = DEFAULT_LEAD_S, **kwargs) -> None:
        super().__init__(thermal, angle.eq1_part(), bridge, config=config, feedforward=True, **kwargs)
        self.angle, self.lead_s, self.name = angle, float(lead_s), "preview"
        self._inverse = PreviewInverse(angle, self.config.dt_s, lead_s)

    def set_reference(self, reference, dt_s: float | None = None) -> None:
        """The run's trajectory (a :class:`Reference`, a function of time, or samples)."""
        self._inverse.set_reference(as_reference(reference, dt_s if dt_s is not None else self.config.dt_s))

    def reset(self, first: Reading) -> None:
        if self._inverse.reference is None:
            raise ParameterError(_NO_REFERENCE)
        super().reset(first)


def make_preview_controller(thermal: ThermalModel, angle: AngleModel, rig, config: ControllerConfig | None = None,
                            *, lead_s: float = DEFAULT_LEAD_S, estimator_options: EstimatorOptions | None = None,
                            estimator=None, **kwargs) -> PreviewController:
    """The preview controller for ``rig`` (its bridge, sampling period), by default with the eq. (7) estimator."""
    config = config if config is not None else ControllerConfig(dt_s=rig.sample_period_s)
    if estimator is None:
        estimator = ModelEstimator(thermal, rig.bridge, config.v_min_V, config.dt_s, options=estimator_options)
    return PreviewController(thermal, angle, rig.bridge, config=config, lead_s=lead_s, estimator=estimator, **kwargs)
