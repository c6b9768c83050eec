"""Fixed values of the lubrication coefficients (docs/model.md §4) and of one pair's forces.

Every expected number below is a literal. None was produced by suspsim: each was worked out
from the formula as published, in 40-digit decimal arithmetic (Python's `decimal`, with π
to 50 digits and ln from `Decimal.ln`), outside the package, and rounded to 18 significant
digits. The formulas and where they are published:

- normal (Reynolds' squeeze film between equal spheres; Jeffrey & Onishi 1984, J. Fluid
  Mech. 139, eq. 3.17 with g1 = 2λ²/(1 + λ)³ = 1/4 at λ = 1, times 6π η a):
      ν_n = (3/2) π η a² / h
- shear, Frankel & Acrivos 1967 (Chem. Eng. Sci. 22, 847), in the form printed by
  Marzougui, Chareyre & Chauchat 2015 (Granular Matter 17, 297):
      c_s = (π η / 2) [ −2a + (2a + h) ln((2a + h)/h) ]
- shear, Jeffrey & Onishi 1984 (eq. 4.15, g2 of Y^A = 1/6 at λ = 1, times 6π η a):
      c_s = π η a ln(a/h)                          (0 for h ≥ a, docs/model.md)
- rolling, Marzougui et al. 2015 with the lead λ_r a parameter (docs/model.md):
      c_r = π η a³ ( λ_r ln(a/h) + (63/500) (h/a) ln(a/h) )     (0 for h ≥ a)
- twist, Marzougui et al. 2015 with the units corrected as docs/model.md states:
      c_t = π η a² h ln(a/h)                        (0 for h ≥ a)

Two of the gaps are h = a/e and a/e³, where ln(a/h) is 1 and 3, so that those values can be
checked by hand (e.g. the Jeffrey–Onishi shear at η = a = 1, h = 1/e is π; the twist
is π/e = 1.1557273497909217).
"""

import math
from fractions import Fraction

import numpy as np
import pytest

from suspsim._kernels import lubrication as kl
from suspsim.config import RunConfig

REL = 1e-12  # the kernels evaluate closed forms in double precision

E = math.e
ETA, A = 0.8, 0.025  # Pa s, m: the physical test points

# (eta [Pa s], a [m], h [m]) → the gaps of the table below
POINTS = {
    "a/e": (1.0, 1.0, 1.0 / E),
    "a/e^3": (1.0, 1.0, E**-3),
    "0.07a": (ETA, A, 0.07 * A),
    "0.2a": (ETA, A, 0.2 * A),
    "0.5a": (ETA, A, 0.5 * A),
}

# literal values, 40-digit decimal evaluation of the published formulas (module docstring)
NORMAL = {  # ν_n [N s/m]
    "a/e": 1.28096013340103506e1,  # (3/2) π e
    "a/e^3": 9.46508628619393743e1,  # (3/2) π e³
    "0.07a": 1.34639685153848282e0,
    "0.2a": 4.71238898038468986e-1,  # (3/2) π · 0.8 · 0.025 / 0.2 = 0.06 π
    "0.5a": 1.88495559215387594e-1,  # 0.024 π
}
FRANKEL_ACRIVOS = {  # c_s [N s/m]
    "a/e": 3.78401570397132944e0,  # (π/2)[−2 + (2 + 1/e) ln(2e + 1)]
    "a/e^3": 8.82876601332520044e0,  # (π/2)[−2 + (2 + e⁻³) ln(2e³ + 1)]
    "0.07a": 1.57415591252533819e-1,
    "0.2a": 1.02898770736427325e-1,
    "0.5a": 6.35731049810007023e-2,
}
JEFFREY_ONISHI = {  # c_s [N s/m]
    "a/e": 3.14159265358979324e0,  # π
    "a/e^3": 9.42477796076937972e0,  # 3π
    "0.07a": 1.67086235920258756e-1,
    "0.2a": 1.01123966442237254e-1,
    "0.5a": 4.35517218060720426e-2,
}
ROLLING = {  # c_r [N m s] for the leads 3/5 (default), 3/2 (paper), 3/20 (YADE)
    "a/e": {0.6: 2.03057723822753208e0, 1.5: 4.85801062645834599e0,
            0.15: 6.16860544112125122e-1},  # π (λ_r + 0.126/e)
    "a/e^3": {0.6: 5.71399001661190789e0, 1.5: 1.41962901813043496e1,
              0.15: 1.47283993426568702e0},  # π (3 λ_r + 0.378 e⁻³)
    "0.07a": {0.6: 6.35784013456074599e-5, 1.5: 1.57564409050753010e-4,
              0.15: 1.65853974930346848e-5},
    "0.2a": {0.6: 3.95141898873042069e-5, 1.5: 9.63964210110626620e-5,
             0.15: 1.10730743254249793e-5},
    "0.5a": {0.6: 1.80467447233911027e-5, 1.5: 4.25445882393066266e-5,
             0.15: 5.79782296543334067e-6},
}
TWIST = {  # c_t [N m s]
    "a/e": 1.15572734979092172e0,  # π/e
    "a/e^3": 4.69232064684762423e-1,  # 3π e⁻³
    "0.07a": 7.31002282151132058e-6,
    "0.2a": 1.26404958052796567e-5,
    "0.5a": 1.36099130643975133e-5,
}


