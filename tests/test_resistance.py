"""The two-sphere lubrication corrections of _kernels/resistance.py (docs/model.md §4.2):
exact tabulated values, positive semi-definiteness at every gap, the joins, and the
reduction of step (a) to the current kernel's leading terms for equal spheres."""

import math

import numpy as np
import pytest

from suspsim._kernels import lubrication as kl
from suspsim._kernels import resistance as rs

ETA = 0.8  # Pa s

# Exact resistance scalars of two spheres, as published in Townsend's Stokesian-dynamics
# code (github.com/Pecnut/stokesian-dynamics, find_resistance_scalars/
# scalars_pairs_resistance_text_midfield.txt, generated 25/01/2019 with H. Wilson's
# implementation of Lamb's method, Wilson 2013, J. Comput. Phys. 245, 302). Every entry
# is normalised by sphere 1 (radius a_1, λ = a_2/a_1, s' = 2r/(a_1 + a_2) = 2 + ξ), the
# B entries by 6π η a_1² and the C entries by 6π η a_1³ (one-body values 4/3): × 3/2 and
# × 3/4 give Jeffrey & Onishi's 4π η a_1² and 8π η a_1³, the normalisation used here.
# Columns: X11A X12A X22A Y11A Y12A Y22A Y11B Y12B Y21B Y22B Y11C Y12C Y22C X11C X12C X22C
EXACT = {
    (0.025, 1.0): [1.18227731e1, -1.11761823e1, 1.18227731e1, 1.61590235, -8.89093466e-1,
                   1.61590235, -4.68008188e-1, 6.23729050e-1, -6.23729050e-1, 4.68008188e-1,
                   1.95241762, 2.16637855e-1, 1.95241762, 1.38932686, -1.83837781e-1,
                   1.38932686],
    (0.05, 1.0): [6.67870345, -6.03066925, 6.67870345, 1.50311826, -7.74183178e-1,
                  1.50311826, -3.62124490e-1, 5.15371221e-1, -5.15371221e-1, 3.62124490e-1,
                  1.79073950, 1.75024627e-1, 1.79073950, 1.38163718, -1.72796255e-1,
                  1.38163718],
    (0.025, 0.1): [1.73546799, -7.39884656e-1, 7.43945042e-1, 1.14856649, -1.66348594e-1,
                   1.87969828e-1, -1.45389488e-1, 1.61915025e-1, -2.20637617e-3,
                   1.48253211e-3, 1.47718635, 1.52169538e-3, 1.77620413e-3, 1.33412655,
                   -1.05870953e-3, 1.44663848e-3],
    (0.05, 0.1): [1.42330256, -4.27739905e-1, 4.32236577e-1, 1.12237817, -1.40862795e-1,
                  1.63661455e-1, -1.17833546e-1, 1.34902593e-1, -1.59704631e-3,
                  8.83689499e-4, 1.44805221, 1.06104008e-3, 1.58282206e-3, 1.33404290,
                  -9.87606386e-4, 1.40668717e-3],
}
# × this to Jeffrey & Onishi's normalisation (B: 3/2, C: 3/4)
TO_JO = np.array([1, 1, 1, 1, 1, 1, 1.5, 1.5, 1.5, 1.5, 0.75, 0.75, 0.75, 0.75, 0.75, 0.75])


def one_body(lam):
    """The one-body values of the sixteen scalars (normalised by sphere 1)."""
    v = np.zeros(16)
    v[[0, 3, 10, 13]] = 1.0
    v[[2, 5]] = lam
    v[[12, 15]] = lam**3
    return v


@pytest.mark.parametrize("xi, lam", list(EXACT))
def test_near_field_scalars_against_exact_values(xi, lam):
    """Step (c) plus the one-body values is the whole near-field form; its remainder is
    O(ξ): within 0.4 ξ of the exact values for all sixteen scalars, at λ = 1 and at
    λ = 0.1 (whose sphere-2 entries are λ = 10 seen from the small sphere)."""
    exact = np.array(EXACT[(xi, lam)]) * TO_JO
    near = rs.scalars(xi, lam, rs.CONSTANTS, 1.0) + one_body(lam)
    assert np.all(np.abs(near - exact) <= 0.4 * xi)


