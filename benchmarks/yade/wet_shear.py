# -*- coding: utf-8 -*-
"""
YADE cost benchmark: a dense suspension sheared between two rough plates, with
the lubrication of PeriodicFlowEngine and, optionally, its pore-pressure (PFV)
coupling. The set-up is suspsim's reference one; see README.md for the mapping.

Run (one OpenMP thread, no GUI, exit when done):

    N=1000 yade -j1 -n -x wet_shear.py                 # lubrication only
    N=1000 PFV=1 yade -j1 -n -x wet_shear.py           # + pore pressure
    N=1000 PFV=1 MESH=1000 yade -j1 -n -x wet_shear.py # re-mesh every 1000 steps
    yade -j1 -n -x wet_shear.py 8000                   # N as first script argument

Environment variables (defaults in brackets):
    N           number of spheres, the glued layers included          [1000]
    PFV         1: pore pressure on (pressureForce), 0: lubrication only [0]
    LUB         1: normal + shear lubrication, 0: dry (contacts only;
                no flow engine unless PFV=1)                          [1]
    MESH        meshUpdateInterval, steps between re-triangulations   [50]
    STEPS       timed steps per window; default max(1000, 3*MESH) for
                N <= 2000, else max(300, 3*MESH)
    REPEAT      timed windows, run back to back; the lowest is kept  [2]
    WARM        untimed shear steps before the first window          [200]
    TSTEPS      steps of a last run with O.timingEnabled for the
                per-engine breakdown (0: none)          [max(200, MESH+1)]
    IV, INERTIAL  viscous and inertial numbers                  [0.2, 0.14]
    P0          normal stress on the top plate, Pa                   [750]
    ALPHA       permeabilityFactor                                   [100]
    DTF         dt = DTF * PWaveTimeStep() during shear              [0.2]
    BODYSTRESS  1: also viscousShearBodyStress/viscousNormalBodyStress
                (per-body lubrication stresses, as for stress output) [0]
    VCONTROL    "rate": plate speed V = gamma_dot * H(t), reset every 10 steps
                (suspsim's default constant_shear_rate); "fixed": V = gamma_dot * H
                at the start of the shear                            [rate]
    SEED        makeCloud seed                                         [1]
    CACHE       folder of the compacted packings (O.save)
                                                [../../results/bench/yade]

Physics (parameters and their suspsim counterparts are listed in README.md):
  * radii uniform in [0.015, 0.035] m, rho = 2500 kg/m^3, no gravity;
    FrictMat young = kappa = 5e5 Pa, poisson = 0.5 (k_s/k_n), friction 30 deg
    during shear (5 deg during compaction); Law2_ScGeom_FrictPhys_CundallStrack
  * periodic cell in x (flow) and z (vorticity); two boxes bound the sample in
    y, the layer of spheres within eps_r*a of each box is glued to it; the
    bottom plate moves at -V/2, the top plate (box + its glued spheres, one
    clump) at +V/2 and is free in y under a constant force -P0*S, its mass that
    of its glued layer; V = gamma_dot * H(t) (VCONTROL=rate) or its start value
  * PeriodicFlowEngine: viscosity eta = IV*P0/gamma_dot, eps = eps_r = 0.035
    (lubrication gap max(h,0) + 2 eps a: suspsim's offset mode), stiffness =
    kappa (visco-elastic normal lubrication), normalLubrication, viscousShear
    and shearLubrication on (shearLubrication selects the Frankel-Acrivos
    force), pumpTorque (rolling) and twistTorque off; pressureForce = PFV;
    top drained (p = 0), bottom no-flux, x and z periodic
"""
import os, sys, time, math

from yade import pack, utils, timing
from yade.wrapper import *  # noqa (engines are also in the yade namespace)
from yade.minieigenHP import Vector3, Matrix3


def _arg(name, default, conv):
    v = os.environ.get(name)
    return conv(v) if v not in (None, "") else default


# ---- parameters ---------------------------------------------------------
N = _arg("N", 1000, int)
if len(sys.argv) > 1:
    try:
        N = int(sys.argv[1])
    except ValueError:
        pass