@pytest.mark.parametrize("gap", list(POINTS))
def test_normal_coefficient_fixed_values(gap):
    eta, a, h = POINTS[gap]
    assert kl.normal_coefficient(eta, a, h) == pytest.approx(NORMAL[gap], rel=REL)


@pytest.mark.parametrize("gap", list(POINTS))
def test_frankel_acrivos_shear_fixed_values(gap):
    eta, a, h = POINTS[gap]
    value = kl.shear_coefficient(eta, a, h, kl.FRANKEL_ACRIVOS)
    assert value == pytest.approx(FRANKEL_ACRIVOS[gap], rel=REL)


def test_frankel_acrivos_shear_beyond_one_radius():
    # the Frankel–Acrivos form stays positive beyond h = a (no cut there):
    # (π 0.8/2)[−0.05 + 0.0825 ln(0.0825/0.0325)] = 3.37451684612808045e-2
    value = kl.shear_coefficient(ETA, A, 1.3 * A, kl.FRANKEL_ACRIVOS)
    assert value == pytest.approx(3.37451684612808045e-2, rel=REL)


@pytest.mark.parametrize("gap", list(POINTS))
def test_jeffrey_onishi_shear_fixed_values(gap):
    eta, a, h = POINTS[gap]
    value = kl.shear_coefficient(eta, a, h, kl.JEFFREY_ONISHI)
    assert value == pytest.approx(JEFFREY_ONISHI[gap], rel=REL)


@pytest.mark.parametrize("gap", list(POINTS))
@pytest.mark.parametrize("lead", [0.6, 1.5, 0.15])
def test_rolling_coefficient_fixed_values(gap, lead):
    eta, a, h = POINTS[gap]
    value = kl.rolling_coefficient(eta, a, h, lead)
    assert value == pytest.approx(ROLLING[gap][lead], rel=REL)


@pytest.mark.parametrize("gap", list(POINTS))
def test_twist_coefficient_fixed_values(gap):
    eta, a, h = POINTS[gap]
    assert kl.twist_coefficient(eta, a, h) == pytest.approx(TWIST[gap], rel=REL)


@pytest.mark.parametrize("h_over_a", [1.0, 1.3, 2.0])
def test_log_terms_vanish_from_one_radius_on(h_over_a):
    """Jeffrey–Onishi shear, rolling and twist act only while h < a (their logarithms change
    sign at h = a; docs/model.md)."""
    h = h_over_a * A
    assert kl.shear_coefficient(ETA, A, h, kl.JEFFREY_ONISHI) == 0.0
    assert kl.rolling_coefficient(ETA, A, h, 0.6) == 0.0
    assert kl.twist_coefficient(ETA, A, h) == 0.0


def test_default_rolling_lead_is_jeffrey_onishi_three_fifths():
    """The default λ_r against Jeffrey & Onishi's published log coefficients of Y^C
    (1984, eq. 7.10, confirmed by Townsend 2018, arXiv:1802.08226): for pure rolling of
    equal spheres, ω_i = −ω_j = Δω/2, the torque on i is −8π η a³ (Y^C_11 − Y^C_12) Δω/2,
    whose ln(1/ξ) coefficient is 4 (g2 − g4) π η a³ with g2 = 2λ/(5(1 + λ)) and
    g4 = λ²/(10(1 + λ)) at λ = 1."""
    lam = Fraction(1)
    g2 = Fraction(2, 5) * lam / (1 + lam)
    g4 = Fraction(1, 10) * lam**2 / (1 + lam)
    assert 4 * (g2 - g4) == Fraction(3, 5)
    assert RunConfig().hydrodynamics.rolling_coefficient == 0.6


# --- one pair: forces and torques from lubrication() for known relative motions -------------

AI, AJ = 0.02, 0.03  # radii [m]: mean a = 0.025, A = 0.05
H = 0.005  # gap [m] = 0.2 a, so that the coefficients are those of the "0.2a" column
D_CENTRES = AI + AJ + H  # 0.055 m
KAPPA = 1.0e4  # Pa: k_n = κ 2 a_i a_j/A = 240 N/m
DT = 1.0e-3  # s


