"""Two-sphere lubrication corrections for the relative motion of a pair (docs/model.md
§4.2, "A more exact pair law"; the option hydrodynamics.resistance: the lubrication kernel
calls pair_law and squeeze, the engine's allocation-free path at the end of this module).

For two rigid spheres of radii a_1 = a_i, a_2 = a_j (λ = a_2/a_1), gap h and dimensionless
gap ξ = 2h/(a_1 + a_2) = h/a (a the mean radius), the exact two-sphere resistance is given
by Jeffrey & Onishi's (1984) scalar functions X^A, Y^A, Y^B, X^C, Y^C; their near-field
forms are

  X^A_11 = g1/ξ + g2 ln(1/ξ) + A^X_11(λ) + g3 ξ ln(1/ξ),   X^A_12 = −(g1/ξ + …) + A^X_12(λ)

and alike for the others, with the coefficients g_k(λ) of Jeffrey & Onishi 1984 as
corrected by Townsend (2018, arXiv:1802.08226) and the O(1) constants A(λ), B(λ), C(λ) of
the same papers' series (tabulated below). Everything here is normalised by sphere 1: the
force on 1 is 6π η a_1 (X_11 U_1 + X_12 U_2) along n, 4π η a_1² for the Y^B couplings and
8π η a_1³ for the torques; the entries of sphere 2 follow from λ → 1/λ (22 = λ^k · 11 at
1/λ, k = 1, 2, 3 for A, B, C; the B entries change sign with n).

The pair law is the *correction*: the two-sphere resistance minus the two one-body
resistances (6π η a, 8π η a³ on the diagonal), restricted to the relative motion, i.e.
the quadratic form of that correction on the six relative velocities of the pair,

  v_n = Δv·n (squeeze),   v_t = A/d (Δv − v_n n) − (a_i ω_i + a_j ω_j) × n (shear),
  r = Δω_⊥ × n (rolling),   Δω·n (twist),      Δv = v_j − v_i, Δω = ω_i − ω_j,

which vanish for every rigid motion of the pair. With velocities (v, a ω) (a the mean
radius, so that all entries have one unit) the law keeps the correction's quadratic form
on the orthogonal complement of the rigid motions: for the squeeze and twist pairs of
unknowns that is k = (c_11 + c_22 − 2 c_12)/4; for the shear–rolling block it is
K = Qᵀ C Q with Q = Pᵀ(P Pᵀ)⁻¹, P the map to (v_t, r). The singular terms annihilate the
rigid motions, so for them this is exact; for the O(1) terms it is the closest
relative-motion law. Forces are then equal and opposite and the pair exerts no net torque.

Steps: LEADING (a): the 1/ξ term of X^A and the ln(1/ξ) terms of Y^A, Y^B, Y^C with their
exact λ dependence (for X^A: 6π η a_red²/h, a_red = a_i a_j/(a_i + a_j)); LOGS (b): + the
ln(1/ξ) term of X^A and every ξ ln(1/ξ) term; CONSTANTS (c): + the O(1) terms, minus the
one-body values. X^C has no singular term, and its ξ ln(1/ξ) term is negative: the twist
correction is returned only at step (c) (0 before).

Joining: each coefficient is the expansion times window(ξ; ξ_j, ξ_c), 1 up to ξ_j
(`xi_join`), 0 from ξ_c (`xi_cut` ≤ 1) on and the cubic 1 − 3t² + 2t³ between, so that
value and slope are continuous at both ends; beyond ξ = 1, where the logarithms change
sign, nothing acts. The O(1) terms of the shear–rolling block carry a second window,
(CONSTANTS_JOIN, CONSTANTS_CUT): beyond about ξ = 0.2 the near-field Y^C_11 is too low
by enough to make that corrected block indefinite. Steps (a) and (b) are positive
semi-definite for every ξ < 1; with both windows step (c) is too, for λ in [1/4, 4].

Units: h, a_i, a_j [m], η [Pa s]; k_n, K_11 [N s/m], K_12 [N s], K_22, k_t [N m s].
"""

import math

import numpy as np
from numba import njit

LEADING = 0
LOGS = 1
CONSTANTS = 2