PFV = bool(_arg("PFV", 0, int))
LUB = bool(_arg("LUB", 1, int))
MESH = _arg("MESH", 50, int)
STEPS = _arg("STEPS", max(1000, 3 * MESH) if N <= 2000 else max(300, 3 * MESH), int)
REPEAT = _arg("REPEAT", 2, int)
WARM = _arg("WARM", 200, int)
TSTEPS = _arg("TSTEPS", max(200, MESH + 1), int)
IV = _arg("IV", 0.2, float)
INERTIAL = _arg("INERTIAL", 0.14, float)
P0 = _arg("P0", 750.0, float)
ALPHA = _arg("ALPHA", 100.0, float)
DTF = _arg("DTF", 0.2, float)
BODYSTRESS = bool(_arg("BODYSTRESS", 0, int))
SEED = _arg("SEED", 1, int)
VCONTROL = _arg("VCONTROL", "rate", str).lower()
if VCONTROL not in ("rate", "fixed"):
    raise ValueError("VCONTROL must be rate or fixed")
# (under `yade -x`, __file__ is /usr/bin/yade: the default is relative to the working folder)
_up = "../.." if os.getcwd().rstrip("/").endswith("benchmarks/yade") else "."
CACHE = _arg("CACHE", os.path.join(_up, "results", "bench", "yade"), str)

RMIN, RMAX = 0.015, 0.035
RMEAN, RFUZZ = 0.5 * (RMIN + RMAX), (RMAX - RMIN) / (RMAX + RMIN)  # 0.025, 0.4
RHO = 2500.0
KAPPA = 5e5           # Pa; Ip2_FrictMat gives k_n = 2 E a1 a2/(a1+a2) = kappa * 2 a1 a2/(a1+a2)
KS_KN = 0.5
FRIC, COMP_FRIC = 30.0, 5.0      # degrees, shear and compaction
EPS_R = 0.035                    # roughness over radius
HEIGHT_RATIO, PHI_EST, PHI0 = 18.0, 0.6, 0.3   # as suspsim's geometry/compaction defaults
THICK = 0.02                     # box (plate) thickness, m
MARGIN = 0.3                     # empty space between the plates and the y faces of the cell, m
GDOT = INERTIAL / (2 * RMEAN * math.sqrt(RHO / P0))   # I = gamma_dot d sqrt(rho/P)
ETA = IV * P0 / GDOT
WET = LUB or PFV

print("=" * 70)
print("wet_shear.py N=%d LUB=%d PFV=%d MESH=%d STEPS=%d REPEAT=%d WARM=%d DTF=%g BODYSTRESS=%d "
      "SEED=%d VCONTROL=%s  gamma_dot=%.4f 1/s eta=%.3f Pa s alpha=%g"
      % (N, LUB, PFV, MESH, STEPS, REPEAT, WARM, DTF, BODYSTRESS, SEED, VCONTROL, GDOT, ETA,
         ALPHA))
print("OMP threads: %s" % os.environ.get("OMP_NUM_THREADS", "?"))

# masks: free spheres 1, bottom glued spheres 1|2 (same mask with the bit of
# avoidSelfInteractionMask: no contacts among them); top glued spheres are one clump
M_FREE, M_BOT, M_SELF = 1, 3, 2
BOT, TOP = 0, 1                  # body ids of the boxes (the flow engine's wallIds)


def engines_contacts():
    """ForceResetter, collider and contact loop: the start of both engine lists."""
    return [
        ForceResetter(),
        InsertionSortCollider([Bo1_Sphere_Aabb(), Bo1_Box_Aabb()], allowBiggerThanPeriod=True,
                              avoidSelfInteractionMask=M_SELF, label="collider"),
        InteractionLoop(
            [Ig2_Sphere_Sphere_ScGeom(), Ig2_Box_Sphere_ScGeom()],
            [Ip2_FrictMat_FrictMat_FrictPhys()],
            [Law2_ScGeom_FrictPhys_CundallStrack()], label="iloop"),
    ]


def engines_compaction():
    return engines_contacts() + [
        PyRunner(command="cap_plate_speed()", iterPeriod=1, label="capper"),
        NewtonIntegrator(damping=0.4, label="newton", gravity=Vector3(0, 0, 0)),
    ]


def top_contact_force():
    """y force of the spheres on the top box (its contacts only), N."""
    f = 0.0
    for i in O.interactions.withBody(TOP):
        if i.isReal:
            sgn = 1.0 if i.id1 == TOP else -1.0   # phys force acts on id2; id1 gets minus
            f -= sgn * (i.phys.normalForce[1] + i.phys.shearForce[1])
    return f


def cap_plate_speed():
    # compaction: the top box falls under -P0*S; cap its speed so that it does not hit
    # the loose packing hard (suspsim caps the plate at 0.05 a sqrt(kappa a/m) too)
    v = O.bodies[TOP].state.vel
    if abs(v[1]) > VMAX:
        O.bodies[TOP].state.vel = Vector3(0, math.copysign(VMAX, v[1]), 0)


