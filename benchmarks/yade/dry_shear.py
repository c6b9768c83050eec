# -*- coding: utf-8 -*-
"""
YADE throughput benchmark: dry, frictional, dense granular packing under
simple shear in a fully periodic cell.

Run (one OpenMP thread, no GUI, exit when done):

    N=1000 yade -j1 -n -x dry_shear.py
    yade -j1 -n -x dry_shear.py 8000            # N as first script argument

Optional environment variables (defaults in brackets):
    N           number of spheres                                   [1000]
    STEPS       number of timed shear steps                         [5000]
    WARM        untimed shear steps before the timed run            [6000]
    RATE        shear rate dvx/dy in 1/s                            [0.2]
    P0          isotropic confining stress for preparation, Pa      [750]
    COMP_FRIC   friction angle (deg) used during compression        [30]
    TSTEPS      steps of the (optional) run with O.timingEnabled    [500]
                (0 disables the timing breakdown)
    SEED        random seed for makeCloud                           [1]
    CONTROL     "p": during shear keep sigma_yy = -P0 with a
                PeriTriaxController (x, z lengths fixed), i.e. shear under
                constant normal stress like sheared plates;
                "v": constant-volume simple shear (only velGrad)       [p]
    MAXPREP     max. number of compression steps                      [50000]
    FAST_RATE, FAST_UNTIL, SLOW_RATE
                compression: maxStrainRate FAST_RATE (1/s) until
                p > FAST_UNTIL*P0, then SLOW_RATE                 [0.5, 0.2, 0.05]
    YRATE       CONTROL=p: cap on |d eps_yy/dt| of the normal-stress
                controller during shear, 1/s                          [0.05]

Physics (see README.md):
  * radii uniform in [0.015, 0.035] m, density 2500 kg/m^3, no gravity
  * FrictMat, young = 5e5 Pa, poisson = 0.5, friction angle 30 deg
    Ip2_FrictMat_FrictMat_FrictPhys gives
        k_n = E1*D1*E2*D2/(E1*D1+E2*D2) = 2*E*a1*a2/(a1+a2)   (E1=E2=E, D=2a)
    i.e. exactly k_n = kappa * 2 a1 a2/(a1+a2) with kappa = E = 5e5 Pa, and
        k_s = poisson * k_n = 0.5 k_n
    (checked numerically at run time on the actual interactions)
  * Law2_ScGeom_FrictPhys_CundallStrack (linear spring + Coulomb slider)
  * dt = 0.2 * PWaveTimeStep() during shear (fixed), NewtonIntegrator damping=0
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
STEPS = _arg("STEPS", 5000, int)
WARM = _arg("WARM", 6000, int)
RATE = _arg("RATE", 0.2, float)
P0 = _arg("P0", 750.0, float)
COMP_FRIC = _arg("COMP_FRIC", 30.0, float)
TSTEPS = _arg("TSTEPS", 500, int)
SEED = _arg("SEED", 1, int)
CONTROL = _arg("CONTROL", "p", str).lower()
MAXPREP = _arg("MAXPREP", 50000, int)
FAST_RATE = _arg("FAST_RATE", 0.5, float)
FAST_UNTIL = _arg("FAST_UNTIL", 0.2, float)
SLOW_RATE = _arg("SLOW_RATE", 0.05, float)
YRATE = _arg("YRATE", 0.05, float)

RMIN, RMAX = 0.015, 0.035
RMEAN, RFUZZ = 0.5 * (RMIN + RMAX), (RMAX - RMIN) / (RMAX + RMIN)  # 0.025, 0.4
RHO = 2500.0
KAPPA = 5e5           # Pa ; k_n = KAPPA * 2 a1 a2/(a1+a2)
YOUNG = KAPPA         # see docstring: for equal E, k_n = 2 E a1 a2/(a1+a2)
KS_KN = 0.5
FRIC = 30.0           # degrees
PHI0 = 0.25           # initial (loose) packing fraction for makeCloud

print("=" * 70)
print("dry_shear.py  N=%d STEPS=%d WARM=%d RATE=%g P0=%g COMP_FRIC=%g SEED=%d CONTROL=%s"
      % (N, STEPS, WARM, RATE, P0, COMP_FRIC, SEED, CONTROL))
print("OMP threads: %s" % os.environ.get("OMP_NUM_THREADS", "?"))

# ---- scene --------------------------------------------------------------
O.reset()
O.periodic = True
mean_r3 = (RMAX ** 4 - RMIN ** 4) / (4 * (RMAX - RMIN))
Vs = N * 4.0 / 3.0 * math.pi * mean_r3
L0 = (Vs / PHI0) ** (1.0 / 3.0)
O.cell.hSize = Matrix3(L0, 0, 0, 0, L0, 0, 0, 0, L0)

mat = O.materials.append(FrictMat(young=YOUNG, poisson=KS_KN, density=RHO,
                                  frictionAngle=math.radians(COMP_FRIC),
                                  label="grain"))
sp = pack.SpherePack()
# makeCloud: radii uniform in rMean*(1 +- rRelFuzz) = [0.015, 0.035]
nmade = sp.makeCloud(Vector3(0, 0, 0), Vector3(L0, L0, L0), rMean=RMEAN,
                     rRelFuzz=RFUZZ, num=N, periodic=True, seed=SEED)
sp.toSimulation(material=mat)
nb = len(O.bodies)
rads = [b.shape.radius for b in O.bodies]
print("bodies: %d (requested %d), r in [%.5f, %.5f], initial cell L=%.4f m"
      % (nb, N, min(rads), max(rads), L0))
if nb != N:
    print("WARNING: makeCloud produced %d spheres instead of %d" % (nb, N))
N = nb

O.engines = [
    ForceResetter(),
    InsertionSortCollider([Bo1_Sphere_Aabb()]),
    InteractionLoop(
        [Ig2_Sphere_Sphere_ScGeom()],
        [Ip2_FrictMat_FrictMat_FrictPhys()],
        [Law2_ScGeom_FrictPhys_CundallStrack()]),
    PeriTriaxController(label="triax", goal=Vector3(-P0, -P0, -P0),
                        stressMask=7,
                        maxUnbalanced=0.02, relStressTol=0.02,
                        doneHook="compressionDone()"),
    NewtonIntegrator(damping=0.4, label="newton", gravity=Vector3(0, 0, 0)),
]

dt_pw = utils.PWaveTimeStep()
# preparation is not timed; use a larger (still stable, PWave is conservative)
# step to get there faster
O.dt = 0.5 * dt_pw

prep_done = [False]


def compressionDone():
    prep_done[0] = True
    O.pause()


# ---- preparation: isotropic compression to P0 --------------------------
t0 = time.time()
print("compressing to %g Pa ..." % P0)
# PeriTriaxController (dynCell=False) estimates the cell stiffness as
# <k_contact>/L, which underestimates the real packing modulus by ~10x (more for
# bigger cells); with the default maxStrainRate=1 it then runs "bang-bang" at
# +-maxStrainRate and keeps pumping kinetic energy into large packings (seen for
# N=8000: p stuck near 300 Pa, unbalanced force ~0.3). We therefore compress
# fast (FAST_RATE) until the contact network carries FAST_UNTIL*P0, then cap the
# strain rate at SLOW_RATE so that the controller oscillation is tiny.
triax.maxStrainRate = Vector3(FAST_RATE, FAST_RATE, FAST_RATE)
slow = False
last = 0
while not prep_done[0] and O.iter < MAXPREP:
    O.run(200, True)
    p = -utils.getStress().trace() / 3.0
    if not slow and p > FAST_UNTIL * P0:
        slow = True
        triax.maxStrainRate = Vector3(SLOW_RATE, SLOW_RATE, SLOW_RATE)
        print("  iter %6d  p=%8.1f Pa: switching to maxStrainRate=%g" % (O.iter, p, SLOW_RATE))
    if O.iter - last >= 2000:
        last = O.iter
        print("  iter %6d  p=%8.1f Pa  unb=%.3g  phi=%.4f  z=%.2f"
              % (O.iter, p, utils.unbalancedForce(),
                 utils.getSpheresVolume() / O.cell.volume, utils.avgNumInteractions()))
if not prep_done[0]:
    print("WARNING: compression not converged after %d steps" % O.iter)
s = utils.getStress()
print("compression done: iter=%d, %.1f s wall, p=%.1f Pa, phi=%.4f, z=%.3f"
      % (O.iter, time.time() - t0, -s.trace() / 3.0,
         utils.getSpheresVolume() / O.cell.volume, utils.avgNumInteractions()))

# ---- switch to shear ----------------------------------------------------
base = O.engines[:3]
if CONTROL == "p":
    # constant normal stress on y (the shear-gradient direction), fixed x and z
    # lengths; PeriTriaxController only drives the diagonal of velGrad, the
    # shear component velGrad[0,1] set below is left untouched.
    ctrl = PeriTriaxController(label="shearctrl", stressMask=2,
                               goal=Vector3(math.log(O.cell.trsf[0, 0]), -P0,
                                            math.log(O.cell.trsf[2, 2])),
                               maxStrainRate=Vector3(0, YRATE, 0), maxUnbalanced=-1,
                               relStressTol=0.01, doneHook="")
    O.engines = base + [ctrl, newton]
elif CONTROL == "v":
    O.engines = base + [newton]                # drop PeriTriaxController
else:
    raise ValueError("CONTROL must be p or v")
newton.damping = 0.0
O.cell.velGrad = Matrix3(0, RATE, 0, 0, 0, 0, 0, 0, 0)   # v_x = RATE * y
# friction angle for shear (materials and existing contacts)
O.materials[mat].frictionAngle = math.radians(FRIC)
tanf = math.tan(math.radians(FRIC))
for i in O.interactions:
    if i.isReal:
        i.phys.tangensOfFrictionAngle = tanf

dt_pw = utils.PWaveTimeStep()
O.dt = 0.2 * dt_pw

# informative: critical step estimated by GlobalStiffnessTimeStepper
# (safety coefficient 1 -> its raw estimate of the critical step)
gsts = GlobalStiffnessTimeStepper(timestepSafetyCoefficient=1.0, defaultDt=O.dt)
gsts.dead = False
O.engines = O.engines + [gsts]
dt_keep = O.dt
O.step()
dt_gsts = O.dt
O.engines = O.engines[:-1]
O.dt = dt_keep

# stiffness check on a real contact
for i in O.interactions:
    if i.isReal:
        a1 = O.bodies[i.id1].shape.radius
        a2 = O.bodies[i.id2].shape.radius
        kn_exp = KAPPA * 2 * a1 * a2 / (a1 + a2)
        print("stiffness check: kn=%.6g expected %.6g (ratio %.6f), ks/kn=%.4f"
              % (i.phys.kn, kn_exp, i.phys.kn / kn_exp, i.phys.ks / i.phys.kn))
        break
mmin = min(b.state.mass for b in O.bodies)
knmax = KAPPA * RMAX  # two largest spheres
print("dt = 0.2*PWaveTimeStep = %.6e s  (PWaveTimeStep=%.6e s; "
      "GlobalStiffnessTimeStepper critical estimate=%.6e s; sqrt(m_min/kn_max)=%.6e s)"
      % (O.dt, dt_pw, dt_gsts, math.sqrt(mmin / knmax)))

# warm-up shear (not timed)
t0 = time.time()
O.run(WARM, True)
print("warm-up: %d shear steps in %.2f s" % (WARM, time.time() - t0))


def coord():
    # mean coordination over all particles: 2 * (#real contacts) / N
    nc = sum(1 for i in O.interactions if i.isReal)
    return 2.0 * nc / N, nc


z_before, _ = coord()

# ---- timed shear run ----------------------------------------------------
O.timingEnabled = False
load0 = os.getloadavg()
t0 = time.time()
c0 = time.process_time()
O.run(STEPS, True)
sec = time.time() - t0
cpu = time.process_time() - c0
print("load average before/after timed run: %s / %s" % (load0, os.getloadavg()))
print("process CPU time of timed run: %.3f s (wall %.3f s) -> CPU-based steps/s=%.2f"
      % (cpu, sec, STEPS / cpu))
z_after, nc = coord()
s = utils.getStress()
p = -s.trace() / 3.0
strain = RATE * O.dt * (WARM + STEPS)

print("-" * 70)
print("RESULT control=%s N=%d steps=%d seconds=%.3f steps/s=%.2f particle-steps/s=%.4g "
      "z_mean=%.3f (before %.3f, after %.3f) contacts=%d dt=%.6e"
      % (CONTROL, N, STEPS, sec, STEPS / sec, N * STEPS / sec, 0.5 * (z_before + z_after),
         z_before, z_after, nc, O.dt))
print("state after shear: shear strain=%.4f  p=%.1f Pa  sxy=%.1f Pa  mu_eff=%.3f  "
      "phi=%.4f  unbalanced=%.3g  avgNumInteractions(skipFree)=%.3f"
      % (strain, p, s[0, 1], s[0, 1] / p if p else float("nan"),
         utils.getSpheresVolume() / O.cell.volume, utils.unbalancedForce(),
         utils.avgNumInteractions(skipFree=True)))
print("-" * 70)

# ---- optional YADE timing breakdown (separate short run) -----------------
if TSTEPS > 0:
    O.timingEnabled = True
    timing.reset()
    O.run(TSTEPS, True)
    print("YADE timing breakdown over %d extra steps (O.timingEnabled=True):" % TSTEPS)
    timing.stats()
    O.timingEnabled = False