# O(1) constants of the near-field forms, normalised by sphere 1, at λ = 10^(2i/48 − 1),
# i = 0 … 48 (ln λ uniform on [−ln 10, ln 10]); columns X11A, X12A, Y11A, Y12A, Y11B, Y12B,
# Y11C, Y12C, X11C, X12C. Evaluated from the series of Jeffrey & Onishi (1984), with the
# recurrences and the expressions of the constants as corrected by Townsend (2018), summed
# to m = 100 (truncation error about 1e-4 at λ = 1/4 and 4, against m = 150; cubic
# interpolation in ln λ adds at most 1e-5); X^C from its closed form
# λ³/(1 + λ)³ ζ(3, λ/(1 + λ)) and −λ³/(1 + λ)³ ζ(3). At λ = 1: A^X_11 = 0.99542,
# ½(1 + λ) A^X_12 = −0.35015, A^Y_11 = 0.99832, C^Y_11 = 0.70283 (tests/test_resistance.py
# compares the near-field forms with exact two-sphere values).
_LN_LAMBDA_MAX = math.log(10.0)
_CONSTANTS = np.array([
    [1.0397403544, -0.0432739412, 0.9869413396, -0.0039654056, 0.0407643465,
     -0.0168908898, 0.9683306416, -0.0027348264, 1.0007149276, -0.0009031231],  # 0.100000
    [1.0437928764, -0.0483476673, 0.9884358032, -0.0083356240, 0.0417688963,
     -0.0140430731, 0.9660466296, -0.0031361600, 1.0009092060, -0.0011718570],  # 0.110069
    [1.0480979252, -0.0539486472, 0.9901231915, -0.0133214227, 0.0429062106,
     -0.0108095987, 0.9634498261, -0.0035838513, 1.0011517989, -0.0015168081],  # 0.121153
    [1.0526285708, -0.0601160217, 0.9919959804, -0.0189602444, 0.0442225034,
     -0.0071948197, 0.9604921526, -0.0040802133, 1.0014531168, -0.0019580799],  # 0.133352
    [1.0573420275, -0.0668873276, 0.9940403633, -0.0252842293, 0.0457728645,
     -0.0032167014, 0.9571209989, -0.0046268780, 1.0018252747, -0.0025204888],  # 0.146780
    [1.0621807853, -0.0743018449, 0.9962363826, -0.0323203465, 0.0476217628,
     0.0010913448, 0.9532789407, -0.0052244909, 1.0022822008, -0.0032344489],  # 0.161560
    [1.0670744732, -0.0824037820, 0.9985584656, -0.0400907923, 0.0498424120,
     0.0056803103, 0.9489036505, -0.0058723876, 1.0028396978, -0.0041369424],  # 0.177828
    [1.0719403440, -0.0912426706, 1.0009758266, -0.0486126687, 0.0525150259,
     0.0104867040, 0.9439282022, -0.0065683280, 1.0035154391, -0.0052725547],  # 0.195734
    [1.0766810252, -0.1008696558, 1.0034523353, -0.0578963422, 0.0557244411,
     0.0154337921, 0.9382818901, -0.0073083715, 1.0043288805, -0.0066945399],  # 0.215443
    [1.0811799724, -0.1113307622, 1.0059458822, -0.0679427725, 0.0595578097,
     0.0204317148, 0.9318915355, -0.0080869456, 1.0053010705, -0.0084658632],  # 0.237137
    [1.0852967049, -0.1226600161, 1.0084076795, -0.0787408721, 0.0641028873,
     0.0253759319, 0.9246830675, -0.0088971178, 1.0064543456, -0.0106601551],  # 0.261016
    [1.0888643163, -0.1348751630, 1.0107820094, -0.0902660054, 0.0694469527,
     0.0301445958, 0.9165830678, -0.0097310479, 1.0078118992, -0.0133624857],  # 0.287298
    [1.0916907419, -0.1479767869, 1.0130066291, -0.1024800374, 0.0756759035,
     0.0345963283, 0.9075200037, -0.0105806206, 1.0093972233, -0.0166698573],  # 0.316228
    [1.0935636816, -0.1619494296, 1.0150136163, -0.1153324475, 0.0828728999,
     0.0385699122, 0.8974250395, -0.0114383331, 1.0112334312, -0.0206912934],  # 0.348070
    [1.0942579793, -0.1767624021, 1.0167302048, -0.1287615815, 0.0911161523,
     0.0418866439, 0.8862325111, -0.0122985910, 1.0133424766, -0.0255473985],  # 0.383119
    [1.0935441482, -0.1923687581, 1.0180792297, -0.1426953349, 0.1004758942,
     0.0443550614, 0.8738802719, -0.0131596117, 1.0157443007, -0.0313692648],  # 0.421697
    [1.0911972774, -0.2087024824, 1.0189790567, -0.1570511416, 0.1110109485,
     0.0457770792, 0.8603101199, -0.0140261113, 1.0184559457, -0.0382966166],  # 0.464159
    [1.0870061553, -0.2256751661, 1.0193431164, -0.1717356171, 0.1227654314,
     0.0459544918, 0.8454684269, -0.0149128770, 1.0214906812, -0.0464751146],  # 0.510897
    [1.0807826812, -0.2431737062, 1.0190792588, -0.1866443208, 0.1357660279,
     0.0446951965, 0.8293069704, -0.0158492395, 1.0248571975, -0.0560527941],  # 0.562341
    [1.0723714704, -0.2610600623, 1.0180891159, -0.2016619021, 0.1500200618,
     0.0418189725, 0.8117838819, -0.0168843839, 1.0285589190, -0.0671756671],  # 0.618966
    [1.0616592187, -0.2791733626, 1.0162675792, -0.2166626026, 0.1655144008,
     0.0371629497, 0.7928645969, -0.0180934042, 1.0325934842, -0.0799826030],  # 0.681292
    [1.0485830944, -0.2973340899, 1.0135024449, -0.2315109106, 0.1822151452,
     0.0305868942, 0.7725227168, -0.0195839841, 1.0369524366, -0.0945996751],  # 0.749894
    [1.0331372994, -0.3153498333, 1.0096742959, -0.2460621654, 0.2000680608,
     0.0219782445, 0.7507407352, -0.0215035815, 1.0416211496, -0.1111342444],  # 0.825404
    [1.0153770127, -0.3330220689, 1.0046567322, -0.2601630437, 0.2189997489,
     0.0112566087, 0.7275106152, -0.0240469698, 1.0465790012, -0.1296691117],  # 0.908518
    [0.9954191660, -0.3501534912, 0.9983171130, -0.2736520127, 0.2389195744,
     -0.0016226817, 0.7028342176, -0.0274639663, 1.0517997903, -0.1502571129],  # 1.000000
    [0.9734398542, -0.3665554502, 0.9905179913, -0.2863599457, 0.2597223382,
     -0.0166663397, 0.6767235625, -0.0320671496, 1.0572523754, -0.1729165395],  # 1.100694
    [0.9496685935, -0.3820550452, 0.9811193858, -0.2981111191, 0.2812915977,
     -0.0338424602, 0.6492008852, -0.0382393762, 1.0629014988, -0.1976277385],  # 1.211528
    [0.9243800171, -0.3965013815, 0.9699819400, -0.3087247610, 0.3035033981,
     -0.0530814814, 0.6202984203, -0.0464409450, 1.0687087505, -0.2243311821],  # 1.333521
    [0.8978838167, -0.4097704571, 0.9569708351, -0.3180172094, 0.3262300338,
     -0.0742786364, 0.5900578491, -0.0572163678, 1.0746336167, -0.2529271986],  # 1.467799
    [0.8705136261, -0.4217681402, 0.9419600533, -0.3258045855, 0.3493433597,
     -0.0972976135, 0.5585293898, -0.0712008566, 1.0806345606, -0.2832774393],  # 1.615598
    [0.8426150697, -0.4324307948, 0.9248363140, -0.3319057527, 0.3727172718,
     -0.1219750973, 0.5257706114, -0.0891268234, 1.0866700785, -0.3152080250],  # 1.778279
    [0.8145325740, -0.4417234317, 0.9055019016, -0.3361452987, 0.3962293503,
     -0.1481259579, 0.4918451969, -0.1118308014, 1.0926996868, -0.3485141934],  # 1.957342
    [0.7865943810, -0.4496358680, 0.8838759445, -0.3383564276, 0.4197622764,
     -0.1755490541, 0.4568219668, -0.1402611125, 1.0986848002, -0.3829661656],  # 2.154435
    [0.7590961886, -0.4561782147, 0.8598945847, -0.3383839650, 0.4432061479,
     -0.2040337831, 0.4207744025, -0.1754862424, 1.1045894725, -0.4183158699],  # 2.371374
    [0.7322860568, -0.4613776592, 0.8335115607, -0.3360879709, 0.4664626829,
     -0.2333674170, 0.3837805938, -0.2187033111, 1.1103809839, -0.4543041267],  # 2.610157
    [0.7063554198, -0.4652782550, 0.8047011635, -0.3313483726, 0.4894511299,
     -0.2633427835, 0.3459230807, -0.2712456230, 1.1160302675, -0.4906678899],  # 2.872985
    [0.6814408506, -0.4679436876, 0.7734644222, -0.3240703330, 0.5121138157,
     -0.2937651353, 0.3072877705, -0.3345886011, 1.1215121782, -0.5271471740],  # 3.162278
    [0.6576369022, -0.4694600593, 0.7398366527, -0.3141889380, 0.5344178975,
     -0.3244566251, 0.2679613358, -0.4103548872, 1.1268056139, -0.5634913506],  # 3.480701
    [0.6350132133, -0.4699334407, 0.7038916546, -0.3016709936, 0.5563506326,
     -0.3552573129, 0.2280273613, -0.5003217038, 1.1318935063, -0.5994645745],  # 3.831187
    [0.6136242286, -0.4694779315, 0.6657374329, -0.2865122959, 0.5779089124,
     -0.3860232385, 0.1875625961, -0.6064353658, 1.1367626997, -0.6348501828],  # 4.216965
    [0.5935030023, -0.4681954680, 0.6255021553, -0.2687310154, 0.5990882186,
     -0.4166239752, 0.1466351592, -0.7308371495, 1.1414037416, -0.6694539892],  # 4.641589
    [0.5746420148, -0.4661560465, 0.5833157168, -0.2483606552, 0.6198780233,
     -0.4469426865, 0.1053057835, -0.8759006202, 1.1458106048, -0.7031064755],  # 5.108970
    [0.5569760358, -0.4633905198, 0.5392970000, -0.2254470928, 0.6402673574,
     -0.4768799546, 0.0636314126, -1.0442745872, 1.1499803635, -0.7356639402],  # 5.623413
    [0.5403840928, -0.4599030225, 0.4935548958, -0.2000518977, 0.6602572044,
     -0.5063593682, 0.0216689202, -1.2389220318, 1.1539128417, -0.7670087104],  # 6.189658
    [0.5247157041, -0.4556980581, 0.4462024121, -0.1722594488, 0.6798707495,
     -0.5353305595, -0.0205234023, -1.4631472900, 1.1576102509, -0.7970485564],  # 6.812921
    [0.5098288212, -0.4508065653, 0.3973737372, -0.1421817745, 0.6991532022,
     -0.5637662832, -0.0628875396, -1.7206116783, 1.1610768288, -0.8257154602],  # 7.498942
    [0.4956173785, -0.4452943917, 0.3472313487, -0.1099555807, 0.7181599094,
     -0.5916539620, -0.1053697970, -2.0153476837, 1.1643184925, -0.8529638960],  # 8.254042
    [0.4820127004, -0.4392470553, 0.2959565760, -0.0757306092, 0.7369396353,
     -0.6189861287, -0.1479254906, -2.3517881968, 1.1673425115, -0.8787687679],  # 9.085176
    [0.4689602966, -0.4327394116, 0.2437278018, -0.0396540562, 0.7555232797,
     -0.6457553613, -0.1905229424, -2.7348263505, 1.1701572073, -0.9031231429],  # 10.000000
])


