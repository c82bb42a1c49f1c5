"""Flat array layouts shared by the compiled model and its Python wrappers.

The compiled right-hand side reads parameters, inputs and outputs from flat float64
arrays at the fixed offsets below (numba folds module-level integers into constants).
:func:`pack_params` fills the parameter array from a :class:`~twin.params.Params`, so no
value is retyped here.
"""

from __future__ import annotations

import numpy as np

from twin.errors import InputError
from twin.params import Params

# ---- parameter array P ------------------------------------------------------------
P_CS_TO_BS = 0      # C_s -> B_s, sledge axes
P_CS0 = 3           # O -> C_s at rest
P_BS_TO_CBC = 6     # B_s -> C_bc, frame axes
P_BS_TO_P0 = 9      # B_s -> P_0
P_BS_TO_PIMU = 12   # B_s -> cabin IMU
P_CS_TO_SU = 15     # C_s -> S_u (sledge IMU), sledge axes
P_ACT = 18          # per actuator i: P_ACT + i * P_ACT_SIZE
P_ACT_SIZE = 15
A_BE = 0            # B_s -> B_e, frame axes
A_SE = 3            # B_e -> S_e at stroke 0, actuator axes
A_CEL = 6           # B_e -> C_el at stroke 0, actuator axes
A_CEU = 9           # B_e -> C_eu, actuator axes
A_RAIL = 12         # S_e's fixed rail point, O
P_MASS = 48         # sledge, frame+cabin, passive part, active part
P_INERTIA = 52      # 4 x 3 principal moments, same order
P_C = 64            # bearing stiffness (3)
P_D = 67            # bearing damping (3)
P_G = 70            # gravity
P_FORCE_SIGN = 71
P_MOUNT_CABIN = 72  # 9: cabin IMU axes -> frame axes
P_MOUNT_SLEDGE = 81  # 9: sledge IMU axes -> sledge axes
P_ROLLERS = 90      # 6 rollers x (point 3, normal 3)
N_ROLLERS = 6
P_GUIDE_K = 126
P_GUIDE_D = 127
P_PROP_K = 128
P_PROP_D = 129
P_MASS_TOTAL = 130
# effects the tower emulator's plant switches on (twin.tower.plant); the twin leaves them
# at 0, where the model is the paper's (bit for bit)
P_C3 = 131          # 3: cubic stiffness coefficient of the bearing, kappa_i (1/rad^2)
P_FRICTION_T = 134  # 3: Coulomb friction torque of the bearing, T_c,i (N m)
P_FRICTION_W = 137  # 3: its smoothing rate w_i (rad/s), used only where T_c,i != 0
N_P = 140

# ---- input vector U (one sample) --------------------------------------------------
U_F = 0             # f1, f2 (N)
U_TRAVEL_ACC = 2    # travel acceleration of frame O, s'' (m/s^2)
U_SQ = 3            # prescribed sledge coordinates x, y, z (m), alpha, beta, gamma (rad)
U_SQD = 9           # their rates
U_SQDD = 15         # their second derivatives
U_RAIL = 21         # rail offset at each guide roller, along its normal (m)
U_RAILD = 27        # its rate (m/s)
N_U = 33

# ---- output vector Y (one sample) -------------------------------------------------
Y_A_P0 = 0          # kinematic acceleration of P_0 w.r.t. the shaft, O axes (m/s^2)
Y_A_SU = 3          # same for S_u
Y_CABIN_F = 6       # cabin IMU specific force, sensor axes (m/s^2)
Y_CABIN_W = 9       # cabin IMU angular rate, sensor axes (rad/s)
Y_SLEDGE_F = 12
Y_SLEDGE_W = 15
Y_STROKE = 18       # l1, l2 (m)
Y_STROKE_RATE = 20  # l1', l2' (m/s)
Y_ACT_BETA = 22     # beta_1, beta_2 (rad)
Y_ACT_GAMMA = 24    # gamma_1, gamma_2 (rad)
Y_E_KIN = 26        # kinetic energy (J), relative to O (free variant: exact)
Y_E_POT = 27        # potential energy (J): gravity in O and all springs
N_Y = 28

Y_NAMES = (
    ["a_P0_x", "a_P0_y", "a_P0_z", "a_Su_x", "a_Su_y", "a_Su_z"]
    + [f"cabin_{c}" for c in ("ax", "ay", "az", "gx", "gy", "gz")]
    + [f"sledge_{c}" for c in ("ax", "ay", "az", "gx", "gy", "gz")]
    + ["l1", "l2", "l1_rate", "l2_rate", "beta1", "beta2", "gamma1", "gamma2",
       "e_kin", "e_pot"]
)
assert len(Y_NAMES) == N_Y