# ---- geometry -------------------------------------------------------------
mean_r3 = (RMAX ** 4 - RMIN ** 4) / (4 * (RMAX - RMIN))
m_mean = RHO * 4.0 / 3.0 * math.pi * RMEAN ** 3
VMAX = 0.05 * RMEAN * math.sqrt(KAPPA * RMEAN / m_mean)
Vs = N * 4.0 / 3.0 * math.pi * mean_r3
H_TARGET = HEIGHT_RATIO * RMEAN
L = math.sqrt(Vs / (PHI_EST * H_TARGET))       # plate side, as suspsim sizes it
H0 = Vs / (PHI0 * L * L)                       # loose height
cache = os.path.join(CACHE, "wet_N%d_seed%d.yade.gz" % (N, SEED))

if os.path.exists(cache):
    O.load(cache)
    print("loaded compacted packing %s" % cache)
else:
    O.reset()
    O.periodic = True
    O.cell.hSize = Matrix3(L, 0, 0, 0, H0 + 2 * MARGIN + 2 * THICK + 2 * RMAX, 0, 0, 0, L)
    grain = O.materials.append(FrictMat(young=KAPPA, poisson=KS_KN, density=RHO,
                                        frictionAngle=math.radians(COMP_FRIC), label="grain"))
    # the top box is part of the top plate's clump: give it a negligible mass so that the
    # plate's mass is that of its glued layer (suspsim's default plate mass)
    wall = O.materials.append(FrictMat(young=KAPPA, poisson=KS_KN, density=1e-6,
                                       frictionAngle=math.radians(COMP_FRIC), label="wall"))
    yb = MARGIN + THICK                        # surface of the bottom plate
    # keep every sphere's bounding box off the boxes at the start: a box-sphere pair that the
    # collider finds at its first pass (bounds already overlapping) was missed and let the
    # sphere pass through the box in a test, a pair found when the bounds cross was not
    for yc in (yb - THICK / 2, yb + H0 + 2 * RMAX + THICK / 2):
        # much wider than the period: the collider pairs a sphere with the box through
        # a periodic shift of the sphere, and the shifted sphere must still face the box
        O.bodies.append(utils.box(center=(L / 2, yc, L / 2), extents=(20 * L, THICK / 2, 20 * L),
                                  material=wall, fixed=True, mask=M_FREE))
    O.bodies[TOP].state.blockedDOFs = "xzXYZ"    # the top plate moves in y only
    O.bodies[TOP].state.mass = 1.0               # compaction only (replaced by the clump)
    sp = pack.SpherePack()
    # periodic=True keeps the x and z images apart; the y range is kept off the boxes
    sp.makeCloud(Vector3(0, yb + 2 * RMAX, 0), Vector3(L, yb + H0, L), rMean=RMEAN,
                 rRelFuzz=RFUZZ, num=N, periodic=True, seed=SEED)
    for c, r in sp:
        O.bodies.append(utils.sphere(c, r, material=grain, mask=M_FREE))
    nb = len(O.bodies) - 2
    print("spheres: %d (requested %d), plate %.4f x %.4f m, loose height %.3f m"
          % (nb, N, L, L, H0))
    if nb != N:
        print("WARNING: makeCloud produced %d spheres instead of %d" % (nb, N))
    # mass of the top plate during compaction: about one layer of spheres
    O.bodies[TOP].state.mass = nb * m_mean * 2 * RMEAN / H_TARGET
    O.forces.setPermF(TOP, Vector3(0, -P0 * L * L, 0))
    O.engines = engines_compaction()
    O.dt = 0.5 * utils.PWaveTimeStep()
    t0 = time.time()
    for it in range(4000):
        O.run(200, True)
        p = top_contact_force() / (L * L)
        unb = utils.unbalancedForce()
        if it % 10 == 0:
            print("  compaction iter %7d  p=%8.1f Pa unb=%.3g H=%.4f v_top=%.3g"
                  % (O.iter, p, unb, O.bodies[TOP].state.pos[1] - yb - THICK / 2,
                     O.bodies[TOP].state.vel[1]))
        if abs(p - P0) < 0.01 * P0 and unb < 0.01:
            break
    H = O.bodies[TOP].state.pos[1] - THICK / 2 - yb
    phi = utils.getSpheresVolume() / (L * L * H)
    outside = [b.id for b in O.bodies if isinstance(b.shape, Sphere) and not
               (yb < b.state.pos[1] < O.bodies[TOP].state.pos[1] - THICK / 2)]
    if outside:
        raise RuntimeError("%d spheres are not between the plates after compaction" % len(outside))
    print("compaction: %d steps, %.1f s, p=%.1f Pa, unb=%.3g, H=%.4f m (%.2f a), phi=%.4f"
          % (O.iter, time.time() - t0, p, unb, H, H / RMEAN, phi))
    O.engines = []
    os.makedirs(CACHE, exist_ok=True)
    O.save(cache)

