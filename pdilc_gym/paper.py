"""The paper's numbers, in one place (Ling, Feng, Ming and Xiao, 2018) and PAPER-NOTES' fixed values.

Every module that needs a constant of the paper (plants, PID gains, Table 1 learning gains,
Table 2 sigma_max values, the Q-filter of eq. 17, the claimed reductions) or one of the
dimensions that PAPER-NOTES fixes (D1 sample time, D3 contours) imports it from here. This module
is a leaf: it imports nothing of the package, and holds plain tuples and dicts (callers build
their own objects from them).

>>> PLANT_X[0], PLANT_X[1]
((-0.1402, 5.291), (1.0, 5.795, 5.564))
>>> round(DURATION_S / TS_S)
2800
"""

from __future__ import annotations

__all__ = [
    "PLANT_X", "PLANT_Y", "PID_GAINS", "TABLE1_GAINS", "TABLE2_SIGMA_MAX", "REDUCTION_PCT",
    "EQ17_Q_FILTER", "BANDWIDTH_HZ", "TS_S", "DURATION_S", "STROKE_MM", "ENCODER_RESOLUTION_UM",
    "SECTOR_RADIUS_MM", "SECTOR_THETA0_DEG", "SECTOR_THETA1_DEG", "PARABOLA_A_PER_MM",
    "PARABOLA_X0_MM", "PARABOLA_X1_MM",
]

# ---------------------------------------------------------------------------- the stage (eq. 16)
#: Plant of the x axis, eq. 16: (numerator, denominator) in descending powers of s, V -> mm.
PLANT_X = ((-0.1402, 5.291), (1.0, 5.795, 5.564))
#: Plant of the y axis, eq. 16: (numerator, denominator) in descending powers of s, V -> mm.
PLANT_Y = ((-0.0631, 2.132), (1.0, 2.76, 2.127))
#: PID feedback gains (kp, ki, kd) of both axes.
PID_GAINS = (3.0, 0.8, 0.05)
#: Bandwidths (x, y) [Hz] of the identified plants (eq. 16), as the paper reads them from its Bode plots (sec. 4.1,
#: Fig. 2). (The closed loops, reference to position with the paper's PID, reach 0.66 Hz (x) and 0.54 Hz (y).)
BANDWIDTH_HZ = (0.164, 0.162)
#: Encoder resolution of the stage [µm].
ENCODER_RESOLUTION_UM = 0.5
#: Stroke of each axis [mm].
STROKE_MM = 50.0

# ---------------------------------------------------------------------------- discretisation (D1, D3)
#: Sample time [s] (the paper's simulation step; D1).
TS_S = 0.005
#: Duration of each paper contour [s]; with TS_S, N = 2800 samples (D3).
DURATION_S = 14.0

# ---------------------------------------------------------------------------- the contours (D3)
#: Sector: apex at the origin, radius [mm], from theta0 to theta1 [deg].
SECTOR_RADIUS_MM = 20.0
SECTOR_THETA0_DEG = 45.0
SECTOR_THETA1_DEG = 135.0
#: Parabola y = a x^2 [1/mm], x from x0 to x1 [mm].
PARABOLA_A_PER_MM = 0.04
PARABOLA_X0_MM = -20.0
PARABOLA_X1_MM = 20.0

# ---------------------------------------------------------------------------- the learning (Table 1, eq. 17)
#: Table 1: learning gains per contour and law. For ``tdilc`` the PDILC row's P, I, D on both axes.
TABLE1_GAINS: dict[str, dict[str, dict[str, float]]] = {
    "sector": {
        "pdilc": dict(kp_x=0.2, ki_x=0.1, kd_x=0.0, kp_y=0.2, ki_y=0.1, kd_y=0.0),
        "tdilc": dict(kp_x=0.2, ki_x=0.1, kd_x=0.0, kp_y=0.2, ki_y=0.1, kd_y=0.0),
        "ccilc": dict(kp_x=0.2, ki_x=0.1, kd_x=0.0, kp_y=0.2, ki_y=0.1, kd_y=0.0, kp_c=1.0, kd_c=0.5),
    },
    "parabola": {
        "pdilc": dict(kp_x=0.3, ki_x=0.1, kd_x=0.0, kp_y=0.3, ki_y=0.1, kd_y=0.0),
        "tdilc": dict(kp_x=0.3, ki_x=0.1, kd_x=0.0, kp_y=0.3, ki_y=0.1, kd_y=0.0),
        "ccilc": dict(kp_x=0.3, ki_x=0.1, kd_x=0.0, kp_y=0.3, ki_y=0.1, kd_y=0.0, kp_c=1.0, kd_c=0.5),
    },
}
#: Eq. 17 as printed: (numerator, denominator) in descending powers of s (D7: Q(0) = 0 as printed).
EQ17_Q_FILTER = ((0.7294, -167.0, -5.213e4, 0.0), (1.0, 1262.0, 7.961e5, 2.543e8))

# ---------------------------------------------------------------------------- the results
#: Table 2: sigma_max(M) per contour and law.
TABLE2_SIGMA_MAX = {"sector": {"pdilc": 0.9913, "ccilc": 0.9663}, "parabola": {"pdilc": 0.9896, "ccilc": 0.9622}}
#: Claimed experimental reduction of the contour RMS with PID & PDILC [%].
REDUCTION_PCT = {"sector": 95.0, "parabola": 97.0}
