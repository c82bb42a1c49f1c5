"""The MULTI car as a MuJoCo model (MJCF), built from the parameter file alone.

This is the mechanism of the paper's section 3.1 (``docs/model.md``) written
in MuJoCo's own terms, sharing no equations with :mod:`twin.model.multibody`:

* frame O is MuJoCo's world; its travel acceleration enters as gravity
  ``-(g + s'') e_z``, set by the plant each sample;
* the sledge s sits at C_s: three slide joints (x, y, z in O) then three hinges
  (x, y, z), i.e. its pose is the translation of C_s and a Cardan x-y-z rotation
  ``R = Rx(a) Ry(b) Rz(c)`` (MuJoCo applies successive joints of one body
  intrinsically). ``sledge="held"`` gives it no joints: it is welded to O;
* the frame and cabin bc hangs at B_s on three hinges x, y, z (the Cardan coordinates
  alpha_b, beta_b, gamma_b of eq. 2) with the bearing's joint stiffness c and damping
  d (springref 0: undeflected at rest);
* actuator i: the passive part eu_i on bc at B_ei with hinges y, z (beta_i, gamma_i),
  the active part el_i sliding along eu_i's own x axis (the stroke l_i, E_s = E_b at
  l_i = 0), the force f_i a motor on that slide with gear ``-force_sign`` (f_i > 0 pushes
  eu_i and the frame to +x, so it acts on l_i as -f_i);
* the closing condition (eq. 1): an ``equality connect`` holding el_i's guide-roller
  point S_ei at its rail point in O, made stiff (see :data:`EQ_SOLREF`);
* free sledge: six guide rollers as spatial tendons from the roller point on the sledge
  to an anchor :data:`ROLLER_ANCHOR_M` away along the roller's normal, with the roller's
  stiffness and damping: the tendon length changes as ``-n . dp`` to within
  ``|dp_perp|^2 / (2 * anchor)``, ~1e-9 m for millimetre motions, so each is a spring
  along a fixed direction in O. The propulsion is the slide z joint's stiffness and
  damping; the plant feeds the weight forward;
* out-of-library effects (no candidate of :mod:`twin.gap.effects` has them; MuJoCo plant
  only): ``mount_compliance`` puts a slide joint along x between the frame and actuator
  i's passive part eu_i (the actuator's mount on the fork is elastic): stiffness
  k = m (2 pi f_hz)^2 and damping 2 zeta m (2 pi f_hz), m the passive part's mass (the
  mass that moves on the mount: the closing condition holds the active part's roller on
  its rail, so the stroke l_i takes up the mount's travel). The force that reaches the
  frame is the actuator's passed through that mount's mode. ``joint_play`` is the same
  slide with the damping only; the plant adds the spring in MuJoCo's passive callback:
  soft (``soft_ratio`` k) within +-``gap_m`` and k outside, i.e. play (backlash) in the
  mount, crossed by every stroke whose force exceeds the soft spring over the gap.
  With the PI drive (``plant.drive = "pi"``) the mount is unstable: the back-EMF of the
  stroke speed through the 300 Hz current loop acts on the stroke like a negative mass
  of about K_f lambda (pi / tau) / (R w_c) = 7 kg, more than the passive part's 4.7 kg
  (an ideal drive, the paper's assumption, is stable);
* IMU sites at P0 + [imu.cabin] offset (on bc) and S_u = C_s + [imu.sledge] offset (on
  the sledge), axes by the mount angles; accelerometer and gyro sensors on each.

The passive part's inertia from Table 1 breaks the triangle inequality by 0.001 kg m^2,
which MuJoCo refuses; its smallest moment is raised by that much (0.1 % of I_bc's
smallest lever-free share, invisible in the modes).
"""

from __future__ import annotations

import numpy as np

from twin import params as params_mod
from twin.model.layout import rpy_matrix

# the closing condition: time constant 2 internal steps (MuJoCo's floor for stability),
# critically damped; impedance 0.9999: the constrained acceleration follows the
# reference to 1e-4, so the chain is rigid to that order (tests/test_mujoco_plant.py)
EQ_DAMPRATIO = 1.0
EQ_SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)
ROLLER_ANCHOR_M = 1000.0
SUBSTEPS = 2  # internal RK4 steps per sample (1 kHz -> 0.5 ms: modes and responses within
             # 3e-5 of the twin's, checked in tests; 4 halve the speed for 1e-6)