@pytest.mark.parametrize("xi, lam", list(EXACT))
def test_each_step_brings_the_squeeze_closer_to_exact(xi, lam):
    """The relative squeeze coefficient (c11 + c22 − 2 c12)/4 of the correction: the
    error against the exact values falls from step (a) to (b) to (c)."""
    exact = np.array(EXACT[(xi, lam)]) * TO_JO - one_body(lam)
    k_exact = (exact[0] + exact[2] - 2 * exact[1]) / 4
    errors = []
    for step in (rs.LEADING, rs.LOGS, rs.CONSTANTS):
        s = rs.scalars(xi, lam, step, 1.0)
        errors.append(abs((s[0] + s[2] - 2 * s[1]) / 4 - k_exact) / k_exact)
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 0.005


# The same near-field forms evaluated independently, in Townsend's Mathematica notebook
# (same repository, find_resistance_scalars/
# scalars_general_resistance_text_nearfield_mathematica_text.txt), normalised as EXACT:
# (ξ, λ): ([X11A, Y11A, Y11B, X11C, Y11C], [X12A, Y12A, Y12B, X12C, Y12C]).
NEAR_FIELD = {
    (0.001, 1.0): ([252.54984913291267, 2.1496096594972482, -0.9925884765344485,
                    1.401248427806363, 2.780911908511952],
                   [-251.9045834581164, -1.4249445591538268, 1.1507864049966854,
                    -0.19919152464676876, 0.4244694379992831]),
    (0.01, 1.0): ([27.032815985531105, 1.7658454773315593, -0.6120862899171678,
                   1.3947244367095464, 2.176701299656462],
                  [-26.387550310734827, -1.0411803769881378, 0.7702842183794048,
                   -0.19266753354995236, 0.27419966471702845]),
    (0.001, 0.1): ([16.243843305624907, 1.2806767840068374, -0.28535989298416004,
                    1.3342656375274828, 1.6266271599854258],
                   [-15.247376892381046, -0.2977008500224371, 0.3012755308280394,
                    -0.0011832315987384675, 0.004795310707008203]),
    (0.01, 0.1): ([2.662782280682754, 1.1847639687468436, -0.18388244841304638,
                   1.3341470195075407, 1.5183762991660004],
                  [-1.6663158674388927, -0.2017880347624435, 0.1997980862569257,
                   -0.0010646135787963503, 0.0023936502617339247]),
}


@pytest.mark.parametrize("xi, lam", list(NEAR_FIELD))
def test_near_field_forms_as_evaluated_by_townsend(xi, lam):
    """Coefficients, O(1) constants (table and interpolation) and normalisations against an
    independent evaluation of the same corrected near-field forms: within 1e-8."""
    conv = np.array([1.0, 1.0, 1.5, 0.75, 0.75])
    s = rs.scalars(xi, lam, rs.CONSTANTS, 1.0)
    eleven = np.array([s[0] + 1, s[3] + 1, s[6], s[13] + 1, s[10] + 1])
    twelve = np.array([s[1], s[4], s[7], s[14], s[11]])
    r11, r12 = NEAR_FIELD[(xi, lam)]
    assert eleven == pytest.approx(np.array(r11) * conv, abs=1e-8)
    assert twelve == pytest.approx(np.array(r12) * conv, abs=1e-8)


def test_twist_constants_at_equal_radii_are_zeta_three():
    """X^C at contact for λ = 1 is closed-form: λ³/(1 + λ)³ ζ(3, λ/(1 + λ)) = ζ(3, ½)/8
    = 7 ζ(3)/8 and −ζ(3)/8, with Apéry's ζ(3) = 1.2020569031595942 (the other constants are
    checked through the exact values above)."""
    zeta3 = 1.2020569031595942
    c = rs.constants(1.0)
    assert c[8] == pytest.approx(7 * zeta3 / 8, rel=1e-9)
    assert c[9] == pytest.approx(-zeta3 / 8, rel=1e-9)


LAMBDAS = [0.25, 1 / 2.33, 0.7, 1.0, 1.4, 2.33, 4.0]
JOINS = [(0.5, 1.0), (0.2, 0.5), (0.05, 1.0)]


