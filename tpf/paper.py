"""The numbers Hayashi et al. (IEEE RA-L 2019) publish, each stated once (the rest of :mod:`tpf` imports them)."""

from __future__ import annotations

__all__ = ["TABLE_I_VOLTAGES_V", "TRIALS_PER_VOLTAGE", "STEP_ON_S", "STEP_OFF_S", "TABLE_III_RMS_DEG",
           "TABLE_III_FREQUENCIES_HZ", "KP", "KI", "TAU_S", "DT_S", "V_MIN_V", "V_MAX_V", "AMBIENT_C",
           "TRAJECTORY_START_S", "TRAJECTORY_AMPLITUDE_DEG", "TRAJECTORY_FREQUENCIES_HZ"]

#: Table I: the reference voltages of the identification step experiments [V] (section III).
TABLE_I_VOLTAGES_V: tuple[float, ...] = (4.0, 3.6, 3.0, 2.4, 1.8)
#: Trials per reference voltage (section III: "three trials are performed for each voltage").
TRIALS_PER_VOLTAGE = 3
#: The step input of eq. (15): V_ref for STEP_ON_S < t < STEP_OFF_S [s], V_min otherwise.
STEP_ON_S = 5.0
STEP_OFF_S = 40.0

#: Table III: RMS tracking error [deg] of the two controllers at the two trajectory frequencies (section IV).
TABLE_III_RMS_DEG: dict[str, dict[str, float]] = {
    "0.03": {"feedback": 1.955, "proposed": 1.286},
    "0.06": {"feedback": 2.787, "proposed": 1.262},
}
#: The frequencies of Table III [Hz], as the keys above.
TABLE_III_FREQUENCIES_HZ: tuple[str, ...] = tuple(TABLE_III_RMS_DEG)

#: PI gains of eq. (9) (section IV): K_p [V^2/K] and K_i [V^2/(K s)].
KP = 1.4
KI = 0.14
#: Time constant of the low-pass filter of eq. (3) [s] (section III).
TAU_S = 0.7
#: Sampling period of the control input [s] (section III: 10 ms).
DT_S = 0.01
#: Saturation limits of eq. (13) [V]: the rest drive (the step input of eq. 15) and V_max (section IV).
V_MIN_V = 0.1
V_MAX_V = 4.0
#: Temperature of the thermostatic chamber [degC] (section III).
AMBIENT_C = 25.0
#: The desired trajectory of section IV: rest until 5 s, then 8 - 8 cos(2 pi f (t - 5)) [deg].
TRAJECTORY_START_S = 5.0
TRAJECTORY_AMPLITUDE_DEG = 8.0
#: The trajectory frequencies of section IV [Hz], as numbers.
TRAJECTORY_FREQUENCIES_HZ: tuple[float, ...] = tuple(float(f) for f in TABLE_III_FREQUENCIES_HZ)