@njit(cache=True)
def constants(lam):
    """The ten O(1) constants [10] (columns of _CONSTANTS) at the size ratio λ = a_2/a_1:
    cubic Lagrange interpolation in ln λ. λ must lie in [1/10, 10], the table's range (the
    near-field forms need ξ ≪ min(λ, 1/λ); the joins below are checked for [1/4, 4])."""
    return np.array(_constants(lam))


@njit(cache=True)
def _constants(lam):
    """constants(λ) as a tuple of ten floats (no allocation: the engine's pair loop)."""
    if not 0.1 * (1.0 - 1e-12) <= lam <= 10.0 * (1.0 + 1e-12):
        raise ValueError("size ratio a_j/a_i outside [1/10, 10]")
    n = _CONSTANTS.shape[0]
    x = (math.log(lam) + _LN_LAMBDA_MAX) / (2.0 * _LN_LAMBDA_MAX) * (n - 1)
    x = min(max(x, 0.0), n - 1.0)
    i0 = min(max(int(x) - 1, 0), n - 4)  # x ≥ 0: int is the floor
    c0 = c1 = c2 = c3 = c4 = c5 = c6 = c7 = c8 = c9 = 0.0
    for k in range(4):
        w = 1.0
        for m in range(4):
            if m != k:
                w *= (x - (i0 + m)) / (k - m)
        row = _CONSTANTS[i0 + k]
        c0 += w * row[0]
        c1 += w * row[1]
        c2 += w * row[2]
        c3 += w * row[3]
        c4 += w * row[4]
        c5 += w * row[5]
        c6 += w * row[6]
        c7 += w * row[7]
        c8 += w * row[8]
        c9 += w * row[9]
    return c0, c1, c2, c3, c4, c5, c6, c7, c8, c9


