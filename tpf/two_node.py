"""The Kalman filters' models: a bridge reading (eq. 14 with the specification) and two thermal nodes."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .errors import FitError, ParameterError
from .models import bridge_resistance
from .params import COPPER_TCR_PER_K, Bridge, Instruments

__all__ = ["SensorModel", "TwoNodeModel"]


@dataclass(frozen=True)
class SensorModel:
    """One bridge reading, eq. (14), with the specification: noise at the AD input [V rms], AD and DA counts [V],
    amplifier offset [V] (subtracted from ``V_out``), copper's TCR at 20 degC [1/K], ``R_o``'s temperature [degC]."""

    bridge: Bridge
    noise_V: float
    adc_lsb_V: float
    dac_lsb_V: float
    offset_V: float = 0.0
    tcr_per_K: float = COPPER_TCR_PER_K
    ambient_C: float = 25.0

    def __post_init__(self) -> None:
        for name in ("noise_V", "adc_lsb_V", "dac_lsb_V", "offset_V", "tcr_per_K", "ambient_C"):
            if not math.isfinite(getattr(self, name)):
                raise ParameterError(f"SensorModel.{name} must be finite")
        if self.noise_V < 0 or self.adc_lsb_V < 0 or self.dac_lsb_V < 0 or not self.tcr_per_K > 0:
            raise ParameterError("SensorModel: noise and resolutions must be >= 0 and the TCR > 0")

    @classmethod
    def from_instruments(cls, bridge: Bridge, instruments: Instruments | None = None, offset_V: float = 0.0,
                         ambient_C: float = 25.0, tcr_per_K: float = COPPER_TCR_PER_K) -> SensorModel:
        ins = instruments if instruments is not None else Instruments()
        return cls(bridge=bridge, noise_V=ins.bridge_noise_V, adc_lsb_V=ins.adc_lsb_V, dac_lsb_V=ins.dac_lsb_V,
                   offset_V=offset_V, tcr_per_K=tcr_per_K, ambient_C=ambient_C)

    @property
    def voltage_variance_V2(self) -> float:
        """Variance of one AD reading of ``V_out``, ``sigma_n^2 + lsb^2/12`` [V^2]."""
        return self.noise_V**2 + self.adc_lsb_V**2 / 12.0

    def applied_drive(self, v_cmd):
        """The drive applied for a command: rounded to one DA count, 0 if not positive [V]."""
        lsb = self.dac_lsb_V
        if isinstance(v_cmd, float):  # the filters' per-sample path
            return 0.0 if not v_cmd > 0.0 else (((v_cmd / lsb + 0.5) // 1.0) * lsb if lsb > 0 else v_cmd)
        v = np.asarray(v_cmd, dtype=float)
        out = np.where(v > 0, np.floor(v / lsb + 0.5) * lsb if lsb > 0 else v, 0.0)
        return float(out) if out.ndim == 0 else out

    def resistance(self, v_out, v_cmd):
        """Eq. (14) on the offset-corrected reading with the applied drive [ohm]."""
        return bridge_resistance(np.asarray(v_out, dtype=float) - self.offset_V, self.applied_drive(v_cmd), self.bridge)

    def resistance_slope(self, R, v_e):
        """``|dR/dV_out|`` of eq. (14) at resistance ``R`` and drive ``v_e``: ``R3 (R + R2)^2 / (R2 R4 V_e)``."""
        b = self.bridge
        s = R + b.R2_ohm
        return b.R3_ohm * s * s / (b.R2_ohm * b.R4_ohm * v_e)

    def resistance_variance(self, v_out, v_cmd):
        """Variance of :meth:`resistance` [ohm^2]."""
        slope = self.resistance_slope(self.resistance(v_out, v_cmd), self.applied_drive(v_cmd))
        return slope * slope * self.voltage_variance_V2

    def ohm_per_K(self, R_o: float) -> float:
        """``dR/dT`` of the heater at ``R_o``, ``R_o alpha / (1 + alpha (T_a - 20))`` [ohm/K]."""
        a = self.tcr_per_K
        return R_o * a / (1.0 + a * (self.ambient_C - 20.0))


@dataclass(frozen=True)
class TwoNodeModel:
    """Eq. (5) split in two nodes: ``C_w dT_w' = P - G_w dT_w - G_wf (dT_w - dT_f)``, ``C_f dT_f' = G_wf (dT_w -
    dT_f)``, above rest (capacities [J/K], conductances [W/K])."""

    C_w_J_per_K: float
    G_w_W_per_K: float
    G_wf_W_per_K: float
    C_f_J_per_K: float
    dt_s: float = 0.01

    def __post_init__(self) -> None:
        for name in ("C_w_J_per_K", "G_w_W_per_K", "G_wf_W_per_K", "C_f_J_per_K", "dt_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ParameterError(f"TwoNodeModel.{name} must be finite and > 0, got {v!r}")

    def continuous(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A_c, B_c)`` of ``x' = A_c x + B_c P``, ``x = [dT_w, dT_f]``."""
        cw, cf, gw, gwf = self.C_w_J_per_K, self.C_f_J_per_K, self.G_w_W_per_K, self.G_wf_W_per_K
        return np.array([[-(gw + gwf) / cw, gwf / cw], [gwf / cf, -gwf / cf]]), np.array([1.0 / cw, 0.0])

    def discrete(self) -> tuple[np.ndarray, np.ndarray]:
        """Zero-order hold ``x_k = A x_{k-1} + B P_k``; FitError if not finite."""
        from scipy import linalg

        a, b = self.continuous()
        m = np.zeros((3, 3))
        m[:2, :2] = a * self.dt_s
        m[:2, 2] = b * self.dt_s
        e = linalg.expm(m)
        ad, bd = e[:2, :2], e[:2, 2]
        if not (np.isfinite(ad).all() and np.isfinite(bd).all()):
            raise FitError(f"the two-node model {self} has no finite discretisation")
        return ad, bd

    def time_constants_s(self) -> tuple[float, float]:
        """Slow (cooling) and fast time constants [s]."""
        lam = np.sort(np.abs(np.linalg.eigvals(self.continuous()[0])))
        return float(1.0 / lam[0]), float(1.0 / lam[1])

    def simulate(self, power_W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Winding and fibre rises [K] from rest for a power sequence above rest [W]."""
        return self.simulate_many([power_W])[0]

    def simulate_many(self, powers: Sequence[np.ndarray], fibre: bool = True
                      ) -> list[tuple[np.ndarray, np.ndarray | None]]:
        """:meth:`simulate` for several records, discretised once (``fibre=False``: fibre ``None``)."""
        from scipy import signal

        a, b = self.discrete()
        num, den = signal.ss2tf(a, b[:, None], np.eye(2), np.zeros((2, 1)))
        nw, nf = num[0][1:], num[1][1:]  # P_k acts on x_k: one sample earlier than ss2tf's convention
        out = []
        for p in powers:
            p = np.asarray(p, dtype=float)
            out.append((signal.lfilter(nw, den, p), signal.lfilter(nf, den, p) if fibre else None))
        return out