@pytest.mark.parametrize("step", [rs.LEADING, rs.LOGS, rs.CONSTANTS])
@pytest.mark.parametrize("join", JOINS)
def test_relative_law_is_positive_semi_definite_at_every_gap(step, join):
    """k_n, k_t ≥ 0 and the shear–rolling block K ⪰ 0 from contact to beyond one radius,
    for every size ratio of [1/4, 4] tried, inside and beyond the joins."""
    xi_join, xi_cut = join
    for lam in LAMBDAS:
        ai, aj = 1.0e-3, lam * 1.0e-3
        a = 0.5 * (ai + aj)
        for xi in np.linspace(1e-4, 1.2, 241):
            h = xi * a
            kn = rs.squeeze_coefficient(h, ai, aj, ETA, step, xi_join, xi_cut)
            kt = rs.twist_coefficient(h, ai, aj, ETA, step, xi_join, xi_cut)
            k11, k12, k22 = rs.shear_rolling_coefficients(h, ai, aj, ETA, step, xi_join,
                                                          xi_cut)
            assert kn >= 0.0 and kt >= 0.0
            eig = np.linalg.eigvalsh(np.array([[k11, k12 / a], [k12 / a, k22 / a**2]]))
            assert eig[0] >= -1e-12 * max(eig[1], 1e-300)
            if xi >= xi_cut:
                assert kn == kt == k11 == k12 == k22 == 0.0


def test_uncut_constants_would_make_the_block_indefinite():
    """Why the O(1) terms of the shear–rolling block have their own join: without it, at
    λ = 1 and ξ = 0.3 the corrected block has a negative eigenvalue."""
    k11, k12, k22 = rs._tangential_raw(0.3, 1.0, 1.0, 1.0, rs.CONSTANTS, 1.0)
    assert k11 * k22 - k12 * k12 < 0.0 or k22 < 0.0


def test_projection_keeps_the_quadratic_form_of_relative_motions():
    """For a relative motion (û in the row space of P̂, velocities (U, a Ω)) the reduced
    law has the quadratic form of the 4×4 correction it came from."""
    rng = np.random.default_rng(3)
    for lam, xi in ((1.0, 0.03), (2.33, 0.01), (0.5, 0.06)):
        ai, aj = 1.0, lam
        a = 0.5 * (ai + aj)
        big_r = rs.tangential_matrix(xi, ai, aj, 1.0, rs.CONSTANTS, 1.0)
        p = rs.relative_map(xi, ai, aj)
        sig = np.array([1.0, 1.0, a, a])
        k11, k12, k22 = rs._tangential_raw(xi, ai, aj, 1.0, rs.CONSTANTS, 1.0)
        k = np.array([[k11, k12], [k12, k22]])
        for _ in range(3):
            y = rng.normal(size=2)
            u_hat = (p / sig).T @ y  # in the row space of P̂
            u = u_hat / sig  # back to (U, Ω)
            q = p @ u
            assert q @ k @ q == pytest.approx(u @ big_r @ u, rel=1e-10)


def test_rigid_motions_are_the_null_space_of_the_relative_map():
    """(v_t, r) vanish for a translation and for a rotation of the pair about its centre."""
    ai, aj, xi = 1.0, 2.0, 0.1
    d = (ai + aj) * (1 + xi / 2)
    p = rs.relative_map(xi, ai, aj)
    translation = np.array([1.0, 1.0, 0.0, 0.0])
    # rotation Ω z about a point c on the line of centres: U_k = Ω z × (x_k − c), x along n
    c = 0.3
    rotation = np.array([-c, d - c, 1.0, 1.0])
    assert p @ translation == pytest.approx([0.0, 0.0], abs=1e-14)
    assert p @ rotation == pytest.approx([0.0, 0.0], abs=1e-14)