@njit(cache=True)
def _sphere_one(xi, lam, step, weight):
    """The correction scalars normalised by sphere 1, at ratio λ, up to `step`, the O(1)
    terms (minus the one-body values) multiplied by `weight` (1 but in a join):
    (X11A, X12A, Y11A, Y12A, Y11B, Y12B, Y11C, Y12C, X11C, X12C), a tuple. Coefficients g_k:
    Jeffrey & Onishi 1984 eqs. 3.17, 4.16, 5.6, 7.10, corrected by Townsend 2018."""
    lg = math.log(1.0 / xi)
    p1 = 1.0 + lam
    xa1 = 2.0 * lam**2 / p1**3
    xa2 = lam * (1.0 + 7.0 * lam + lam**2) / (5.0 * p1**3)
    xa3 = (1.0 + 18.0 * lam - 29.0 * lam**2 + 18.0 * lam**3 + lam**4) / (42.0 * p1**3)
    ya2 = 4.0 * lam * (2.0 + lam + 2.0 * lam**2) / (15.0 * p1**3)
    ya3 = 2.0 * (16.0 - 45.0 * lam + 58.0 * lam**2 - 45.0 * lam**3 + 16.0 * lam**4) / (
        375.0 * p1**3)
    yb2 = -lam * (4.0 + lam) / (5.0 * p1**2)
    yb3 = -(32.0 - 33.0 * lam + 83.0 * lam**2 + 43.0 * lam**3) / (250.0 * p1**2)
    yc2 = 2.0 * lam / (5.0 * p1)
    yc3 = (8.0 + 6.0 * lam + 33.0 * lam**2) / (125.0 * p1)
    yc4 = lam**2 / (10.0 * p1)
    yc5 = lam * (43.0 - 24.0 * lam + 43.0 * lam**2) / (500.0 * p1)
    xc3 = lam**2 / (4.0 * p1)
    xa = xa1 / xi
    ya = ya2 * lg
    yb = yb2 * lg
    yc11 = yc2 * lg
    yc12 = yc4 * lg
    xc = 0.0
    if step >= LOGS:
        xa += xa2 * lg + xa3 * xi * lg
        ya += ya3 * xi * lg
        yb += yb3 * xi * lg
        yc11 += yc3 * xi * lg
        yc12 += yc5 * xi * lg
        xc -= xc3 * xi * lg
    out = (xa, -xa, ya, -ya, yb, -yb, yc11, yc12, xc, -xc)
    if step >= CONSTANTS and weight > 0.0:
        return _with_constants(out, _constants(lam), weight)
    return out