SLEDGE_JOINTS = ("x_s", "y_s", "z_s", "alpha_s", "beta_s", "gamma_s")
BEARING_JOINTS = ("alpha_b", "beta_b", "gamma_b")
AXES = ((1, 0, 0), (0, 1, 0), (0, 0, 1))


def _v(x) -> str:
    return " ".join(f"{float(c):.17g}" for c in np.ravel(x))


def _quat(rpy) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of the Cardan rotation Rx Ry Rz."""
    R = rpy_matrix(rpy)
    import mujoco
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, R.ravel())
    return q


def _balanced(inertia) -> np.ndarray:
    """Principal moments raised minimally to meet I_a + I_b >= I_c (MuJoCo checks it)."""
    inertia = np.array(inertia, float)
    for k in range(3):
        others = [j for j in range(3) if j != k]
        excess = inertia[k] - inertia[others].sum()
        if excess > 0:
            inertia[others[int(np.argmin(inertia[others]))]] += excess
    return inertia


def _shift_out(mass, com, inertia, m_part, p_part):
    """A body of ``mass`` at ``com`` with principal ``inertia`` less a point mass
    ``m_part`` at ``p_part``: (mass, com, full inertia about the new com) of the rest,
    so the rest and the point together are the original body."""
    def S(r):
        return np.dot(r, r) * np.eye(3) - np.outer(r, r)
    m_rest = mass - m_part
    c_rest = (mass * com - m_part * p_part) / m_rest
    I_rest = (np.diag(inertia) - m_part * S(p_part - com) - m_rest * S(c_rest - com))
    return m_rest, c_rest, I_rest


def modal_mass_kg(scenario) -> float | None:
    """The structural mode's modal mass (``effects.structural_mode.mass_kg``, default
    ``plant.structural_mode_mass_kg``), or None without the effect."""
    eff = scenario.effects.get("structural_mode")
    if eff is None:
        return None
    return eff.get("mass_kg", scenario["plant"]["structural_mode_mass_kg"])


MOUNT_EFFECTS = ("mount_compliance", "joint_play")


def mount_effect(effects: dict) -> tuple[str, dict] | None:
    """The scenario's elastic actuator mount, (name, parameters), or None."""
    found = [(n, effects[n]) for n in MOUNT_EFFECTS if n in effects]
    if len(found) > 1:
        raise ValueError("mount_compliance and joint_play act on the same mount: one only")
    return found[0] if found else None


def mount_spring(params: params_mod.Params, eff: dict) -> tuple[float, float]:
    """(stiffness N/m, damping N s/m) of an elastic actuator mount of ``f_hz`` and
    ``zeta`` on the actuator's passive part (the mass that moves on it)."""
    m = params["bodies.actuator_passive.mass_kg"]
    w = 2 * np.pi * eff["f_hz"]
    return m * w * w, 2 * eff["zeta"] * m * w


def _mount_joint(params: params_mod.Params, effects: dict, i: int) -> list[str]:
    """The slide joint of actuator i's mount on the frame, if an effect puts one there."""
    found = mount_effect(effects)
    if found is None or int(found[1]["actuator"]) != i:
        return []
    name, eff = found
    k, c = mount_spring(params, eff)
    k = k if name == "mount_compliance" else 0.0  # play: the spring is the callback's
    return [f'          <joint name="mount_{i}" type="slide" axis="1 0 0" '
            f'stiffness="{k:.17g}" damping="{c:.17g}" springref="0"/>']


