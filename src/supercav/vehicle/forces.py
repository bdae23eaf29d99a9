"""Forces and moments on the vehicle (paper §2.3, eq. 5-10), floats or CasADi symbols.

All forces are built as inertial vectors (x forward, y up) from the physics the paper states
(directions, application points) and are then resolved in the velocity frame of the mass centre
(x_v along V, y_v normal, up when Theta = 0). Moments are about the mass centre, positive
nose-up. See docs/model.md for every sign and every choice where the paper is silent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca

from ._ops import clip, if_else, sqrt_pos
from .cavity import (
    cavitator_velocity,
    cavity_radius_rate,
    cavity_section_at_station,
    drag_coefficient,
)
from .params import VehicleParams

__all__ = ["ContactModel", "EXACT", "Loads", "loads", "kirchhoff_normal_coefficient",
           "wedge_drag_coefficient", "transom_immersion"]


@dataclass(frozen=True)
class ContactModel:
    """Positive part max(0, z) used for every contact/clip in the force model.

    width None: exact max(0, z). width w > 0 [m] (a number, or a CasADi symbol when the width is a
    runtime parameter of an NLP): smooth 0.5 (z + sqrt(z^2 + w^2)), which is
    within w/2 of max(0, z) at z = 0 and within w^2/(4|z|) away from it. Angles are smoothed with
    the width w / L [rad] (the angle a lateral displacement w makes over the body length L).
    """

    width: float | None = None

    def __post_init__(self) -> None:
        if isinstance(self.width, (ca.SX, ca.MX)):  # a runtime parameter of an NLP
            return
        if self.width is not None and not (isinstance(self.width, (int, float))
                                           and math.isfinite(self.width) and self.width > 0):
            raise ValueError(f"width must be None or a finite number > 0 m, got {self.width!r}")

    def pos(self, z, width: float | None = None):
        """max(0, z), exact or smooth with `width` (default self.width), same units as z."""
        w = self.width if width is None else width
        if self.width is None:
            return ca.fmax(z, 0.0)
        return 0.5 * (z + ca.sqrt(z * z + w * w))

    def pos_angle(self, z, p: VehicleParams):
        """max(0, z) for an angle z [rad]; smooth width = width / L."""
        if self.width is None:
            return ca.fmax(z, 0.0)
        return self.pos(z, self.width / p.L)


EXACT = ContactModel()


@dataclass(frozen=True)
class Loads:
    """Every force component [N] (velocity frame: x along V, y normal) and moment [N m]."""

    # cavitator (eq. 5-6)
    F_N_x: object
    F_N_y: object
    M_N: object
    # ONE fin (eq. 7-8); the vehicle has two identical horizontal fins
    F_F_x: object
    F_F_y: object
    M_F: object
    # planing (eq. 9) and skin friction (eq. 10)
    F_P_x: object
    F_P_y: object
    M_P: object
    F_S_x: object
    F_S_y: object
    M_S: object
    # thrust and gravity (paper §2.3.4), through the mass centre
    F_T_x: object
    F_T_y: object
    F_G_x: object
    F_G_y: object
    # totals: F = F_N + 2 F_F + F_P + F_S + F_T + F_G, M = M_N + 2 M_F + M_P + M_S (eq. 1)
    F_x: object
    F_y: object
    M: object
    # auxiliary quantities
    alpha_N: object  # cavitator angle of attack of the disk normal [rad]
    V_N: object  # cavitator speed [m/s]
    alpha_F: object  # fin angle of attack [rad]
    w_F: object  # fin wetted span [m]
    S_F: object  # fin wetted (reference) area [m^2]
    e_F: object  # cavity-centre offset at the fins [m] (up in the body frame)
    R_cF: object  # cavity radius at the fins [m]
    e_T: object  # cavity-centre offset at the transom [m]
    R_cT: object  # cavity radius at the transom [m]
    h0: object  # transom immersion of the deeper side [m] (>= 0, after the contact model)
    h0_raw: object  # transom immersion before the positive part (< 0 means a gap)
    alpha_p: object  # planing angle on the side the cavity centre is offset to [rad] (>= 0)
    S_w: object  # hull wetted area [m^2]


def kirchhoff_normal_coefficient(alpha, sigma):
    """Supercavitating flat plate normal-force coefficient (Kirchhoff-Rayleigh, notes §5).

    C_N = (1 + sigma) 2 pi sin(a) / (4 + pi |sin(a)|); odd in a, slope (1 + sigma) pi / 2 at 0.
    """
    s = ca.sin(alpha)
    return (1.0 + sigma) * 2.0 * math.pi * s / (4.0 + math.pi * ca.fabs(s))


def wedge_drag_coefficient(half_angle, sigma):
    """Pressure-drag coefficient (on the chord) of a thin base-vented symmetric wedge at zero
    incidence: C_Dw = (1 + sigma) (8/pi) eps^2 (docs/model.md §12).

    (8/pi) eps^2 is the sigma = 0 solution of the linearised free-streamline problem (Tulin's
    linearised cavity-flow theory: wetted faces y = +-eps x on 0 < x < c, open cavity from the
    base with u = 0 on it), derived here, not read from a publication; (1 + sigma) is the
    cavitation-number rule used for the disk (paper §2.2) and the fin plate (§5). Works on
    floats and CasADi symbols.
    """
    return (1.0 + sigma) * (8.0 / math.pi) * half_angle * half_angle


def transom_immersion(b, e_T, R_cT, p: VehicleParams):
    """Immersion [m] of one side of the hull at the transom into the cavity wall, before the
    positive part (< 0: a gap; the h of eq. 9): b = +1 the hull bottom into the lower wall (the
    cavity centre e_T above the axis), b = -1 the top into the upper wall; b e_T + R - R_cT.
    Floats, arrays or CasADi symbols."""
    return b * e_T + p.R - R_cT


def _to_velocity_frame(Fx, Fy, Th):
    return Fx * ca.cos(Th) + Fy * ca.sin(Th), -Fx * ca.sin(Th) + Fy * ca.cos(Th)


def _point_velocity(state, arm):
    """Velocity of the body-axis point `arm` m ahead of the mass centre: (speed, path angle)."""
    V, Th, th, om = state[2], state[3], state[4], state[5]
    vx = V * ca.cos(Th) - om * arm * ca.sin(th)
    vy = V * ca.sin(Th) + om * arm * ca.cos(th)
    return ca.sqrt(vx * vx + vy * vy), ca.atan2(vy, vx)


def loads(state, control, past, ages, p: VehicleParams, thrust, contact: ContactModel = EXACT):
    """All loads at `state` = (x, y, V, Theta, theta, omega), control = (delta_N, delta_F) [rad].

    `past[j]` is the state ages[j] seconds ago (ages increasing); thrust [N] along the body axis.
    """
    Th, th = state[3], state[4]
    dN, dF = control[0], control[1]
    tx, ty = ca.cos(th), ca.sin(th)  # body axis
    nx, ny = -ty, tx  # body normal ("up")

    def moment(arm, Fx, Fy, lateral=0.0):
        # z-moment of (Fx, Fy) applied at arm*t + lateral*n (metres, from the mass centre)
        rx, ry = arm * tx + lateral * nx, arm * ty + lateral * ny
        return rx * Fy - ry * Fx

    # --- cavitator (eq. 5, 6): force along the inward disk normal, |F| = q_N C_d S_N cos a_N
    V_N, Th_N = cavitator_velocity(state, p)
    alpha_N = th + dN - Th_N  # angle between disk normal (theta + delta_N) and cavitator velocity
    q_N = 0.5 * p.rho * V_N * V_N
    FN = q_N * drag_coefficient(p) * p.S_N * ca.cos(alpha_N)  # eq. 5 magnitude
    FNx, FNy = -FN * ca.cos(th + dN), -FN * ca.sin(th + dN)
    M_N = moment(p.l_MC, FNx, FNy)  # = -FN l_MC sin(delta_N): eq. 6 (sign: docs/model.md)

    # --- fins (eq. 7, 8): Kirchhoff-Rayleigh plate on the wetted span (or the benchmark's
    # linear fin, p.fin_lift), one fin
    e_F, R_cF = cavity_section_at_station(state, past, ages, p.l_F, p)[:2]
    half_width = ca.sqrt(ca.fmax(R_cF * R_cF - e_F * e_F, p.R * p.R))  # cavity edge at fin level
    w_raw = p.R + p.d_F - half_width
    w_F = p.d_F - contact.pos(p.d_F - contact.pos(w_raw))  # clipped to [0, d_F]
    arm_F = -(p.l_F - p.l_MC)
    V_F, Th_F = _point_velocity(state, arm_F)
    alpha_F = th + dF - Th_F
    q_F = 0.5 * p.rho * V_F * V_F
    S_F = p.fin_chord * w_F
    if p.fin_lift == "linear-dk":
        # Dzielski & Kurdila 2003: the fin PAIR gives n times the cavitator's linear lift
        # q C_d S_N alpha, independent of the immersion; each fin carries half; no fin drag.
        N_F = q_F * drag_coefficient(p) * p.S_N * (0.5 * p.fin_n) * alpha_F
        D_F0 = 0.0
    else:
        N_F = q_F * S_F * kirchhoff_normal_coefficient(alpha_F, p.sigma)  # normal to the plate
        if p.fin_drag_model == "friction+wedge":
            cd_fin = p.C_w + p.fin_cd0 + wedge_drag_coefficient(p.fin_wedge_half_angle, p.sigma)
            D_F0 = q_F * S_F * cd_fin  # friction + base-vented wedge drag along -v_F
        else:
            D_F0 = q_F * S_F * (p.C_w + p.fin_cd0)  # friction (+ optional base drag) along -v_F
    FFx = -N_F * ca.sin(th + dF) - D_F0 * ca.cos(Th_F)
    FFy = N_F * ca.cos(th + dF) - D_F0 * ca.sin(Th_F)
    M_F = moment(arm_F, FFx, FFy)  # exact form of eq. 8

    # --- transom: immersion, planing (eq. 9) and skin friction (eq. 10)
    secT = cavity_section_at_station(state, past, ages, p.L, p)
    e_T, R_cT = secT.e, secT.R_c
    h0_raw = ca.fabs(e_T) + p.R - R_cT  # immersion of the deeper side (reported)
    arm_T = -(p.L - p.l_MC)
    V_T, Th_T = _point_velocity(state, arm_T)
    alpha_T = th - Th_T
    gamma_c = -cavity_radius_rate(secT.tau, p, secT.V_c) / secT.V_c  # wall contraction angle
    q_T = 0.5 * p.rho * V_T * V_T
    dR = ca.fmax(R_cT - p.R, 0.0)
    FPx = FPy = FSx = FSy = M_P = M_S = S_w = 0.0
    alpha_ps = []
    # b = +1: hull bottom against the lower wall (cavity centre above the axis), force up;
    # b = -1: hull top against the upper wall, force down. Both sides are evaluated, so no sign
    # function of e_T is needed and the loads are smooth through e_T = 0.
    for b in (1.0, -1.0):
        h_b = contact.pos(transom_immersion(b, e_T, R_cT, p))
        a_b = contact.pos_angle(b * alpha_T + gamma_c, p)
        alpha_ps.append(a_b)
        # [1 - (dR/(h + dR))^2] = h (h + 2 dR)/(h + dR)^2, exactly 0 at h = 0
        bracket = h_b * (h_b + 2.0 * dR) / ca.fmax((h_b + dR) ** 2, 1e-12)
        shape = bracket * (p.R + h_b) / (p.R + 2.0 * h_b)
        if p.planing == "paper":
            F_p = q_T * math.pi * R_cT * R_cT * ca.sin(a_b) * ca.cos(a_b) * shape  # eq. 9
        else:  # Paryshev / Dzielski-Kurdila: rho V^2 pi R^2 [..] alpha (no 1/2, hull radius)
            F_p = 2.0 * q_T * math.pi * p.R * p.R * a_b * shape
        fx, fy = b * F_p * nx, b * F_p * ny  # normal to the body axis, back into the cavity
        FPx, FPy = FPx + fx, FPy + fy
        M_P = M_P + moment(arm_T, fx, fy)  # = F_p (l_MC - L) for bottom contact (paper)
        # wetted area: arc of the hull circle outside the cavity circle x wetted length
        d_c = ca.fmax(R_cT - p.R + h_b, 1e-9)  # centre distance consistent with h_b
        half_vers = clip(h_b * (2.0 * R_cT + h_b) / (4.0 * p.R * d_c), 0.0, 1.0 - 1e-12)
        phi = 2.0 * ca.asin(sqrt_pos(half_vers))  # half-angle of the wetted arc
        l_w = ca.fmin(h_b / ca.fmax(ca.tan(a_b), 1e-6), p.wetted_length_max)
        S_wb = 2.0 * p.R * phi * l_w
        F_s = q_T * ca.cos(a_b) ** 2 * p.C_w * S_wb  # eq. 10
        fx, fy = -F_s * tx, -F_s * ty  # along -body axis, on the wetted side of the hull
        FSx, FSy = FSx + fx, FSy + fy
        M_S = M_S + moment(arm_T, fx, fy, lateral=-b * p.R)  # = -F_s R for bottom contact
        S_w = S_w + S_wb
    h0 = contact.pos(h0_raw)
    alpha_p = if_else(e_T >= 0, alpha_ps[0], alpha_ps[1])  # angle on the side e_T points to

    # --- thrust (along the body axis) and gravity, through the mass centre (§2.3.4)
    FTx, FTy = thrust * tx, thrust * ty
    FGx, FGy = 0.0, -p.m * p.g

    v = {}
    for name, (fx, fy) in {"N": (FNx, FNy), "F": (FFx, FFy), "P": (FPx, FPy),
                           "S": (FSx, FSy), "T": (FTx, FTy), "G": (FGx, FGy)}.items():
        v[name] = _to_velocity_frame(fx, fy, Th)
    F_x = v["N"][0] + 2.0 * v["F"][0] + v["P"][0] + v["S"][0] + v["T"][0] + v["G"][0]
    F_y = v["N"][1] + 2.0 * v["F"][1] + v["P"][1] + v["S"][1] + v["T"][1] + v["G"][1]
    M = M_N + 2.0 * M_F + M_P + M_S
    return Loads(
        F_N_x=v["N"][0], F_N_y=v["N"][1], M_N=M_N,
        F_F_x=v["F"][0], F_F_y=v["F"][1], M_F=M_F,
        F_P_x=v["P"][0], F_P_y=v["P"][1], M_P=M_P,
        F_S_x=v["S"][0], F_S_y=v["S"][1], M_S=M_S,
        F_T_x=v["T"][0], F_T_y=v["T"][1], F_G_x=v["G"][0], F_G_y=v["G"][1],
        F_x=F_x, F_y=F_y, M=M,
        alpha_N=alpha_N, V_N=V_N, alpha_F=alpha_F, w_F=w_F, S_F=S_F, e_F=e_F, R_cF=R_cF,
        e_T=e_T, R_cT=R_cT, h0=h0, h0_raw=h0_raw, alpha_p=alpha_p, S_w=S_w,
    )