# ---- glue the plate layers, set the shear ---------------------------------
ybot = O.bodies[BOT].state.pos[1] + THICK / 2
ytop = O.bodies[TOP].state.pos[1] - THICK / 2
H = ytop - ybot
S = L * L
V = GDOT * H
spheres = [b for b in O.bodies if isinstance(b.shape, Sphere)]
bottom = [b.id for b in spheres if b.state.pos[1] - ybot - b.shape.radius < EPS_R * b.shape.radius]
top = [b.id for b in spheres if ytop - b.state.pos[1] - b.shape.radius < EPS_R * b.shape.radius]
for i in bottom:
    O.bodies[i].state.blockedDOFs = "xyzXYZ"
    O.bodies[i].state.vel = Vector3(-V / 2, 0, 0)
    O.bodies[i].state.angVel = Vector3(0, 0, 0)
    O.bodies[i].groupMask = M_BOT
O.bodies[BOT].state.vel = Vector3(-V / 2, 0, 0)
O.forces.setPermF(TOP, Vector3(0, 0, 0))
O.bodies[TOP].state.mass = 1e-9
O.bodies[TOP].state.blockedDOFs = ""
clump = O.bodies.clump([TOP] + top)
plate = O.bodies[clump]
plate.state.blockedDOFs = "xzXYZ"
plate.state.vel = Vector3(V / 2, 0, 0)
plate.state.angVel = Vector3(0, 0, 0)
O.forces.setPermF(clump, Vector3(0, -P0 * S, 0))
print("plates: H=%.4f m (%.2f a), %d bottom and %d top glued spheres, top plate mass %.3f kg, "
      "V=%.4f m/s" % (H, H / RMEAN, len(bottom), len(top), plate.state.mass, V))

O.materials[0].frictionAngle = math.radians(FRIC)
O.materials[1].frictionAngle = math.radians(FRIC)
tanf = math.tan(math.radians(FRIC))
for i in O.interactions:
    if i.isReal:
        i.phys.tangensOfFrictionAngle = tanf

flow = None
if WET:
    flow = PeriodicFlowEngine(
        label="flow",
        useSolver=3,                     # Cholesky (CHOLMOD through Eigen)
        multithread=False,               # no background re-triangulation: one core
        meshUpdateInterval=MESH, defTolerance=-1,
        wallIds=[-1, -1, BOT, TOP, -1, -1],
        boundaryUseMaxMin=[0, 0, 0, 0, 0, 0], wallThickness=THICK,
        bndCondIsPressure=[0, 0, 0, 1, 0, 0], bndCondValue=[0, 0, 0, 0, 0, 0],
        convertClumps=False,             # triangulate the glued spheres one by one
        viscosity=ETA, permeabilityFactor=ALPHA, fluidBulkModulus=0,
        pressureForce=PFV,
        normalLubrication=LUB, viscousShear=LUB, shearLubrication=LUB,
        pumpTorque=False, twistTorque=False,
        eps=EPS_R, stiffness=KAPPA,
        viscousShearBodyStress=BODYSTRESS and LUB, viscousNormalBodyStress=BODYSTRESS and LUB,
    )
O.engines = engines_contacts() + ([flow] if flow else []) + [NewtonIntegrator(damping=0.0, label="newton",
                                                 gravity=Vector3(0, 0, 0))]
if VCONTROL == "rate":
    O.engines = O.engines + [PyRunner(command="set_plate_speed()", iterPeriod=10,
                                      label="speed")]


def set_plate_speed():
    """V = gamma_dot * H(t) on both plates (the top one keeps its y velocity)."""
    v = GDOT * (O.bodies[TOP].state.pos[1] - THICK / 2 - ybot)
    for i in bottom:
        O.bodies[i].state.vel = Vector3(-v / 2, 0, 0)
    O.bodies[BOT].state.vel = Vector3(-v / 2, 0, 0)
    plate.state.vel = Vector3(v / 2, plate.state.vel[1], 0)

dt_pw = utils.PWaveTimeStep()
O.dt = DTF * dt_pw
free = [b for b in spheres if b.id not in set(bottom) | set(top)]
mmin = min(b.state.mass for b in free)
print("dt = %.4g * PWaveTimeStep = %.6e s (PWaveTimeStep %.6e s; sqrt(m_min/(kappa a_max)) = %.6e s)"
      % (DTF, O.dt, dt_pw, math.sqrt(mmin / (KAPPA * RMAX))))


