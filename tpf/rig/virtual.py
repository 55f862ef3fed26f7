"""The virtual rig: the paper's set-up (section III) simulated from :mod:`tpf.rig.physics` (run by :mod:`tpf.rig.core`)
behind the :class:`~tpf.rig.Rig` protocol: amplifier 0..35 V, 3 A (clipped, counted), noisy quantised bridges, encoder,
optional camera, noise from ``np.random.default_rng(seed)``; it warns over ``safe_ceiling_C``, stops at ``damage_C``."""

from __future__ import annotations

import math
import numbers
import sys
import warnings
from collections.abc import Callable

import numpy as np

from ..errors import FibreDamageError, OverheatWarning, ParameterError
from ..params import RigParams, expect
from . import core as rigcore
from .interface import Protection, Reading, TrueState, command_error
from .physics import KELVIN, FibreConstants, convection_h

__all__ = ["VirtualRig"]  # Reading, TrueState and Rig: tpf.rig.interface

_DEG = 180.0 / math.pi
_new_reading = tuple.__new__  # builds a Reading without NamedTuple's slower __new__


class VirtualRig:
    """Simulation of the paper's rig (section III) behind the :class:`~tpf.rig.Rig` protocol. ``ambient`` [degC] a
    constant or a function of time; ``camera`` for identification only; ``substeps`` per sample. A controller may use
    ``sample_period_s`` and ``bridge``, never ``params`` or ``state``."""

    def __init__(self, params: RigParams | None = None, seed: int = 0,
                 ambient: float | Callable[[float], float] | None = None,
                 camera: bool = True, substeps: int = 1) -> None:
        self.params = expect(params, RigParams, "VirtualRig: params") if params is not None else RigParams()
        if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
            raise ParameterError(f"substeps must be an integer >= 1, got {substeps!r}")
        self.seed, self.camera, self.substeps = seed, camera, int(substeps)
        self.sample_period_s, self.bridge = self.params.sample_period_s, self.params.bridge
        ambient = self.params.ambient_C if ambient is None else ambient
        self._ambient_fn: Callable[[float], float] | None = ambient if callable(ambient) else None
        self._ambient_const = float(ambient) if not callable(ambient) else float(ambient(0.0))
        self._a, self._b = FibreConstants(self.params.active), FibreConstants(self.params.opposing)
        self._enc_res, self._r2 = self.params.instruments.encoder_resolution_deg, self.bridge.R2_ohm
        self._t0 = self.params.ambient_C  # temperature at which the fibres are torque-free
        # the compiled core's array: state, constants (the encoder zero among them, set by reset), noise chunk
        self._c = rigcore.pack(self._a, self._b, self._r2, self._t0, self.params.chamber_air_speed_m_per_s,
                               self.params.instruments, self.bridge, self._ambient_const, self.sample_period_s,
                               self.params.structure)
        self._state = self._c[:rigcore.SNAPSHOT]  # a view: the snapshot's values
        self._clock = [0]            # samples since reset
        self._amb = [self._ambient_const]  # ambient at the latest reading [degC]
        self._noise: list = [None, 0]  # generator, index in the chunk of the next normal
        self._guard: list = [None, False]  # time the safe ceiling was first crossed [s], damaged
        self.step = self._make_step()
        self.snapshot = self._state.tolist
        self.reset()

    def core_array(self) -> np.ndarray:
        """A copy of the compiled core's array (:func:`tpf.rig.core.pack`: state, constants, noise chunk)."""
        return self._c.copy()

    def ambient_at(self, t: float) -> float:
        """Chamber temperature at time ``t`` [degC]."""
        return self._ambient_fn(t) if self._ambient_fn is not None else self._ambient_const

    def _normals(self, count: int) -> int:
        """Index in the noise chunk of the next ``count`` normals (two per reading, a third for the camera)."""
        ns = self._noise
        i = ns[1]
        if i > rigcore.NOISE_CHUNK - count:
            self._c[rigcore.NOISE:] = ns[0].standard_normal(rigcore.NOISE_CHUNK)
            i = 0
        ns[1] = i + count
        return i

    def _camera(self, ta: float) -> float:
        """The thermographic camera's reading of the active fibre [degC]: gain, offset, noise, resolution."""
        ins, i, c = self.params.instruments, self._normals(1), self._c
        tw_a, tf_a, normal = float(c[rigcore.TW_A]), float(c[rigcore.TF_A]), float(c[rigcore.NOISE + i])
        surface = ins.camera_wire_weight * tw_a + (1.0 - ins.camera_wire_weight) * tf_a
        cam = ta + ins.camera_gain * (surface - ta) + ins.camera_offset_K + ins.camera_noise_K * normal
        res = ins.camera_resolution_K
        return round(cam / res) * res if res > 0 else cam

    def _read(self, v_a: float, v_b: float, ta: float) -> Reading:
        """Every instrument sampled at the current state (:func:`tpf.rig.core.read`, then the camera)."""
        va, vb, angle = rigcore.read(self._c, self._normals(2), v_a, v_b)
        return Reading(va, vb, angle, self._camera(ta) if self.camera else math.nan)

    def _advance(self, x: list, va: float, vb: float, ta: float, h: float) -> None:
        """One Heun step of ``x = [T_w,A, T_f,A, T_w,B, T_f,B, theta]`` in place, on a copy of the rig's array."""
        c = self._c.copy()
        idx = [rigcore.TW_A, rigcore.TF_A, rigcore.TW_B, rigcore.TF_B, rigcore.TH]
        c[idx] = x[:5]
        rigcore.advance(c, float(va), float(vb), float(ta), float(h))
        x[:5] = c[idx].tolist()

    def _steady(self, f: FibreConstants, v: float, ta: float) -> tuple[float, float]:
        """Steady temperatures of one fibre under a constant drive (fixed point)."""
        tw = tf = ta
        tak3 = (ta + KELVIN) ** 3
        for _ in range(50):
            h = convection_h(tw, ta, f.d_out, self.params.chamber_air_speed_m_per_s, self.params.structure)
            R = f.resistance(tw)
            s, gf = R + self._r2, h * f.af + f.g_end + 4.0 * f.eps_sigma_f * tak3
            gw = h * f.aw + f.g_lead + 4.0 * f.eps_sigma_w * tak3
            # series: fibre loss behind the wire-fibre contact, in parallel with the wire's own loss
            rise = v * v * R / (s * s) / (gw + 1.0 / (1.0 / f.gwf + 1.0 / gf))
            tw, tw_old, tf = ta + rise, tw, ta + rise * f.gwf / (f.gwf + gf)
            if abs(tw - tw_old) < 1e-12:
                break
        return tw, tf

    def reset(self) -> Reading:
        """Return to rest (settled at the rest voltage, at ambient) and re-seed the noise."""
        rng = np.random.default_rng(self.seed)
        c = self._c
        c[rigcore.NOISE:] = rng.standard_normal(rigcore.NOISE_CHUNK)
        self._noise[:] = [rng, 0]
        self._clock[0] = 0
        self._guard[:] = [None, False]
        c[rigcore.CLIPS] = c[rigcore.CLIP_MAX] = 0.0
        ta = self._amb[0] = self.ambient_at(0.0)
        v_a = rigcore.drive(c, rigcore.FIBRE_A, float(self.params.rest_voltage_V), ta)
        a, b = self._a, self._b
        tw_a, tf_a = self._steady(a, v_a, ta)
        tw_b = tf_b = ta
        # torque balance at rest (tiny, from the rest drive's heating)
        t0 = self._t0
        g = self.params.structure.torque_growth_per_K  # (the creep arm is relaxed at rest: no torque)
        th = ((a.c * (tf_a - t0) * (1.0 + g * (tf_a - t0)) if g else a.c * (tf_a - t0)) - b.c * (tf_b - t0)) / (
            a.stiffness(tf_a, t0) + b.stiffness(tf_b, t0))
        res, theta_deg = self._enc_res, th * _DEG
        c[rigcore.ENCODER_ZERO] = ((theta_deg / res + 0.5) // 1.0) * res if res > 0 else theta_deg
        self._theta_zero_deg, th_rest = theta_deg, theta_deg / _DEG
        c[:rigcore.SNAPSHOT + 3] = [tw_a, tf_a, tw_b, tf_b, th - th_rest, v_a, 0.0, th, th_rest, th]
        return self._read(v_a, 0.0, ta)

    def step(self, v_in: float, v_in_opposing: float = 0.0) -> Reading:
        """Apply the drives [V] for one sample; return the reading at its end (NaN refused, out of range clipped)."""
        return self._make_step()(v_in, v_in_opposing)

    @property
    def protection(self) -> Protection:
        """What the rig's protection saw since the last reset: clipped commands, the ceiling, damage."""
        c = self._c
        return Protection(int(c[rigcore.CLIPS]), float(c[rigcore.CLIP_MAX]), self._guard[0], self._guard[1])

    def _hot(self, k: int) -> None:
        """A fibre is at or above the safe ceiling after sample ``k``: warn once, stop at damage."""
        p, c, guard = self.params, self._c, self._guard
        tf_a, tf_b = float(c[rigcore.TF_A]), float(c[rigcore.TF_B])
        which, hot = ("active", tf_a) if tf_a >= tf_b else ("opposing", tf_b)
        t = k * self.sample_period_s
        if hot >= p.damage_C:
            guard[1] = True
            raise FibreDamageError(
                f"the {which} fibre reached {hot:.0f} degC at t = {t:.2f} s, its damage temperature "
                f"(RigParams.damage_C = {p.damage_C:g} degC): the rig stopped; {self._clip_note()}"
                f"reset() the rig for a fresh fibre")
        if guard[0] is None:
            guard[0] = t
            warnings.warn(OverheatWarning(
                f"the {which} fibre crossed the safe ceiling of {p.safe_ceiling_C:g} degC at t = {t:.2f} s "
                f"({hot:.0f} degC); it is damaged at {p.damage_C:g} degC"), stacklevel=3)

    def _clip_note(self) -> str:
        n = int(self._c[rigcore.CLIPS])
        return f"the amplifier clipped {n} command{'s' * (n != 1)} so far; " if n else ""

    def _volts(self, value, name: str) -> float:
        """A command ``float()`` refused: a huge integer is the largest float (clipped), anything else refused."""
        if isinstance(value, numbers.Integral):
            return sys.float_info.max if value > 0 else -sys.float_info.max
        try:
            return float(value)
        except (TypeError, ValueError, OverflowError):
            raise command_error("VirtualRig.step", name, value, self._clock[0], self.sample_period_s) from None

    def _refuse(self, v_in, v_in_opposing) -> ParameterError:
        """The error for a command that is not a finite number of volts (NaN or infinite)."""
        bad = ("v_in", v_in) if not math.isfinite(float(v_in)) else ("v_in_opposing", v_in_opposing)
        return command_error("VirtualRig.step", *bad, self._clock[0], self.sample_period_s)

    def _make_step(self) -> Callable[..., Reading]:
        """Build ``step(v_in, v_in_opposing=0.0)`` for this rig (see :meth:`step`)."""
        c, clock, ns, guard = self._c, self._clock, self._noise, self._guard
        ceiling = self.params.safe_ceiling_C
        hot_check, refuse, volts = self._hot, self._refuse, self._volts
        count_clip, tf_a, tf_b = rigcore.count_clip, rigcore.TF_A, rigcore.TF_B
        dt, n = self.sample_period_s, self.substeps
        h, fast = dt / n, self._ambient_fn is None and n == 1 and not self.camera
        ta, last = self._ambient_const, rigcore.NOISE_CHUNK - 2
        core_step, drive, advance = rigcore.step_checked, rigcore.drive, rigcore.advance
        fibre_a, fibre_b, noise = rigcore.FIBRE_A, rigcore.FIBRE_B, rigcore.NOISE
        tw_a, tw_b, v_a, v_b = rigcore.TW_A, rigcore.TW_B, rigcore.V_A, rigcore.V_B
        ambient_at, read, amb = self.ambient_at, self._read, self._amb
        new, nan = _new_reading, math.nan

        def step(v_in: float, v_in_opposing: float = 0.0) -> Reading:
            try:
                a, b = float(v_in), float(v_in_opposing)
            except (TypeError, ValueError, OverflowError):
                a, b = volts(v_in, "v_in"), volts(v_in_opposing, "v_in_opposing")
            if a - a or b - b:  # nan or infinite (x - x is 0.0 for every finite x)
                raise refuse(v_in, v_in_opposing)
            if guard[1]:
                raise FibreDamageError("the fibre reached its damage temperature: reset() the rig for a fresh fibre")
            k = clock[0] = clock[0] + 1
            if fast:  # constant ambient, one sub-step, no camera: all of it compiled
                i = ns[1]
                if i > last:
                    c[noise:] = ns[0].standard_normal(rigcore.NOISE_CHUNK)
                    i = 0
                ns[1] = i + 2
                va, vb, angle, hot = core_step(c, i, a, b)
                if hot >= ceiling:
                    hot_check(k)
                # (the one nan object: readings compare equal as tuples, as with the camera fitted)
                return new(Reading, (va, vb, angle, nan))
            va = c[v_a] = drive(c, fibre_a, a, c[tw_a])
            vb = c[v_b] = drive(c, fibre_b, b, c[tw_b])
            count_clip(c, a, va)
            count_clip(c, b, vb)
            t = (k - 1) * dt
            for j in range(n):
                advance(c, va, vb, float(ambient_at(t + j * h)), h)
            if c[tf_a] >= ceiling or c[tf_b] >= ceiling:
                hot_check(k)
            t_now = amb[0] = ambient_at(k * dt) if self._ambient_fn is not None else ta
            return read(va, vb, t_now)

        return step

    def snapshot(self) -> list[float]:
        """The true state as a plain list (wire, fibre, opposing wire and fibre [degC], angle [rad], drives [V]), cheap (each rig binds its state's ``tolist``)."""
        return self._state.tolist()

    @property
    def _x(self) -> list[float]:
        """``[T_w,A, T_f,A, T_w,B, T_f,B, theta]``: the integrator's state (theta absolute)."""
        c = self._c
        return [float(c[i]) for i in (rigcore.TW_A, rigcore.TF_A, rigcore.TW_B, rigcore.TF_B, rigcore.TH)]

    @property
    def time_s(self) -> float:
        """Time of the latest reading [s]."""
        return self._clock[0] * self.sample_period_s

    @property
    def state(self) -> TrueState:
        """The true state at the latest reading (evaluation only)."""
        tw_a, tf_a, tw_b, tf_b, th = self._x
        return TrueState(
            wire_C=tw_a, fibre_C=tf_a, wire_opposing_C=tw_b, fibre_opposing_C=tf_b,
            angle_deg=th * _DEG - self._theta_zero_deg, R_ohm=self._a.resistance(tw_a),
            R_opposing_ohm=self._b.resistance(tw_b), v_applied_V=float(self._c[rigcore.V_A]),
            v_applied_opposing_V=float(self._c[rigcore.V_B]), ambient_C=self._amb[0])
