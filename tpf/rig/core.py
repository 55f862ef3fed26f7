"""The virtual rig's hot path, compiled (the one implementation): drive, a Heun step of :mod:`tpf.rig.physics`, bridges,
AD board, encoder (held to the physics module by tests). A rig lives in one float array laid out by :func:`pack`."""

from __future__ import annotations

import math

import numpy as np

from .._jit import njit_cached
from .physics import NU0, RA_CONST, KELVIN, convection_law, node_rates, power_law

__all__ = ["pack", "h_conv", "conductances", "drive", "count_clip", "advance", "read", "step", "step_checked",
           "TW_A", "TF_A", "TW_B", "TF_B", "ANGLE", "V_A", "V_B", "TH", "PHI", "FIBRE_A", "FIBRE_B", "ENCODER_ZERO",
           "CLIPS", "CLIP_MAX", "NOISE", "NOISE_CHUNK", "SNAPSHOT"]

# ---- layout of a rig's array: the state, the constants (one block per fibre, then shared), the noise chunk
# state: T_w,A, T_f,A, T_w,B, T_f,B [degC], angle from rest [rad], drives v_A, v_B [V] (the snapshot), then the
# absolute angle theta, the angle at rest and the creep arm's dashpot phi [rad] (absolute; theta without creep)
(TW_A, TF_A, TW_B, TF_B, ANGLE, V_A, V_B, TH, TH_REST, PHI) = range(10)
SNAPSHOT = 7
_C = 10
(R0, R20A, GWF, AW, AF, GLEAD, GEND, ESW, ESF, ICW, ICF, RA, KD, RE, R20, ALPHA, K0, BETA, CT) = range(19)
_NF = 19
FIBRE_A = _C
FIBRE_B = _C + _NF
_S = _C + 2 * _NF
(R2, T0, IBSUM, DA_LSB, V_MAX, I_MAX, G_REF, GAIN, AD_LSB, LIM, TOP, OFFSET, SIGMA, RES, ZERO,
 TA, DT) = range(_S, _S + 17)
# the structure's terms (tpf.params.RigStructure): torque growth, convection law (0 mixed, 1 power) with its
# coefficient, 1/reference rise and exponent, the creep arm's stiffness and 1/relaxation time
(GAMMA, LAW, HREF, IDTREF, NEXP, KC, ITC) = range(_S + 17, _S + 24)
ENCODER_ZERO = ZERO
# the amplifier's record since reset: commands it clipped, the largest clip [V] (see count_clip)
(CLIPS, CLIP_MAX) = range(_S + 24, _S + 26)
NOISE = _S + 26
NOISE_CHUNK = 4096
_N = NOISE + NOISE_CHUNK
K_C = KELVIN
_DEG = 180.0 / math.pi


_node_rates = njit_cached(node_rates)
_convection = njit_cached(convection_law)
_power = njit_cached(power_law)


def pack(a, b, r2: float, t0: float, air_speed: float, instruments, bridge, ambient_C: float,
         dt_s: float, structure=None) -> np.ndarray:
    """A rig's array with its constants (state and noise are set by the rig's ``reset``)."""
    c = np.zeros(_N)
    for off, f in ((FIBRE_A, a), (FIBRE_B, b)):  # in the order R0 ... CT; RE is the Reynolds number at 0 degC
        r20a = f.r20 * f.alpha
        c[off:off + _NF] = (f.r20 - 20.0 * r20a, r20a, f.gwf, f.aw, f.af, f.g_lead, f.g_end, f.eps_sigma_w,
                            f.eps_sigma_f, 1.0 / f.cw, 1.0 / f.cf, RA_CONST * f.d_out**3, 0.0241 / f.d_out,
                            air_speed * f.d_out / NU0, f.r20, f.alpha, f.k0, f.beta_k, f.c)
    ins = instruments
    c[R2:DT + 1] = (r2, t0, 1.0 / (a.b + b.b), ins.dac_lsb_V, ins.amplifier_max_V, ins.amplifier_max_A,
                    1.0 / (2.0 * bridge.R1_ohm), bridge.gain, ins.adc_lsb_V, ins.adc_range_V,
                    ins.adc_range_V - ins.adc_lsb_V, ins.bridge_offset_V, ins.bridge_noise_V,
                    ins.encoder_resolution_deg, 0.0, ambient_C, dt_s)  # ZERO is set by the rig's reset
    if structure is not None:
        c[GAMMA] = structure.torque_growth_per_K
        if structure.convection == "power":
            c[LAW] = 1.0
            c[HREF] = structure.power_h_ref_W_per_m2K
            c[IDTREF] = 1.0 / structure.power_dT_ref_K
            c[NEXP] = structure.power_exponent
        c[KC] = structure.creep_fraction * (a.k0 + b.k0)
        c[ITC] = 1.0 / structure.creep_time_s
    return c