def state_line():
    h = O.bodies[TOP].state.pos[1] - THICK / 2 - ybot
    vmax = max(b.state.vel.norm() for b in free)
    phi = utils.getSpheresVolume() / (S * h)
    vtop = plate.state.vel[0] * 2
    out = ("H=%.4f m  phi=%.4f  T_y(contacts on top box)=%.1f Pa  max |v|=%.3g m/s (V=%.3g, "
           "V/H=%.4f 1/s)  nominal strain=%.4f" % (h, phi, top_contact_force() / S, vmax, vtop,
                                                   vtop / h, GDOT * O.dt * nshear[0]))
    if PFV:
        # (flow.averagePressure() returned 0 or nan after a re-triangulation in tests,
        # while every cell pressure was finite: average the cells here)
        ps = [flow.getCellPressure(i) for i in range(flow.nCells())]
        out += "  pore pressure: mean over cells %.1f Pa, min %.1f, max %.1f" % (
            sum(ps) / len(ps), min(ps), max(ps))
    escaped = sum(1 for b in free if not ybot < b.state.pos[1] < O.bodies[TOP].state.pos[1])
    return out + ("  SPHERES OUTSIDE THE PLATES: %d" % escaped if escaped else "")


nshear = [0]


def run(n):
    it = O.iter
    O.run(n, True)
    nshear[0] += n
    if O.iter != it + n:   # the flow engine pauses the scene on a triangulation error
        raise RuntimeError("the simulation stopped after %d of %d steps" % (O.iter - it, n))


t0 = time.time()
run(WARM)
print("warm-up: %d steps in %.2f s; %s" % (WARM, time.time() - t0, state_line()))
if flow:
    print("flow engine: porosity %.4f" % flow.porosity)

# ---- timed windows -------------------------------------------------------
O.timingEnabled = False
best = None
for k in range(REPEAT):
    load0 = os.getloadavg()
    t0, c0 = time.time(), time.process_time()
    run(STEPS)
    sec, cpu = time.time() - t0, time.process_time() - c0
    ms = 1e3 * sec / STEPS
    print("window %d: %d steps, wall %.3f s (%.3f ms/step), CPU %.3f s (%.3f ms/step), "
          "load %s -> %s" % (k + 1, STEPS, sec, ms, cpu, 1e3 * cpu / STEPS,
                             "%.2f" % load0[0], "%.2f" % os.getloadavg()[0]))
    print("   state: %s" % state_line())
    if best is None or ms < best[0]:
        best = (ms, 1e3 * cpu / STEPS)
nc = sum(1 for i in O.interactions if i.isReal)
model = "dry" if not WET else ("lub" if not PFV else ("pfv" if not LUB else "lub+pfv"))
print("-" * 70)
print("RESULT code=yade N=%d model=%s mesh=%d steps=%d ms/step=%.3f cpu_ms/step=%.3f dt=%.6e "
      "gamma_dot=%.4f s/strain=%.2f cpu_s/strain=%.2f contacts=%d load=%.2f"
      % (N, model, MESH if WET else 0, STEPS, best[0], best[1], O.dt, GDOT,
         best[0] / (GDOT * O.dt) / 1e3, best[1] / (GDOT * O.dt) / 1e3, nc, os.getloadavg()[0]))
print("-" * 70)

# ---- the pore pressure between two re-meshes (untimed): the windows end on a re-mesh step
# (multiples of MESH), where the cells of the new triangulation may not have been solved yet
if PFV:
    run(min(25, max(1, MESH // 2)))
    print("mid-mesh state (step %d): %s" % (O.iter, state_line()))
    ps = [flow.getCellPressure(i) for i in range(flow.nCells())]
    print("   cell pressures: %d cells, mean %.4g Pa, mean |p| %.4g Pa, min %.4g, max %.4g"
          % (len(ps), sum(ps) / len(ps), sum(abs(p) for p in ps) / len(ps), min(ps), max(ps)))

# ---- per-engine breakdown (separate run, its overhead stays out of the numbers above)
if TSTEPS > 0:
    O.timingEnabled = True
    timing.reset()
    run(TSTEPS)
    tot = sum(e.execTime for e in O.engines)
    print("YADE breakdown over %d steps (O.timingEnabled): " % TSTEPS + ", ".join(
        "%s %.0f%%" % (e.label or e.__class__.__name__, 100.0 * e.execTime / tot)
        for e in O.engines))
    timing.stats()
    O.timingEnabled = False