@njit(cache=True)
def scalars(xi, lam, step, weight=1.0):
    """The sixteen correction scalars of the pair, all normalised by sphere 1 (module
    docstring), at dimensionless gap ξ > 0 and ratio λ = a_2/a_1, up to `step`:
    (X11A, X12A, X22A, Y11A, Y12A, Y22A, Y11B, Y12B, Y21B, Y22B, Y11C, Y12C, Y22C,
    X11C, X12C, X22C), the O(1) terms times `weight`. Sphere 2's entries are sphere 1's at 1/λ, times λ, λ², λ³ for A, B,
    C, with the sign of the B entries reversed (n seen from sphere 2 is −n)."""
    one = _sphere_one(xi, lam, step, weight)
    two = _sphere_one(xi, 1.0 / lam, step, weight)
    return np.array([
        one[0], one[1], lam * two[0],
        one[2], one[3], lam * two[2],
        one[4], one[5], -lam**2 * two[5], -lam**2 * two[4],
        one[6], one[7], lam**3 * two[6],
        one[8], one[9], lam**3 * two[8],
    ])


@njit(cache=True)
def tangential_matrix(xi, ai, aj, eta, step, weight=1.0):
    """The 4×4 correction resistance [SI] on (U_1, U_2, Ω_1, Ω_2) for one tangential
    direction (n = x: U along y, Ω along z; force and torque on the spheres are −R u).
    Y^A entries 6π η a_1, Y^B entries 4π η a_1², Y^C entries 8π η a_1³; O(1) terms times
    `weight`."""
    s = scalars(xi, aj / ai, step, weight)
    fa = 6.0 * math.pi * eta * ai
    fb = 4.0 * math.pi * eta * ai**2
    fc = 8.0 * math.pi * eta * ai**3
    r = np.empty((4, 4))
    r[0, 0] = fa * s[3]
    r[0, 1] = fa * s[4]
    r[1, 1] = fa * s[5]
    r[0, 2] = -fb * s[6]
    r[0, 3] = -fb * s[8]
    r[1, 2] = -fb * s[7]
    r[1, 3] = -fb * s[9]
    r[2, 2] = fc * s[10]
    r[2, 3] = fc * s[11]
    r[3, 3] = fc * s[12]
    for p in range(4):
        for q in range(p):
            r[p, q] = r[q, p]
    return r


@njit(cache=True)
def relative_map(xi, ai, aj):
    """P [2, 4]: (v_t, r) = P (U_1, U_2, Ω_1, Ω_2) for one tangential direction (n = x,
    U along y, Ω along z): v_t = s (U_2 − U_1) − a_1 Ω_1 − a_2 Ω_2, s = A/d = 2/(2 + ξ),
    r = Ω_1 − Ω_2. Its null space is the rigid motions of the pair in that plane."""
    s = 2.0 / (2.0 + xi)
    p = np.zeros((2, 4))
    p[0, 0] = -s
    p[0, 1] = s
    p[0, 2] = -ai
    p[0, 3] = -aj
    p[1, 2] = 1.0
    p[1, 3] = -1.0
    return p