def pair_call(v_j=(0.0, 0.0, 0.0), omega_i=(0.0, 0.0, 0.0), shear_model=kl.FRANKEL_ACRIVOS):
    """One kernel evaluation for spheres i = 0 at the box centre and j = 1 at +x, in
    threshold mode with a floor far below the gap (so h_e = h), F = 0 at the start."""
    x = np.array([[0.5, 0.5, 0.5], [0.5 + D_CENTRES, 0.5, 0.5]])
    v = np.zeros((2, 3))
    v[1] = v_j
    omega = np.zeros((2, 3))
    omega[0] = omega_i
    radius = np.array([AI, AJ])
    li, lj = np.array([0]), np.array([1])
    f_normal = np.zeros(1)
    f_pair = np.zeros((1, 2, 3))
    force = np.zeros((2, 3))
    torque = np.zeros((2, 3))
    prm = kl.LubricationKernel(
        stiffness=KAPPA, viscosity=ETA, roughness=0.01, offset_mode=False, min_gap=0.01,
        cutoff=math.inf, normal=True, shear=True, rolling=True, twist=True,
        shear_model=shear_model, rolling_coefficient=0.6, deflected_gap=False)
    floored = kl.lubrication(x, v, omega, radius, li, lj, f_normal, f_pair, 1.0, 1.0, prm, DT,
                             force, torque)
    assert floored == 0
    return force, torque, f_pair, f_normal


def test_pair_normal_force_after_one_step():
    """j separates at u = 1 mm/s along n: one backward-Euler step of the Maxwell element from
    F = 0 gives F = k_n u dt / (1 + k_n dt/ν_n), ν_n = 0.06 π at the mean radius,
    k_n = 240 N/m: F = 1.59014553114494348e-4 N, on i along +n (towards j), −F on j."""
    force, torque, f_pair, f_normal = pair_call(v_j=(1.0e-3, 0.0, 0.0))
    expected = 1.59014553114494348e-4
    assert f_normal[0] == pytest.approx(expected, rel=REL)
    assert force[0] == pytest.approx([expected, 0.0, 0.0], rel=REL, abs=1e-20)
    assert force[1] == pytest.approx([-expected, 0.0, 0.0], rel=REL, abs=1e-20)
    assert f_pair[0, 0] == pytest.approx([expected, 0.0, 0.0], rel=REL, abs=1e-20)
    assert np.all(torque == 0.0)


def test_pair_frankel_acrivos_shear_force_and_torques():
    """j slides at u = 1 mm/s along y: v_t = A/d u y, F_s = c_s A/d u y on i with
    c_s = 1.02898770736427325e-1 N s/m (the "0.2a" value): F_s = 9.35443370331157498e-5 N.
    Torques λ_k n × F_s with λ_k = a_k d/A: a_k c_s u z, i.e. 2.05797541472854650e-6 N m on
    i and 3.08696312209281974e-6 N m on j."""
    force, torque, f_pair, _ = pair_call(v_j=(0.0, 1.0e-3, 0.0))
    fs = 9.35443370331157498e-5
    assert force[0] == pytest.approx([0.0, fs, 0.0], rel=REL, abs=1e-20)
    assert force[1] == pytest.approx([0.0, -fs, 0.0], rel=REL, abs=1e-20)
    assert f_pair[0, 1] == pytest.approx([0.0, fs, 0.0], rel=REL, abs=1e-20)
    assert torque[0] == pytest.approx([0.0, 0.0, 2.05797541472854650e-6], rel=REL, abs=1e-20)
    assert torque[1] == pytest.approx([0.0, 0.0, 3.08696312209281974e-6], rel=REL, abs=1e-20)


def test_pair_spin_gives_shear_rolling_and_twist():
    """i spins at ω_i = (3, 0, 2) rad/s, j at rest, Jeffrey–Onishi shear, λ_r = 3/5.
    Twist: Δω_∥ = 3 x, torque −c_t Δω_∥ on i, c_t = 1.26404958052796567e-5 N m s.
    Rolling: Δω_⊥ = 2 z, torque −c_r Δω_⊥ on i, c_r = 3.95141898873042069e-5 N m s.
    Shear: v_t = −a_i ω_i × n = −0.04 y m/s, F_s = c_s v_t with c_s = 1.01123966442237254e-1
    N s/m, torques a_k (d/A) n × F_s. Sums (40-digit decimal):
      F_i,y = −4.04495865768949015e-3 N,
      T_i = (−3.79214874158389701e-5, 0, −1.68017470243777197e-4) N m,
      T_j = (+3.79214874158389701e-5, 0, −5.44552559291447611e-5) N m."""
    force, torque, f_pair, _ = pair_call(omega_i=(3.0, 0.0, 2.0),
                                         shear_model=kl.JEFFREY_ONISHI)
    fy = -4.04495865768949015e-3
    assert force[0] == pytest.approx([0.0, fy, 0.0], rel=REL, abs=1e-20)
    assert force[1] == pytest.approx([0.0, -fy, 0.0], rel=REL, abs=1e-20)
    assert f_pair[0, 0] == pytest.approx([0.0, 0.0, 0.0], abs=1e-20)  # no approach: F = 0
    assert torque[0] == pytest.approx(
        [-3.79214874158389701e-5, 0.0, -1.68017470243777197e-4], rel=REL, abs=1e-20)
    assert torque[1] == pytest.approx(
        [3.79214874158389701e-5, 0.0, -5.44552559291447611e-5], rel=REL, abs=1e-20)