def build_mjcf(params: params_mod.Params, dt_s: float, sledge: str = "free",
               effects: dict | None = None, mode_mass_kg: float | None = None,
               integrator: str = "RK4", substeps: int = SUBSTEPS,
               cubic_in_joints: bool = False) -> str:
    """The MJCF text of the car.

    Parameters
    ----------
    params : Params
    dt_s : float
        The sample interval; the internal timestep is ``dt_s / substeps``.
    sledge : {"free", "held"}
        On its guide rollers (the tower emulator's plant, 9 DOF) or welded to O (the
        twin's 3-DOF variant with the sledge at rest, for the cross-check).
    effects : dict, optional
        The scenario's effects; those that are mechanics here: ``structural_mode`` (a
        modal body of ``mode_mass_kg`` on a slide joint at the cabin IMU, taken out of
        m_bc so the car's total mass and inertia stay), ``actuator_lag`` (first-order
        actuator dynamics), ``friction`` (joint frictionloss on the bearing hinges) and,
        with ``cubic_in_joints``, ``stiffness_nonlinearity`` as the hinges' polynomial
        stiffness c_j q + c_j kappa_j q^3 (MuJoCo >= 3.4; otherwise the plant adds the
        cubic term in the passive callback).
    """
    if sledge not in ("free", "held"):
        raise ValueError(f"sledge {sledge!r}: 'free' or 'held'")
    effects = effects or {}
    v, pts = params.values, params.points
    h = dt_s / substeps
    g = v["gravity.g_m_per_s2"]
    c, d = v["bearing.c_Nm_per_rad"], v["bearing.d_Nms_per_rad"]
    fr = effects.get("friction")
    fric = fr["torque_Nm"] if fr is not None else [0.0] * 3
    nl = effects.get("stiffness_nonlinearity") if cubic_in_joints else None
    cubic = (np.asarray(c) * np.asarray(nl["cubic_ratio"]) / nl["reference_rad"] ** 2
             if nl is not None else None)
    out = ['<mujoco model="multi_car">',
           '  <compiler angle="radian" autolimits="true" boundmass="0" boundinertia="0"/>',
           f'  <option timestep="{h:.17g}" integrator="{integrator}" gravity="0 0 {-g:.17g}">',
           '    <flag contact="disable"/>', '  </option>', '  <worldbody>']
    rollers = ([(p, (1.0, 0.0, 0.0)) for p in v["guide.x_rollers_at_m"]]
               + [(p, (0.0, 1.0, 0.0)) for p in v["guide.y_rollers_at_m"]])
    free = sledge == "free"
    if free:
        for j, (p, n) in enumerate(rollers):
            anchor = pts["Cs_O"] + np.asarray(p) + ROLLER_ANCHOR_M * np.asarray(n)
            out.append(f'    <site name="rail{j}" pos="{_v(anchor)}"/>')
    out.append(f'    <body name="sledge" pos="{_v(pts["Cs_O"])}">')
    if free:
        for name, ax in zip(SLEDGE_JOINTS, AXES + AXES, strict=True):
            kind = "slide" if name in ("x_s", "y_s", "z_s") else "hinge"
            extra = (f' stiffness="{v["propulsion.k_z_N_per_m"]:.17g}" '
                     f'damping="{v["propulsion.d_z_Ns_per_m"]:.17g}"' if name == "z_s" else "")
            out.append(f'      <joint name="{name}" type="{kind}" axis="{_v(ax)}"{extra}/>')
        for j, (p, _) in enumerate(rollers):
            out.append(f'      <site name="roller{j}" pos="{_v(p)}"/>')
    out.append(f'      <inertial pos="0 0 0" mass="{v["bodies.sledge.mass_kg"]:.17g}" '
               f'diaginertia="{_v(v["bodies.sledge.inertia_kgm2"])}"/>')
    su = pts["Cs_to_Su"]
    out.append(f'      <site name="sledge_imu" pos="{_v(su)}" '
               f'quat="{_v(_quat(v["imu.sledge.mount_rpy_rad"]))}"/>')
    out.append(f'      <body name="frame" pos="{_v(pts["Cs_to_Bs"])}">')
    # friction loss as stiff as the closing condition: Coulomb friction, not a soft
    # constraint that develops its force over MuJoCo's default 20 ms
    solref = f"{2 * h:.17g} {EQ_DAMPRATIO:.17g}"
    for j, (name, ax, dj, fj) in enumerate(zip(BEARING_JOINTS, AXES, d, fric, strict=True)):
        stiff = _v([c[j]] if cubic is None else [c[j], 0.0, cubic[j]])
        out.append(f'        <joint name="{name}" type="hinge" axis="{_v(ax)}" '
                   f'stiffness="{stiff}" damping="{dj:.17g}" springref="0" '
                   f'frictionloss="{fj:.17g}" solreffriction="{solref}"/>')
    m_bc = v["bodies.frame_cabin.mass_kg"]
    I_bc = np.asarray(v["bodies.frame_cabin.inertia_kgm2"], float)
    p_imu = pts["Bs_to_Pimu"]
    mode = effects.get("structural_mode")
    if mode is not None:
        m_rest, c_rest, I_rest = _shift_out(m_bc, pts["Bs_to_Cbc"], I_bc, mode_mass_kg, p_imu)
        full = I_rest[[0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]]
        out.append(f'        <inertial pos="{_v(c_rest)}" mass="{m_rest:.17g}" '
                   f'fullinertia="{_v(full)}"/>')
    else:
        out.append(f'        <inertial pos="{_v(pts["Bs_to_Cbc"])}" mass="{m_bc:.17g}" '
                   f'diaginertia="{_v(I_bc)}"/>')
    q_cab = _quat(v["imu.cabin.mount_rpy_rad"])
    out.append(f'        <site name="cabin_imu" pos="{_v(p_imu)}" quat="{_v(q_cab)}"/>')
    if mode is not None:
        w = 2 * np.pi * mode["f_hz"]
        k_m, d_m = mode_mass_kg * w * w, 2 * mode["zeta"] * mode_mass_kg * w
        ax = np.asarray(mode["direction"], float)
        ax = ax / np.linalg.norm(ax)
        tiny = 1e-6 * mode_mass_kg  # a point mass; it never rotates against bc
        out += [f'        <body name="mode" pos="{_v(p_imu)}">',
                f'          <joint name="mode" type="slide" axis="{_v(ax)}" '
                f'stiffness="{k_m:.17g}" damping="{d_m:.17g}"/>',
                f'          <inertial pos="0 0 0" mass="{mode_mass_kg:.17g}" '
                f'diaginertia="{tiny:.17g} {tiny:.17g} {tiny:.17g}"/>',
                f'          <site name="mode_imu" quat="{_v(q_cab)}"/>',
                '        </body>']
    for i in (1, 2):
        out += [f'        <body name="eu{i}" pos="{_v(pts[f"Bs_to_Be{i}"])}">',
                *_mount_joint(params, effects, i),
                f'          <joint name="beta_{i}" type="hinge" axis="0 1 0"/>',
                f'          <joint name="gamma_{i}" type="hinge" axis="0 0 1"/>',
                f'          <inertial pos="{_v(pts[f"Be_to_Ceu{i}"])}" '
                f'mass="{v["bodies.actuator_passive.mass_kg"]:.17g}" diaginertia="'
                f'{_v(_balanced(v["bodies.actuator_passive.inertia_kgm2"]))}"/>',
                f'          <body name="el{i}">',
                f'            <joint name="l_{i}" type="slide" axis="1 0 0"/>',
                f'            <inertial pos="{_v(pts[f"Be_to_Cel{i}"])}" '
                f'mass="{v["bodies.actuator_active.mass_kg"]:.17g}" diaginertia="'
                f'{_v(_balanced(v["bodies.actuator_active.inertia_kgm2"]))}"/>',
                f'            <site name="S_e{i}" pos="{_v(pts[f"Be_to_Se{i}"])}"/>',
                '          </body>', '        </body>']
    out += ['      </body>', '    </body>', '  </worldbody>', '  <equality>']
    solref = f"{2 * h:.17g} {EQ_DAMPRATIO:.17g}"
    solimp = _v(EQ_SOLIMP)
    for i in (1, 2):
        out.append(f'    <connect name="close{i}" body1="el{i}" body2="world" '
                   f'anchor="{_v(pts[f"Be_to_Se{i}"])}" solref="{solref}" '
                   f'solimp="{solimp}"/>')
    out.append('  </equality>')
    if free:
        out.append('  <tendon>')
        for j in range(len(rollers)):
            out += [f'    <spatial name="roller{j}" stiffness="{v["guide.k_N_per_m"]:.17g}" '
                    f'damping="{v["guide.d_Ns_per_m"]:.17g}" '
                    f'springlength="{ROLLER_ANCHOR_M:.17g}">',
                    f'      <site site="roller{j}"/>', f'      <site site="rail{j}"/>',
                    '    </spatial>']
        out.append('  </tendon>')
    gear = -float(v["actuator.force_sign"])
    lag = effects.get("actuator_lag")
    out.append('  <actuator>')
    for i in (1, 2):
        if lag is None:
            out.append(f'    <motor name="f{i}" joint="l_{i}" gear="{gear:.17g}"/>')
        else:
            tau = 1.0 / (2 * np.pi * lag["bandwidth_hz"])
            out.append(f'    <general name="f{i}" joint="l_{i}" gear="{gear:.17g}" '
                       f'dyntype="filterexact" dynprm="{tau:.17g}" gaintype="fixed" '
                       f'gainprm="1" biastype="none"/>')
    out += ['  </actuator>', '  <sensor>']
    for site in ("cabin_imu", "sledge_imu") + (("mode_imu",) if mode is not None else ()):
        out.append(f'    <accelerometer name="{site}_f" site="{site}"/>')
        out.append(f'    <gyro name="{site}_w" site="{site}"/>')
    out += ['  </sensor>', '</mujoco>']
    return "\n".join(out)