@njit(cache=True)
def _tangential_raw(xi, ai, aj, eta, step, weight):
    """(K11 [N s/m], K12 [N s], K22 [N m s]) of the expansion: K = Qᵀ R Q in the metric of
    (U, a Ω), a the mean radius, Q = Pᵀ (P Pᵀ)⁻¹ (module docstring)."""
    a = 0.5 * (ai + aj)
    r = tangential_matrix(xi, ai, aj, eta, step, weight)
    p = relative_map(xi, ai, aj)
    sigma = np.array([1.0, 1.0, a, a])
    # scaled: P̂ = P S⁻¹ on û = S u, R̂ = S⁻¹ R S⁻¹, S = diag(1, 1, a, a)
    ph = np.empty((2, 4))
    for k in range(4):
        ph[0, k] = p[0, k] / sigma[k]
        ph[1, k] = p[1, k] / sigma[k]
    m00 = np.sum(ph[0] * ph[0])
    m01 = np.sum(ph[0] * ph[1])
    m11 = np.sum(ph[1] * ph[1])
    det = m00 * m11 - m01 * m01
    q = np.empty((4, 2))
    for k in range(4):
        q[k, 0] = (ph[0, k] * m11 - ph[1, k] * m01) / det
        q[k, 1] = (-ph[0, k] * m01 + ph[1, k] * m00) / det
    kk = np.zeros((2, 2))
    for u in range(2):
        for w in range(2):
            acc = 0.0
            for k in range(4):
                for m in range(4):
                    acc += q[k, u] * r[k, m] / (sigma[k] * sigma[m]) * q[m, w]
            kk[u, w] = acc
    return kk[0, 0], 0.5 * (kk[0, 1] + kk[1, 0]), kk[1, 1]


# The O(1) terms of the shear–rolling block are used up to CONSTANTS_JOIN and joined to 0 at
# CONSTANTS_CUT (in ξ): beyond about ξ = 0.2 (λ = 1), 0.17 (λ = 2.33 or 1/2.33) and 0.085
# (λ = 4) the near-field Y^C_11 falls below its exact value by enough to make the corrected
# block indefinite; below CONSTANTS_CUT it is positive definite for every λ in [1/4, 4].
CONSTANTS_JOIN = 0.04
CONSTANTS_CUT = 0.08


@njit(cache=True, inline="always")
def window(xi, xi_join, xi_cut):
    """1 for ξ ≤ ξ_j, 0 for ξ ≥ ξ_c, 1 − 3t² + 2t³ between (t = (ξ − ξ_j)/(ξ_c − ξ_j)):
    value and slope continuous at both ends."""
    if xi <= xi_join:
        return 1.0
    if xi >= xi_cut:
        return 0.0
    t = (xi - xi_join) / (xi_cut - xi_join)
    return 1.0 - t * t * (3.0 - 2.0 * t)


@njit(cache=True)
def _check_join(xi_join, xi_cut):
    if not 0.0 < xi_join < xi_cut <= 1.0:
        raise ValueError("need 0 < xi_join < xi_cut <= 1")


@njit(cache=True)
def squeeze_coefficient(h, ai, aj, eta, step, xi_join, xi_cut):
    """k_n [N s/m] of the relative normal motion: force k_n (Δv·n) n on i, the opposite on
    j. h > 0 [m] the (regularised) gap; step LEADING, LOGS or CONSTANTS; the expansion
    times window(ξ, ξ_j, ξ_c), ξ_j = xi_join, ξ_c = xi_cut ≤ 1 (in units of the mean
    radius; 0 from ξ_c on)."""
    _check_join(xi_join, xi_cut)
    xi = 2.0 * h / (ai + aj)
    w = window(xi, xi_join, xi_cut)
    if w == 0.0:
        return 0.0
    s = scalars(xi, aj / ai, step, 1.0)
    return w * 6.0 * math.pi * eta * ai * (s[0] + s[2] - 2.0 * s[1]) / 4.0


@njit(cache=True)
def twist_coefficient(h, ai, aj, eta, step, xi_join, xi_cut):
    """k_t [N m s] of the relative twist: torque −k_t (Δω·n) n on i, the opposite on j.
    0 before step CONSTANTS: X^C has no singular term and its ξ ln(1/ξ) term is negative.
    Arguments as squeeze_coefficient."""
    _check_join(xi_join, xi_cut)
    if step < CONSTANTS:
        return 0.0
    xi = 2.0 * h / (ai + aj)
    w = window(xi, xi_join, xi_cut)
    if w == 0.0:
        return 0.0
    s = scalars(xi, aj / ai, step, 1.0)
    return w * 8.0 * math.pi * eta * ai**3 * (s[13] + s[15] - 2.0 * s[14]) / 4.0


