"""Book-side computations for the chapter "Why the paper's proposed row differs" (06b).

Hypotheses for the paper's proposed row of Table III (1.286 / 1.262 deg at
0.03 / 0.06 Hz), each tested on the virtual rig *without changing the rig or
its calibration*: only the controller's models, its implementation details or
the scoring window change. Nothing here is library code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from tpf.control import EstimatedTemperatureController
from tpf.control.factory import build_controller
from tpf.loop import TRAJECTORY_START_S, RunResult, tracking_run
from tpf.params import AngleModel, ThermalModel
from tpf.rig import VirtualRig

PAPER_PROPOSED = {0.03: 1.286, 0.06: 1.262}
FREQS = (0.03, 0.06)


# --------------------------------------------------------------------------- windows
def window_rms(result: RunResult) -> dict[str, float]:
    """The same run scored over different windows [deg].

    ``"whole run"`` (from t = 0, with the 5 s rest), ``"from start of trajectory"``,
    ``"first period"``, ``"last period"``, ``"last two periods"`` (this book's),
    ``"all but first period"``.
    """
    f = result.frequency_Hz
    period = 1.0 / f
    t_end = float(result.time_s[-1])
    t0 = TRAJECTORY_START_S
    n = int(round((t_end + result.time_s[1] - t0) * f))
    windows = {"whole run": (0.0, t_end), "from start of trajectory": (t0, t_end),
               "first period": (t0, t0 + period), "last period": (t_end - period, t_end),
               "last two periods": result.rms_window_s, "all but first period": (t0 + period, t_end)}
    if n < 3:
        windows.pop("all but first period")
    return {k: result.rms(w) for k, w in windows.items()}


# --------------------------------------------------------------------------- implementation variants
class DelayedCommand:
    """A controller whose command reaches the amplifier one sample late (a DA latency)."""

    def __init__(self, inner: EstimatedTemperatureController, v_rest: float) -> None:
        self.inner = inner
        self.name = inner.name + "+delay"
        self._v_rest = v_rest

    def reset(self, first) -> None:
        self.inner.reset(first)
        self._pending = self._applied = (self._v_rest, 0.0)

    def command(self, reading, theta_d_deg: float):
        # the controller knows which drive excited this reading (the one it sent a sample earlier)
        self.inner._v_last = self._applied[0]
        out, self._pending = self._pending, self.inner.command(reading, theta_d_deg)
        self._applied = out
        return out

    def trace(self):
        return self.inner.trace()


class TustinInverse:
    """Eq. (3) discretised by the bilinear (Tustin) rule instead of eq. (4)'s backward difference."""

    def __init__(self, model: AngleModel, tau_s: float, dt_s: float) -> None:
        k = 2.0 / dt_s
        # (b s + k_s) / (c (1 + tau s)), s = k (1 - z^-1) / (1 + z^-1)
        n0, n1 = model.b * k + model.k_s, -model.b * k + model.k_s
        d0, d1 = model.c * (1 + tau_s * k), model.c * (1 - tau_s * k)
        self.c0, self.c1, self.a1 = n0 / d0, n1 / d0, -d1 / d0
        self.reset()

    def reset(self, theta0_rad: float = 0.0, dT0_K: float = 0.0) -> None:
        self._theta, self._dT = theta0_rad, dT0_K

    def step(self, theta_rad: float) -> float:
        dT = self.a1 * self._dT + self.c0 * theta_rad + self.c1 * self._theta
        self._theta, self._dT = theta_rad, dT
        return dT


def scaled_angle(angle: AngleModel, gain: float = 1.0, lag: float = 1.0) -> AngleModel:
    """Eq. (1) with ``c/k_s`` times ``gain`` and ``b/k_s`` times ``lag`` (``k_s`` kept)."""
    return AngleModel(c=angle.c * gain, b=angle.b * lag, k_s=angle.k_s)


def scaled_cooling(thermal: ThermalModel, factor: float) -> ThermalModel:
    """Eq. (7) whose time constant ``-dt/ln b1`` is ``factor`` times the identified one.

    The static gains ``b_i/(1 - b1)`` are kept, so only the speed of heating and
    cooling changes: what a thermal model wrong mainly at the flexion point
    (heating to cooling) does.
    """
    b1 = thermal.b1
    b1n = math.exp(math.log(b1) / factor)
    s = (1 - b1n) / (1 - b1)
    return ThermalModel(b1n, thermal.b2 * s, thermal.b3 * s, thermal.b4 * s, thermal.b5 * s, dt_s=thermal.dt_s)


@dataclass(frozen=True)
class Variant:
    """One hypothesis, its label and its RMS at each frequency [deg]."""

    name: str
    rms: dict[float, float]

    @property
    def distance(self) -> float:
        """RMS distance from the paper's row [deg]."""
        return math.sqrt(np.mean([(self.rms[f] - PAPER_PROPOSED[f]) ** 2 for f in FREQS]))


def run_variant(thermal: ThermalModel, angle: AngleModel, frequency: float, seed: int = 1, *,
                ff_previous: str = "desired", delay: bool = False, tustin: bool = False,
                ff_thermal: ThermalModel | None = None, window=None) -> RunResult:
    """The proposed controller on the default virtual rig, with one or more implementation variants."""
    rig = VirtualRig(seed=seed, camera=False)
    ctrl = build_controller("proposed", thermal, angle, rig, ff_previous=ff_previous)
    if ff_thermal is not None:  # a different eq. (7) in the feed-forward only
        ctrl._b = (ff_thermal.b1, ff_thermal.b2, ff_thermal.b3, ff_thermal.b4, ff_thermal.b5)
    if tustin:
        ctrl._inverse = TustinInverse(angle, ctrl.config.tau_s, ctrl.config.dt_s)
    c = DelayedCommand(ctrl, ctrl.config.v_min_V) if delay else ctrl
    return tracking_run(c, frequency, rig=rig, seed=seed)


def both(fn, **kw) -> dict[float, float]:
    """``{f: rms}`` of ``fn(f, **kw)`` at both frequencies."""
    return {f: fn(f, **kw).rms() for f in FREQS}


def angle_grid(thermal: ThermalModel, angle: AngleModel, gains: Sequence[float], lags: Sequence[float],
               seed: int = 1) -> dict[float, np.ndarray]:
    """RMS [deg] of the proposed controller whose eq. (1) is scaled (rig unchanged), per frequency."""
    out = {f: np.empty((len(gains), len(lags))) for f in FREQS}
    for i, g in enumerate(gains):
        for j, l in enumerate(lags):
            model = scaled_angle(angle, g, l)
            for f in FREQS:
                out[f][i, j] = tracking_run("proposed", f, thermal, model, seed=seed).rms()
    return out


def fold(result: RunResult, values: np.ndarray, bins: int = 100) -> tuple[np.ndarray, np.ndarray]:
    """Mean of ``values`` over the scored periods of ``result``, by phase (0.5: the peak, the flexion point)."""
    m = result.scored_mask()
    phase = ((result.time_s[m] - TRAJECTORY_START_S) * result.frequency_Hz) % 1.0
    idx = np.minimum((phase * bins).astype(int), bins - 1)
    count = np.bincount(idx, minlength=bins).astype(float)
    return (np.arange(bins) + 0.5) / bins, np.bincount(idx, weights=np.asarray(values)[m], minlength=bins) / count