@pytest.mark.parametrize("xi", [0.01, 0.05, 0.2, 0.4])
def test_step_a_equal_spheres_is_the_current_leading_law(xi):
    """Equal spheres, step (a): the squeeze is the kernel's ν_n = (3/2) π η a²/h exactly;
    the rolling block is (3/5) π η a³ ln(a/h), the kernel's default lead; no coupling;
    s K11 (the force per v_t) is the Jeffrey–Onishi shear π η a ln(a/h) up to the O(ξ²)
    of the pair's rotation at a finite gap (here within ξ²/4)."""
    a = 0.025
    h = xi * a
    s = 2.0 / (2.0 + xi)
    kn = rs.squeeze_coefficient(h, a, a, ETA, rs.LEADING, 0.5, 1.0)
    k11, k12, k22 = rs.shear_rolling_coefficients(h, a, a, ETA, rs.LEADING, 0.5, 1.0)
    assert kn == pytest.approx(kl.normal_coefficient(ETA, a, h), rel=1e-12)
    assert k22 / (math.pi * ETA * a**3 * math.log(a / h)) == pytest.approx(0.6, rel=1e-12)
    assert abs(k12) <= 1e-12 * k11 * a
    cs = kl.shear_coefficient(ETA, a, h, kl.JEFFREY_ONISHI)
    assert abs(s * k11 / cs - 1.0) <= xi**2 / 4
    assert rs.twist_coefficient(h, a, a, ETA, rs.LEADING, 0.5, 1.0) == 0.0


@pytest.mark.parametrize("ratio, excess", [(1.4, 0.058), (2.0, 0.266), (2.33, 0.416)])
def test_step_a_unequal_spheres_reduced_radius(ratio, excess):
    """Step (a) is Reynolds' 6π η a_red²/h; the mean-radius ν_n of the kernel exceeds it
    by 5.8 %, 26.6 % and 41.6 % at radius ratios 1:1.4, 1:2, 1:2.33 (docs/model.md §4
    rounds the last to 42 %)."""
    ai, aj, h = 1.0e-3, ratio * 1.0e-3, 2.0e-5
    kn = rs.squeeze_coefficient(h, ai, aj, ETA, rs.LEADING, 0.5, 1.0)
    a_red = ai * aj / (ai + aj)
    assert kn == pytest.approx(6 * math.pi * ETA * a_red**2 / h, rel=1e-12)
    mean = kl.normal_coefficient(ETA, 0.5 * (ai + aj), h)
    assert mean / kn - 1.0 == pytest.approx(excess, abs=0.001)


def test_window_joins_value_and_slope():
    """window is 1 up to ξ_j, 0 from ξ_c on, and continuous with zero slope at both."""
    xj, xc, d = 0.2, 0.6, 1e-7
    assert rs.window(xj, xj, xc) == 1.0
    assert rs.window(xc, xj, xc) == 0.0
    assert rs.window(0.5 * (xj + xc), xj, xc) == pytest.approx(0.5)
    for x in (xj, xc):
        slope = (rs.window(x + d, xj, xc) - rs.window(x - d, xj, xc)) / (2 * d)
        assert abs(slope) < 1e-5


def test_squeeze_is_continuous_through_the_joins():
    ai, aj = 1.0e-3, 2.0e-3
    a = 0.5 * (ai + aj)
    for xi_join, xi_cut in JOINS:
        for x in (xi_join, xi_cut):
            lo = rs.squeeze_coefficient((x - 1e-7) * a, ai, aj, ETA, rs.CONSTANTS, xi_join,
                                        xi_cut)
            hi = rs.squeeze_coefficient((x + 1e-7) * a, ai, aj, ETA, rs.CONSTANTS, xi_join,
                                        xi_cut)
            assert hi == pytest.approx(lo, rel=1e-4, abs=1e-9 * ETA * a)


def test_bad_joins_and_ratios_raise():
    with pytest.raises(ValueError):
        rs.squeeze_coefficient(1e-5, 1e-3, 1e-3, ETA, rs.LOGS, 0.5, 1.5)
    with pytest.raises(ValueError):
        rs.squeeze_coefficient(1e-5, 1e-3, 1e-3, ETA, rs.LOGS, 0.6, 0.5)
    with pytest.raises(ValueError):
        rs.constants(20.0)


def random_pair(rng):
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    ai, aj = rng.uniform(0.5e-3, 1.5e-3, 2)
    d = (ai + aj) * (1 + rng.uniform(0.01, 0.3))
    return n, d, ai, aj