@njit(cache=True)
def shear_rolling_coefficients(h, ai, aj, eta, step, xi_join, xi_cut):
    """(K11 [N s/m], K12 [N s], K22 [N m s]) of the shear–rolling block on (v_t, r),
    r = Δω_⊥ × n: with G_t = K11 v_t + K12 r and G_r = K12 v_t + K22 r, the force on i is
    s G_t (s = A/d), on j −s G_t; the torques are a_i n × G_t − n × G_r on i and
    a_j n × G_t + n × G_r on j. The expansion times window(ξ, ξ_j, ξ_c), its O(1) terms
    also times window(ξ, CONSTANTS_JOIN, CONSTANTS_CUT). Arguments as squeeze_coefficient."""
    _check_join(xi_join, xi_cut)
    xi = 2.0 * h / (ai + aj)
    w = window(xi, xi_join, xi_cut)
    if w == 0.0:
        return 0.0, 0.0, 0.0
    k11, k12, k22 = _tangential_raw(xi, ai, aj, eta, step,
                                    window(xi, CONSTANTS_JOIN, CONSTANTS_CUT))
    return w * k11, w * k12, w * k22


@njit(cache=True)
def pair_forces(n, d, ai, aj, dv, omega_i, omega_j, kn, k11, k12, k22, kt):
    """Force on i [3] (j receives its opposite) and torques on i and j [3] of the relative
    law with coefficients (kn, K11, K12, K22, kt): n [3] unit normal from i to j, d [m]
    the centre distance, dv = v_j − v_i [m/s], omega_i, omega_j [rad/s]. The reference
    form for a kernel that uses these coefficients (module docstring)."""
    s = (ai + aj) / d
    vn = dv[0] * n[0] + dv[1] * n[1] + dv[2] * n[2]
    w = ai * omega_i + aj * omega_j
    vt = s * (dv - vn * n) - np.cross(w, n)
    dw = omega_i - omega_j
    wn = dw[0] * n[0] + dw[1] * n[1] + dw[2] * n[2]
    r = np.cross(dw - wn * n, n)
    gt = k11 * vt + k12 * r
    gr = k12 * vt + k22 * r
    ngt = np.cross(n, gt)
    ngr = np.cross(n, gr)
    force_i = kn * vn * n + s * gt
    torque_i = ai * ngt - ngr - kt * wn * n
    torque_j = aj * ngt + ngr + kt * wn * n
    return force_i, torque_i, torque_j


# -- the engine's path: the same coefficients, allocation-free, with the engine's join ------

# The join the engine uses (hydrodynamics.resistance, docs/model.md §4.2): each coefficient
# is the expansion up to ξ = ENGINE_XI_JOIN, joined to 0 at ξ = ENGINE_XI_CUT (h = a, where
# the logarithms change sign and the law above's rolling and twist stop too).
ENGINE_XI_JOIN = 0.5
ENGINE_XI_CUT = 1.0


@njit(cache=True)
def squeeze(h, ai, aj, eta, step):
    """squeeze_coefficient(h, ai, aj, eta, step, ENGINE_XI_JOIN, ENGINE_XI_CUT) [N s/m],
    computed without arrays (the per-pair call of the lubrication kernel)."""
    xi = 2.0 * h / (ai + aj)
    w = window(xi, ENGINE_XI_JOIN, ENGINE_XI_CUT)
    if w == 0.0:
        return 0.0
    lam = aj / ai
    return _squeeze_of(w, eta, ai, lam, _sphere_one(xi, lam, step, 1.0),
                       _sphere_one(xi, 1.0 / lam, step, 1.0))


@njit(cache=True, inline="always")
def _squeeze_of(w, eta, ai, lam, o1, o2):
    """k_n [N s/m] of squeeze_coefficient from both spheres' scalars o1, o2 of _sphere_one
    (with their O(1) terms at step CONSTANTS) and the window w (squeeze and pair_law)."""
    return w * 6.0 * math.pi * eta * ai * (o1[0] + lam * o2[0] - 2.0 * o1[1]) / 4.0


@njit(cache=True, inline="always")
def _with_constants(o, c, weight):
    """The scalars o of _sphere_one without O(1) terms plus the constants c (_constants)
    times `weight`, minus the one-body resistances (1 on the diagonal of A and C)."""
    return (o[0] + weight * (c[0] - 1.0), o[1] + weight * c[1], o[2] + weight * (c[2] - 1.0),
            o[3] + weight * c[3], o[4] + weight * c[4], o[5] + weight * c[5],
            o[6] + weight * (c[6] - 1.0), o[7] + weight * c[7], o[8] + weight * (c[8] - 1.0),
            o[9] + weight * c[9])