@njit_cached
def h_conv(c, f, tw, ta):
    """Convection coefficient [W/(m^2 K)] of fibre ``f``: :func:`tpf.rig.physics.convection_law` or ``power_law``."""
    d = tw - ta if tw > ta else ta - tw
    if c[LAW] != 0.0:
        return _power(d, c[HREF], c[IDTREF], c[NEXP])
    return _convection(d, 0.5 * (tw + ta) + K_C, c[f + RA], c[f + KD], c[f + RE], 1.0 if c[f + RE] > 0.0 else 0.0)


@njit_cached
def conductances(c, f, hc):
    """Loss conductances [W/K] of fibre ``f``'s winding and fibre for a convection coefficient."""
    return hc * c[f + AW] + c[f + GLEAD], hc * c[f + AF] + c[f + GEND]


@njit_cached
def _rates(c, f, tw, tf, v, gw, gf, ta, tak4):
    return _node_rates(tw, tf, v * v, gw, gf, ta, tak4, c[f + R0], c[f + R20A], c[R2], c[f + GWF],
                       c[f + ESW], c[f + ESF], c[f + ICW], c[f + ICF])


@njit_cached
def drive(c, f, v_cmd, tw):
    """DA quantisation and power-amplifier limits for fibre ``f``: the applied voltage [V]."""
    if not v_cmd > 0.0:  # also catches nan: the amplifier is unipolar
        return 0.0
    lsb = c[DA_LSB]
    if v_cmd > c[V_MAX] + lsb:  # beyond the supply (rounding would overflow for a huge command)
        v = c[V_MAX]
    else:
        v = ((v_cmd / lsb + 0.5) // 1.0) * lsb
        if v > c[V_MAX]:
            v = c[V_MAX]
    g = 1.0 / (c[f + R20] * (1.0 + c[f + ALPHA] * (tw - 20.0)) + c[R2]) + c[G_REF]
    if v * g > c[I_MAX]:  # current limit of the amplifier
        v = c[I_MAX] / g
    return v


@njit_cached
def count_clip(c, v_cmd, v):
    """Count ``v_cmd`` as clipped if the applied ``v`` differs by more than one DA step."""
    d = v_cmd - v
    if d < 0.0:
        d = -d
    if d > c[DA_LSB]:
        c[CLIPS] += 1.0
        if d > c[CLIP_MAX]:
            c[CLIP_MAX] = d


@njit_cached
def _heun_fibre(c, f, tw, tf, v, ta, tak4, h):
    """One Heun step of fibre ``f``'s two nodes: the new ``(T_w, T_f)`` and the predictor's ``T_f``."""
    gw, gf = conductances(c, f, h_conv(c, f, tw, ta))
    k1w, k1f = _rates(c, f, tw, tf, v, gw, gf, ta, tak4)
    pw = tw + h * k1w
    pf = tf + h * k1f
    k2w, k2f = _rates(c, f, pw, pf, v, gw, gf, ta, tak4)
    hh = 0.5 * h
    return tw + hh * (k1w + k2w), tf + hh * (k1f + k2f), pf


@njit_cached
def advance(c, va, vb, ta, h):
    """One Heun step of both fibres and the joint over ``h`` s, in place (:func:`tpf.rig.physics.heun_step`)."""
    tw_a, tf_a, tw_b, tf_b, th = c[TW_A], c[TF_A], c[TW_B], c[TF_B], c[TH]
    t0 = c[T0]
    tak = ta + K_C
    tak *= tak
    tak4 = tak * tak
    hh = 0.5 * h
    c[TW_A], c[TF_A], pf_a = _heun_fibre(c, FIBRE_A, tw_a, tf_a, va, ta, tak4, h)
    # An undriven fibre at ambient exchanges no heat: its rates are exactly zero.
    if vb == 0.0 and tw_b == ta and tf_b == ta:
        pf_b = tf_b
    else:
        c[TW_B], c[TF_B], pf_b = _heun_fibre(c, FIBRE_B, tw_b, tf_b, vb, ta, tak4, h)
    # the joint, at both stages: stiffness k = k0 (1 - beta (T_f - T_0)), floored at 0.2 k0
    ka0, kb0 = c[FIBRE_A + K0], c[FIBRE_B + K0]
    bka, bkb = c[FIBRE_A + BETA], c[FIBRE_B + BETA]
    ca, cb = c[FIBRE_A + CT], c[FIBRE_B + CT]
    inv_bsum = c[IBSUM]
    gam, kc = c[GAMMA], c[KC]
    if gam != 0.0:  # torque growing with temperature (tpf.rig.physics.joint_rate)
        ca_a, cb_b = ca * (1.0 + gam * (tf_a - t0)), cb * (1.0 + gam * (tf_b - t0))
        pca, pcb = ca * (1.0 + gam * (pf_a - t0)), cb * (1.0 + gam * (pf_b - t0))
    else:
        ca_a, cb_b, pca, pcb = ca, cb, ca, cb
    sa = 1.0 - bka * (tf_a - t0)
    sb = 1.0 - bkb * (tf_b - t0)
    kk = ka0 * (sa if sa > 0.2 else 0.2) + kb0 * (sb if sb > 0.2 else 0.2)
    k1 = (ca_a * (tf_a - t0) - cb_b * (tf_b - t0) - kk * th) * inv_bsum
    if kc != 0.0:  # the creep arm, -k_c (theta - phi), and its dashpot dphi/dt = (theta - phi) / tau_c
        phi = c[PHI]
        k1 -= kc * (th - phi) * inv_bsum
        m1 = (th - phi) * c[ITC]
    pth = th + h * k1
    sa = 1.0 - bka * (pf_a - t0)
    sb = 1.0 - bkb * (pf_b - t0)
    kk = ka0 * (sa if sa > 0.2 else 0.2) + kb0 * (sb if sb > 0.2 else 0.2)
    k2 = (pca * (pf_a - t0) - pcb * (pf_b - t0) - kk * pth) * inv_bsum
    if kc != 0.0:
        pphi = phi + h * m1
        k2 -= kc * (pth - pphi) * inv_bsum
        c[PHI] = phi + hh * (m1 + (pth - pphi) * c[ITC])
    th = c[TH] = th + hh * (k1 + k2)
    c[ANGLE] = th - c[TH_REST]


@njit_cached
def _bridge(c, f, v_e, tw, normal):
    """One bridge: ``V_out = (R4/R3) V_e (R2/(R + R2) - 1/2)`` + offset + noise, clipped and quantised by the AD board."""
    v = c[SIGMA] * normal
    if v_e > 0.0:
        r2 = c[R2]
        v += c[GAIN] * v_e * (r2 / (c[f + R20] * (1.0 + c[f + ALPHA] * (tw - 20.0)) + r2) - 0.5) + c[OFFSET]
    top, lim = c[TOP], c[LIM]
    v = top if v > top else (-lim if v < -lim else v)
    lsb = c[AD_LSB]
    return ((v / lsb + 0.5) // 1.0) * lsb


@njit_cached
def read(c, i, v_a, v_b):
    """``(v_out, v_out_opposing, angle_deg)``: bridges with normals ``c[NOISE + i]``, ``c[NOISE + i + 1]``; the encoder."""
    va = _bridge(c, FIBRE_A, v_a, c[TW_A], c[NOISE + i])
    vb = _bridge(c, FIBRE_B, v_b, c[TW_B], c[NOISE + i + 1])
    theta_deg = c[TH] * _DEG
    res = c[RES]
    angle = (((theta_deg / res + 0.5) // 1.0) * res if res > 0 else theta_deg) - c[ZERO]
    return va, vb, angle


@njit_cached
def step(c, i, v_in, v_in_opposing):
    """One sample at the constant ambient ``c[TA]``: drives (applied ones stored, clips counted), a Heun step, readings."""
    va = c[V_A] = drive(c, FIBRE_A, v_in, c[TW_A])
    vb = c[V_B] = drive(c, FIBRE_B, v_in_opposing, c[TW_B])
    count_clip(c, v_in, va)
    count_clip(c, v_in_opposing, vb)
    advance(c, va, vb, c[TA], c[DT])
    return read(c, i, va, vb)


@njit_cached
def step_checked(c, i, v_in, v_in_opposing):
    """:func:`step`, also returning the hotter fibre: ``(v_out, v_out_opposing, angle_deg, hottest_fibre_C)``."""
    r_a, r_b, angle = step(c, i, v_in, v_in_opposing)
    return r_a, r_b, angle, c[TF_A] if c[TF_A] > c[TF_B] else c[TF_B]