def test_pair_forces_balance_and_dissipate():
    """The documented 3D form: forces equal and opposite, no net torque about the origin,
    power −(k_n v_n² + (v_t, r)ᵀ K (v_t, r) + k_t (Δω·n)²) ≤ 0."""
    rng = np.random.default_rng(5)
    for _ in range(20):
        n, d, ai, aj = random_pair(rng)
        xi = 2 * (d - ai - aj) / (ai + aj)
        x_i = rng.normal(size=3)
        x_j = x_i + d * n
        v_i, v_j, w_i, w_j = rng.normal(size=(4, 3))
        kn = rs.squeeze_coefficient(xi * 0.5 * (ai + aj), ai, aj, ETA, rs.CONSTANTS, 0.5, 1.0)
        k11, k12, k22 = rs.shear_rolling_coefficients(xi * 0.5 * (ai + aj), ai, aj, ETA,
                                                      rs.CONSTANTS, 0.5, 1.0)
        kt = rs.twist_coefficient(xi * 0.5 * (ai + aj), ai, aj, ETA, rs.CONSTANTS, 0.5, 1.0)
        f, t_i, t_j = rs.pair_forces(n, d, ai, aj, v_j - v_i, w_i, w_j, kn, k11, k12, k22, kt)
        moment = np.cross(x_i, f) + np.cross(x_j, -f) + t_i + t_j
        assert np.abs(moment).max() <= 1e-12 * (np.abs(f).max() * d + np.abs(t_i).max())
        power = f @ v_i - f @ v_j + t_i @ w_i + t_j @ w_j
        s = (ai + aj) / d
        dv = v_j - v_i
        vt = s * (dv - (dv @ n) * n) - np.cross(ai * w_i + aj * w_j, n)
        dw = w_i - w_j
        r = np.cross(dw - (dw @ n) * n, n)
        quad = (kn * (dv @ n) ** 2 + k11 * vt @ vt + 2 * k12 * vt @ r + k22 * r @ r
                + kt * (dw @ n) ** 2)
        assert power == pytest.approx(-quad, rel=1e-10)
        assert power <= 0.0


def test_pair_forces_vanish_for_rigid_motions():
    """v_k = U + Ω × x_k, ω_k = Ω: Δv = Ω × (d n) whatever U, and nothing acts."""
    rng = np.random.default_rng(6)
    n, d, ai, aj = random_pair(rng)
    omega = rng.normal(size=3)
    f, t_i, t_j = rs.pair_forces(n, d, ai, aj, np.cross(omega, d * n), omega, omega,
                                 1.0, 2.0, 0.3, 1.0e-6, 0.5e-6)
    assert np.abs(f).max() < 1e-14
    assert np.abs(t_i).max() < 1e-14 and np.abs(t_j).max() < 1e-14


def test_pair_forces_match_the_projected_matrix():
    """For motions in one tangential plane (n = x, U along y, Ω along z) the 3D form gives
    −Pᵀ K P u, the matrix the coefficients were projected to."""
    ai, aj, xi = 1.0e-3, 2.0e-3, 0.03
    a = 0.5 * (ai + aj)
    d = (ai + aj) + xi * a
    k11, k12, k22 = rs.shear_rolling_coefficients(xi * a, ai, aj, ETA, rs.CONSTANTS, 0.5,
                                                  1.0)
    p = rs.relative_map(xi, ai, aj)
    k = np.array([[k11, k12], [k12, k22]])
    u = np.array([0.3, -0.7, 210.0, -95.0])  # U_i, U_j [m/s], Ω_i, Ω_j [rad/s]
    expected = -p.T @ k @ p @ u  # F_i,y, F_j,y, T_i,z, T_j,z
    n = np.array([1.0, 0.0, 0.0])
    f, t_i, t_j = rs.pair_forces(n, d, ai, aj, np.array([0.0, u[1] - u[0], 0.0]),
                                 np.array([0.0, 0.0, u[2]]), np.array([0.0, 0.0, u[3]]),
                                 0.0, k11, k12, k22, 0.0)
    assert [f[1], -f[1], t_i[2], t_j[2]] == pytest.approx(expected, rel=1e-10)
    assert abs(k12) > 0.01 * a * k11  # unequal spheres: the coupling is tested too