@njit(cache=True)
def pair_law(h, ai, aj, eta, step):
    """(k_n [N s/m], K11 [N s/m], K12 [N s], K22 [N m s], k_t [N m s]) at the gap h [m]:
    squeeze_coefficient, shear_rolling_coefficients and twist_coefficient with the engine's
    join (ENGINE_XI_JOIN, ENGINE_XI_CUT), in one pass and without arrays (the lubrication
    kernel's per-pair call): the scalar functions of both spheres once, the projection
    K = Qᵀ R̂ Q of _tangential_raw written out."""
    xi = 2.0 * h / (ai + aj)
    w = window(xi, ENGINE_XI_JOIN, ENGINE_XI_CUT)
    if w == 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0
    lam = aj / ai
    one = _sphere_one(xi, lam, step, 0.0)  # weight 0: the expansion without O(1) terms
    two = _sphere_one(xi, 1.0 / lam, step, 0.0)
    o1, o2, t1, t2 = one, two, one, two  # squeeze and twist (weight 1), tangential (wc)
    if step >= CONSTANTS:
        c1 = _constants(lam)
        c2 = _constants(1.0 / lam)
        o1 = _with_constants(one, c1, 1.0)
        o2 = _with_constants(two, c2, 1.0)
        wc = window(xi, CONSTANTS_JOIN, CONSTANTS_CUT)
        if wc > 0.0:
            t1 = _with_constants(one, c1, wc)
            t2 = _with_constants(two, c2, wc)
    kn = _squeeze_of(w, eta, ai, lam, o1, o2)
    kt = 0.0
    if step >= CONSTANTS:
        kt = w * 8.0 * math.pi * eta * ai**3 * (o1[8] + lam**3 * o2[8] - 2.0 * o1[9]) / 4.0
    a = 0.5 * (ai + aj)
    fa = 6.0 * math.pi * eta * ai
    fb = 4.0 * math.pi * eta * ai**2 / a
    fc = 8.0 * math.pi * eta * ai**3 / (a * a)
    # R̂ = S⁻¹ R S⁻¹ on (U_1, U_2, a Ω_1, a Ω_2) (tangential_matrix, scalars' entries)
    r00 = fa * t1[2]
    r01 = fa * t1[3]
    r11 = fa * lam * t2[2]
    r02 = -fb * t1[4]
    r03 = -fb * (-lam**2 * t2[5])
    r12 = -fb * t1[5]
    r13 = -fb * (-lam**2 * t2[4])
    r22 = fc * t1[6]
    r23 = fc * t1[7]
    r33 = fc * lam**3 * t2[6]
    # P̂ = P S⁻¹: rows (−s, s, −a_1/a, −a_2/a) and (0, 0, 1/a, −1/a); Q = P̂ᵀ (P̂ P̂ᵀ)⁻¹
    s = 2.0 / (2.0 + xi)
    p00, p01, p02, p03 = -s, s, -ai / a, -aj / a
    p12, p13 = 1.0 / a, -1.0 / a
    m00 = p00 * p00 + p01 * p01 + p02 * p02 + p03 * p03
    m01 = p02 * p12 + p03 * p13
    m11 = p12 * p12 + p13 * p13
    det = m00 * m11 - m01 * m01
    q00, q01 = p00 * m11 / det, -p00 * m01 / det
    q10, q11 = p01 * m11 / det, -p01 * m01 / det
    q20, q21 = (p02 * m11 - p12 * m01) / det, (-p02 * m01 + p12 * m00) / det
    q30, q31 = (p03 * m11 - p13 * m01) / det, (-p03 * m01 + p13 * m00) / det
    # R̂ Q, column by column, then Qᵀ (R̂ Q)
    t00 = r00 * q00 + r01 * q10 + r02 * q20 + r03 * q30
    t10 = r01 * q00 + r11 * q10 + r12 * q20 + r13 * q30
    t20 = r02 * q00 + r12 * q10 + r22 * q20 + r23 * q30
    t30 = r03 * q00 + r13 * q10 + r23 * q20 + r33 * q30
    t01 = r00 * q01 + r01 * q11 + r02 * q21 + r03 * q31
    t11 = r01 * q01 + r11 * q11 + r12 * q21 + r13 * q31
    t21 = r02 * q01 + r12 * q11 + r22 * q21 + r23 * q31
    t31 = r03 * q01 + r13 * q11 + r23 * q21 + r33 * q31
    k11 = q00 * t00 + q10 * t10 + q20 * t20 + q30 * t30
    k12 = 0.5 * (q00 * t01 + q10 * t11 + q20 * t21 + q30 * t31
                 + q01 * t00 + q11 * t10 + q21 * t20 + q31 * t30)
    k22 = q01 * t01 + q11 * t11 + q21 * t21 + q31 * t31
    return kn, w * k11, w * k12, w * k22, kt