BODY_SLEDGE, BODY_FRAME, BODY_PASSIVE, BODY_ACTIVE = range(4)
_BODY_KEYS = ("sledge", "frame_cabin", "actuator_passive", "actuator_active")


def rpy_matrix(rpy) -> np.ndarray:
    """Cardan x-y-z rotation R = Rx(a) Ry(b) Rz(c) (docs/model.md "Frames")."""
    a, b, c = rpy
    ca, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
    ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    rz = np.array([[cc, -sc, 0], [sc, cc, 0], [0, 0, 1]])
    return rx @ ry @ rz


def pack_params(params: Params) -> np.ndarray:
    """The flat parameter array of the compiled model."""
    v, pts = params.values, params.points
    P = np.full(N_P, np.nan)
    P[P_CS_TO_BS:P_CS_TO_BS + 3] = pts["Cs_to_Bs"]
    P[P_CS0:P_CS0 + 3] = pts["Cs_O"]
    P[P_BS_TO_CBC:P_BS_TO_CBC + 3] = pts["Bs_to_Cbc"]
    P[P_BS_TO_P0:P_BS_TO_P0 + 3] = pts["Bs_to_P0"]
    P[P_BS_TO_PIMU:P_BS_TO_PIMU + 3] = pts["Bs_to_Pimu"]
    P[P_CS_TO_SU:P_CS_TO_SU + 3] = pts["Cs_to_Su"]
    for i in (0, 1):
        base = P_ACT + i * P_ACT_SIZE
        n = i + 1
        P[base + A_BE:base + A_BE + 3] = pts[f"Bs_to_Be{n}"]
        P[base + A_SE:base + A_SE + 3] = pts[f"Be_to_Se{n}"]
        P[base + A_CEL:base + A_CEL + 3] = pts[f"Be_to_Cel{n}"]
        P[base + A_CEU:base + A_CEU + 3] = pts[f"Be_to_Ceu{n}"]
        P[base + A_RAIL:base + A_RAIL + 3] = pts[f"Se{n}_O"]
    masses = [v[f"bodies.{b}.mass_kg"] for b in _BODY_KEYS]
    P[P_MASS:P_MASS + 4] = masses
    for k, b in enumerate(_BODY_KEYS):
        P[P_INERTIA + 3 * k:P_INERTIA + 3 * k + 3] = v[f"bodies.{b}.inertia_kgm2"]
    P[P_C:P_C + 3] = v["bearing.c_Nm_per_rad"]
    P[P_D:P_D + 3] = v["bearing.d_Nms_per_rad"]
    P[P_G] = v["gravity.g_m_per_s2"]
    P[P_FORCE_SIGN] = v["actuator.force_sign"]
    P[P_MOUNT_CABIN:P_MOUNT_CABIN + 9] = rpy_matrix(v["imu.cabin.mount_rpy_rad"]).ravel()
    P[P_MOUNT_SLEDGE:P_MOUNT_SLEDGE + 9] = rpy_matrix(v["imu.sledge.mount_rpy_rad"]).ravel()
    rollers = ([(p, (1.0, 0.0, 0.0)) for p in v["guide.x_rollers_at_m"]]
               + [(p, (0.0, 1.0, 0.0)) for p in v["guide.y_rollers_at_m"]])
    if len(rollers) != N_ROLLERS:
        raise InputError(f"{params.source}: the model has {N_ROLLERS} guide rollers "
                         f"(4 in x, 2 in y), the set gives {len(rollers)}")
    for j, (p, n) in enumerate(rollers):
        P[P_ROLLERS + 6 * j:P_ROLLERS + 6 * j + 3] = p
        P[P_ROLLERS + 6 * j + 3:P_ROLLERS + 6 * j + 6] = n
    P[P_GUIDE_K] = v["guide.k_N_per_m"]
    P[P_GUIDE_D] = v["guide.d_Ns_per_m"]
    P[P_PROP_K] = v["propulsion.k_z_N_per_m"]
    P[P_PROP_D] = v["propulsion.d_z_Ns_per_m"]
    P[P_MASS_TOTAL] = masses[0] + masses[1] + 2 * (masses[2] + masses[3])
    P[P_C3:P_C3 + 3] = 0.0            # the paper's linear bearing, no friction
    P[P_FRICTION_T:P_FRICTION_T + 3] = 0.0
    P[P_FRICTION_W:P_FRICTION_W + 3] = 0.0
    assert np.isfinite(P).all(), "parameter layout has a gap"
    return P
