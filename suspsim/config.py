"""The validated configuration of one run (RunConfig), section by section; a campaign file
and its expansion into runs are in suspsim.campaign_file.

Every default is the reference set-up of docs/model.md §7. All quantities are SI. Models forbid
unknown keys, so a typo in a campaign file is an error that names the field, not a silently
ignored setting. Types are strict: a number must be a TOML number (an integer is accepted
where a float is expected, a boolean or a string is not), a flag a TOML boolean, and no
value anywhere may be inf or nan.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from typing import Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    model_validator,
)

# Part of every packing id: bump it when packings.py changes the packing it makes for the same
# configuration, so that stale cached packings are not reused.
PACKING_ALGORITHM = 1
# compaction.plate_speed when unset: PLATE_SPEED up to κ/P = SERVO_STIFFNESS, scaled by
# SERVO_STIFFNESS/(κ/P) for stiffer grains. The servo's gain grows like plate_speed κ/P; at
# κ/P = 6670, 0.05 rings and never converges while 0.016 settles, the gain of 0.05 at
# κ/P ≈ 2100: the scaled speed keeps the gain of κ/P = 2000 (0.015 at 6670)
PLATE_SPEED = 0.05
SERVO_STIFFNESS = 2000.0


DEFAULT_PRESSURE = 750.0  # P of the reference set-up [Pa] (docs/model.md §7)
DEFAULT_STIFFNESS = 5e5  # κ of the reference set-up [Pa] (κ/P = 667 at P = 750 Pa)
# threshold mode: below this κ ε_r / P a large share of contacts deflect through the
# roughness onto the gap floor (mean δ/ε ≈ 0.5 at κ/P = 667, 0.9 at κ/P = 167)
MIN_STIFFNESS_MARGIN = 25.0


class ConfigError(Exception):
    """Bad input: the message names the file, the line or the field, and what is allowed."""


class StrictModel(BaseModel):
    # strict: `pressure = true` must not become 1 Pa nor `"2"` the number 2 (pydantic's
    # strict float still takes an int); allow_inf_nan: an infinite or undefined value is
    # never a setting, and it would surface much later as a cryptic numerical failure
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True, strict=True,
                              allow_inf_nan=False)


class Material(StrictModel):
    """Spheres and their contacts (docs/model.md §2, §3)."""

    density: float = Field(2500.0, gt=0, description="grain density ρ [kg/m³]")
    radius_mean: float = Field(
        0.025, gt=0, description="mean sphere radius ā; the radii are drawn uniformly in "
        "ā ± radius_halfwidth [m]")
    radius_halfwidth: float = Field(
        0.01, ge=0, description="half-width w of the uniform radius distribution: radii in "
        "ā − w … ā + w, so w must be smaller than radius_mean (0: monodisperse) [m]"
    )
    stiffness: float | None = Field(
        None, gt=0, description="contact stiffness κ = k_n/a, a stress: a pair of radii a_i, "
        "a_j has the normal spring k_n = 2 κ a_i a_j/(a_i + a_j); unset: 5·10⁵ Pa, or "
        "stiffness_per_pressure × P when that is given (give at most one of the two) [Pa]")
    stiffness_per_pressure: float | None = Field(
        None, gt=0, description="contact stiffness relative to the imposed normal stress, κ/P, "
        "so that κ = (κ/P) · P of each run: a series that varies P then keeps the grains "
        "equally rigid (the reference κ = 5·10⁵ Pa at P = 750 Pa is κ/P ≈ 667); unset: κ from "
        "stiffness")
    stiffness_ratio: float = Field(
        0.5, gt=0, le=1, description="tangential over normal contact stiffness, k_s/k_n")
    friction_angle: float = Field(
        30.0, ge=0, lt=90, description="Coulomb friction angle φ_c of the contacts during "
        "shear: the tangential contact force is capped at tan φ_c times the normal one [deg]")
    roughness: float = Field(
        0.035, ge=0, le=0.5, description="asperity height relative to the pair's mean radius, "
        "ε_r = ε/a; where contacts form and the smallest lubrication gap follow from it (see "
        "roughness_mode)")
    roughness_mode: Literal["threshold", "offset"] = Field(
        "offset", description="how the asperities enter the contacts and the lubrication: "
        "'threshold': the radii are the smooth surfaces, a contact forms once the gap h is "
        "below ε and lubrication sees h itself (floored at hydrodynamics.min_gap · ε); "
        "'offset': the radii are the asperity tips, a contact forms once the spheres overlap "
        "and lubrication sees max(h, 0) + 2ε, so touching spheres keep a fluid film of 2ε")
    restitution: float | None = Field(
        None, gt=0, le=1, description="normal coefficient of restitution e of a contact "
        "dashpot; unset: no contact damping (energy is dissipated by friction and the fluid)"
    )

    def kappa(self, pressure: float) -> float:
        """κ [Pa] at the normal stress P [Pa]."""
        if self.stiffness_per_pressure is not None:
            return self.stiffness_per_pressure * pressure
        return DEFAULT_STIFFNESS if self.stiffness is None else self.stiffness

    @model_validator(mode="after")
    def _one_stiffness(self) -> Material:
        if self.stiffness is not None and self.stiffness_per_pressure is not None:
            raise ValueError("give material.stiffness (κ [Pa]) or "
                             "material.stiffness_per_pressure (κ/P), not both")
        return self

    @model_validator(mode="after")
    def _radii_positive(self) -> Material:
        if self.radius_halfwidth >= self.radius_mean:
            raise ValueError(
                f"radius_halfwidth ({self.radius_halfwidth}) must be smaller than "
                f"radius_mean ({self.radius_mean}) so that every radius is positive"
            )
        return self


class Geometry(StrictModel):
    """The shear cell: N spheres between plates, periodic in x and z (docs/model.md §1, §7)."""

    n_particles: int = Field(
        1000, ge=20, le=200_000, description="number of spheres N, the layers glued to the "
        "plates included")
    height_ratio: float = Field(
        18.0, ge=4, le=200, description="target gap between the plates after compaction over "
        "the mean radius, H/ā; the plate area L × W is chosen so that N spheres at "
        "phi_estimate fill this height"
    )
    aspect_ratio: float = Field(
        1.0, gt=0.2, le=5, description="plate aspect ratio L/W: length along the flow (x) "
        "over width along the vorticity (z)")
    phi_estimate: float = Field(
        0.6, gt=0.3, lt=0.74, description="solid fraction expected after compaction; it only "
        "sizes the plates (L × W), so the compacted height is close to height_ratio · ā"
    )


class Loading(StrictModel):
    """Normal stress, shear rate and viscous number (docs/model.md §1, §7).

    With `viscous_number` set, `iv_control` says which quantity realises it:
    'viscosity' (P and γ̇ as given, η = I_v P / γ̇), 'shear_rate' (P and η given,
    γ̇ = I_v P / η) or 'pressure' (η and γ̇ given, P = η γ̇ / I_v). γ̇, where it is not
    derived, is `shear_rate` or follows from the inertial number I = γ̇ d̄ √(ρ/P).
    """

    pressure: float | None = Field(
        None, gt=0, description="normal stress P imposed on the top plate; unset: 750 Pa, or "
        "derived from viscous_number when iv_control = 'pressure' [Pa]"
    )
    inertial_number: float | None = Field(
        None, gt=0, le=1, description="target inertial number I = γ̇ d̄ √(ρ/P) (d̄ = 2ā) that "
        "sets the shear rate γ̇; unset: 0.14, lowered to 5 I_v when I_v < 0.028 so that "
        "I/I_v ≤ 5, and 0.005 in a dry run"
    )
    shear_rate: float | None = Field(
        None, gt=0, description="imposed shear rate γ̇; overrides inertial_number; unset: "
        "from inertial_number, or derived from viscous_number when iv_control = 'shear_rate' "
        "[1/s]")
    viscous_number: float | None = Field(
        None, gt=0, le=10, description="target viscous number I_v = η γ̇/P, realised by the "
        "quantity that iv_control names (a series sets it run by run); unset: η, γ̇ and P "
        "as given")
    iv_control: Literal["viscosity", "shear_rate", "pressure"] = Field(
        "viscosity", description="which quantity is derived from viscous_number: 'viscosity': "
        "P and γ̇ as given, η = I_v P/γ̇ (leave hydrodynamics.viscosity unset); 'shear_rate': "
        "P and η given, γ̇ = I_v P/η (leave shear_rate and inertial_number unset); "
        "'pressure': η and shear_rate given, P = η γ̇/I_v (leave pressure unset; keep the "
        "grains equally rigid with material.stiffness_per_pressure); no effect without "
        "viscous_number")
    velocity_control: Literal["constant_shear_rate", "constant_velocity"] = Field(
        "constant_shear_rate", description="what the plates hold fixed while the sample "
        "dilates or compacts: 'constant_shear_rate': the plate velocity follows the height, "
        "V = γ̇ H(t), so γ̇ and I_v stay at their targets; 'constant_velocity': V stays at "
        "its initial value γ̇ H(0), so the shear rate drifts with the height")
    strain: float = Field(
        5.0, gt=0, le=1000, description="total shear strain γ of the shear phase; it must "
        "leave enough samples after output.steady_min_strain for a steady-state window")
    plate_mass: float | None = Field(
        None, gt=0, description="mass m_p of the top plate, a rigid body with its glued "
        "spheres that moves under P and the force of the sample; unset: the mass of its "
        "glued layer [kg]"
    )

    @model_validator(mode="after")
    def _one_rate(self) -> Loading:
        # the shear rate would win and the inertial number be silently ignored
        if self.shear_rate is not None and self.inertial_number is not None:
            raise ValueError("give loading.shear_rate or loading.inertial_number, not both")
        return self


class Hydrodynamics(StrictModel):
    """Interstitial fluid and the lubrication terms (docs/model.md §4, §5); η = 0 is a dry run."""

    viscosity: float | None = Field(
        None, ge=0, description="viscosity η of the interstitial fluid (0: a dry run); unset: "
        "derived from loading.viscous_number when iv_control = 'viscosity', otherwise a dry "
        "run [Pa s]"
    )
    normal: bool = Field(
        True, description="normal lubrication: the squeeze-film force of two approaching or "
        "separating surfaces, a dashpot in series with a spring of the contact stiffness "
        "(a visco-elastic Maxwell element)")
    shear: bool = Field(
        True, description="shear lubrication: the force resisting the tangential sliding of "
        "two surfaces past each other, and its torques")
    rolling: bool = Field(
        True, description="rolling lubrication: the torque resisting the relative rolling of "
        "a pair")
    twist: bool = Field(
        True, description="twisting lubrication: the torque resisting the relative spin of a "
        "pair about its line of centres")
    shear_model: Literal["frankel_acrivos", "jeffrey_onishi"] = Field(
        "frankel_acrivos", description="the coefficient c_s of the shear lubrication force "
        "at gap h: 'frankel_acrivos': c_s = (π η/2)[(2a + h) ln((2a + h)/h) − 2a], positive at "
        "every gap; 'jeffrey_onishi': c_s = π η a ln(a/h), the leading small-gap term, zero "
        "from h = a on")
    rolling_coefficient: float = Field(
        0.6, gt=0, le=10, description="leading coefficient λ_r of the rolling resistance "
        "c_r = π η a³ (λ_r ln(a/h) + …): 3/5 is Jeffrey & Onishi's exact value for pure "
        "rolling, 3/2 the paper's printed formula, 3/20 YADE's; used by resistance = "
        "'leading' and 'leading_cut' only")
    resistance: Literal["leading", "reduced_radius", "logarithmic", "full",
                        "leading_cut"] = Field(
        "leading", description="the pair law of the lubrication (docs/model.md §4.2): "
        "'leading': the leading terms with the mean radius a: ν_n = (3/2) π η a²/h, c_s of "
        "shear_model, c_r with rolling_coefficient, c_t; or a step of the two-sphere "
        "lubrication correction of Jeffrey & Onishi (1984, coefficients as corrected by "
        "Townsend 2018) restricted to the relative motion of the pair: 'reduced_radius' "
        "(step a): the squeeze 6π η a_red²/h (a_red = a_i a_j/(a_i + a_j)) and the ln(1/ξ) "
        "terms of shear and rolling with their exact size dependence, including the "
        "coupling of sliding and rolling of unequal spheres; 'logarithmic' (step b): + the "
        "ln(1/ξ) squeeze term and every ξ ln(1/ξ) term; 'full' (step c): + the O(1) terms "
        "(minus the one-body drag), which also give the twist (steps a and b keep the "
        "leading twist c_t). ξ = h/a; each coefficient is joined to 0 between ξ = 0.5 and "
        "1 (a cubic), nothing acts from h = a on; the squeeze k_n is the dashpot of the "
        "Maxwell element in place of ν_n. A step replaces shear_model and "
        "rolling_coefficient (leave them at their defaults); 'full' needs radii within a "
        "ratio of 4. 'leading_cut': the leading law with the steps' join, so that nothing "
        "acts from h = a on either (it keeps shear_model and rolling_coefficient): the law "
        "a step is read against on the same pairs and gaps")
    min_gap: float = Field(
        0.01, gt=0, le=1, description="in threshold mode, the smallest gap the lubrication "
        "coefficients see, relative to the roughness, h_min/ε, which keeps them finite at "
        "contact; unused in offset mode, where the gap is at least 2ε")
    maxwell_gap: Literal["geometric", "deflected"] = Field(
        "geometric", description="the gap at which the normal lubrication dashpot is "
        "evaluated: 'geometric': the surface gap (regularised as roughness_mode says); "
        "'deflected': that gap less the elastic deflection of the Maxwell spring, h − F/k_n, "
        "as YADE does"
    )
    pore_pressure: bool = Field(
        False, description="couple the pore-scale flow of the fluid (DEM-PFV): the fluid "
        "squeezed in and out of the pores sets a pressure in each pore, which pushes on the "
        "spheres and the plates; no effect in a dry run")
    permeability_factor: float = Field(
        1.0, gt=0, le=1e4, description="factor α on the conductances of the pore throats, "
        "K = α S R_h²/(2 η l): 1 estimates the permeability of bead packings; larger values "
        "shorten the pore-pressure transient, whose duration scales like 1/α"
    )
    pressure_solver: Literal["auto", "direct", "cg"] = Field(
        "auto", description="solve of the pore-pressure system at every step: 'direct': "
        "sparse Cholesky-type factorisation once per mesh, then two triangular solves a "
        "step (fastest to about N = 17 000); 'cg': conjugate gradients with algebraic "
        "multigrid, warm-started from the last pressures (memory and time linear in N); "
        "'auto': direct below 120 000 free pores, else cg")
    pairs: Literal["delaunay", "cutoff"] = Field(
        "delaunay", description="which sphere pairs are lubricated: 'delaunay': the "
        "neighbours in the regular triangulation of the packing (the pore network), whatever "
        "their gap; 'cutoff': every pair whose gap is below cutoff × the pair's mean radius, "
        "for runs without pore pressure (no triangulation needed)")
    cutoff: float = Field(
        1.0, gt=0, le=10, description="largest gap of a lubricated pair over the pair's mean "
        "radius, h_cut/a, when pairs = 'cutoff'")
    remesh_interval: int = Field(
        100, ge=1, le=100_000, description="time steps between two rebuilds of the "
        "triangulation, which gives the lubrication pairs (pairs = 'delaunay') and the pore "
        "network (pore_pressure)")
    remesh_displacement: float = Field(
        0.3, gt=0, le=5, description="rebuild the triangulation earlier once a sphere has "
        "moved this multiple of the smallest radius since the last rebuild"
    )
    remesh_method: Literal["rebuild", "flips"] = Field(
        "rebuild", description="how a re-mesh makes the new triangulation: 'rebuild': anew "
        "with Qhull every time; 'flips': from the last mesh's, by the flips that make its "
        "faces regular again at the new positions (the same tetrahedra; rebuilt with Qhull "
        "wherever the update cannot vouch for its result), every mesh's tetrahedra then in "
        "one canonical order: a lubricated run is the 'rebuild' run bit for bit, a coupled "
        "run's pore network is numbered otherwise (round-off differences)")

    @model_validator(mode="after")
    def _one_pair_law(self) -> Hydrodynamics:
        # a step of the correction law has its own shear and rolling coefficients: the
        # leading law's options would be silently ignored
        if self.resistance in ("leading", "leading_cut"):
            return self
        if self.shear_model != "frankel_acrivos":
            raise ValueError(
                f"hydrodynamics.shear_model = '{self.shear_model}' applies to resistance = "
                f"'leading' and 'leading_cut' only: resistance = '{self.resistance}' has its "
                "own shear coefficient (its step (a) is Jeffrey–Onishi's for equal spheres); "
                "leave shear_model at 'frankel_acrivos'")
        if self.rolling_coefficient != 0.6:
            raise ValueError(
                f"hydrodynamics.rolling_coefficient = {self.rolling_coefficient} applies to "
                f"resistance = 'leading' and 'leading_cut' only: resistance = "
                f"'{self.resistance}' has its own rolling coefficient (3/5 for equal spheres "
                "at step (a)); leave it at 0.6")
        return self


class Compaction(StrictModel):
    """Preparation: random loose packing compacted to P, dry, at reduced friction."""

    initial_phi: float = Field(
        0.3, gt=0.05, le=0.4, description="solid fraction of the random loose packing (no "
        "overlaps) that is compacted")
    friction_angle: float = Field(
        5.0, ge=0, lt=90, description="friction angle of the contacts during compaction, "
        "low so that the packing gets dense [deg]")
    damping: float = Field(
        0.4, ge=0, lt=1, description="Cundall's local (non-viscous) damping coefficient "
        "during compaction (0: none)")
    plate_speed: float | None = Field(
        None, gt=0, description="largest speed of the top plate during compaction, in units "
        "of ā √(κ ā/m̄), m̄ the mass of a sphere of radius ā. The servo's gain grows like "
        "plate_speed κ/P: at κ/P = 6670, 0.05 rings and never settles, 0.016 does; unset: "
        "0.05 up to κ/P = 2000 (impact overlaps near 1 % of ā), 0.05 · 2000/(κ/P) for "
        "stiffer grains (the gain of κ/P = 2000; 0.015 at 6670)"
    )
    tolerance: float = Field(
        0.01, gt=0, lt=0.5, description="compaction ends once |T_y − P|/P and the mean "
        "unbalanced force over P d̄² are both below this")
    max_steps: int = Field(
        2_000_000, ge=1000, description="most time steps of the compaction; the run fails if "
        "the packing has not settled by then")


class Numerics(StrictModel):
    """Time step and neighbour search (docs/model.md §2)."""

    dt_factor: float = Field(
        0.2, gt=0, le=1, description="time step as a fraction c_dt of the smallest critical "
        "time (elastic and viscous) of the free spheres")
    time_step: Literal["per_sphere", "spectral"] = Field(
        "per_sphere", description="elastic critical time: 'per_sphere': min over the free "
        "spheres of sqrt(m/sum k) and sqrt(J/sum k_s lambda^2), each sphere on its own "
        "springs as if its neighbours were fixed; 'spectral': 1/sqrt(lambda_max) of the "
        "whole packing's springs (Lanczos iterations at every re-estimate), the same for "
        "one sphere on one spring, 1.1x (dry) to 1.4x (lubricated) larger in a packing; "
        "same results, but at N = 1000 the estimate costs about what the larger step saves")
    maxwell_dt_factor: float | None = Field(
        None, gt=0, le=1, description="how the Maxwell springs of the normal lubrication "
        "enter the per-sphere time step: unset: in sum k with the contacts, under dt_factor "
        "(docs/model.md section 2); a value c_M: the contacts alone take dt_factor and the "
        "contacts with the Maxwell springs take c_M (0.5: 1.7-2.1 times the step, 0.72 of "
        "the cost per unit strain at N = 1000; mu and phi unchanged within their errors at "
        "I_v = 0.005, 0.02, 0.05, 0.2 and 0.45 (paired errors of at most 1 % of mu; at "
        "0.005 mu 0.8 % ± 0.6 % lower, docs/performance.md); ignored by time_step = "
        "'spectral')")
    skin: float = Field(
        0.4, gt=0, le=2, description="Verlet-list skin as a multiple of the mean radius ā; "
        "the list is rebuilt once a sphere has moved half of it"
    )
    max_overlap: float = Field(
        0.5, gt=0, le=2, description="a run stops as diverged (status failed) once two "
        "spheres overlap by more than this multiple of the smaller radius; the default lets "
        "through the physical start-up transient of offset-mode runs at large I_v (force "
        "chains reach 0.3 of the smaller radius at I_v = 0.2, κ/P = 667), and the recorded "
        "overlap_max shows it"
    )
    lubrication_integration: Literal["implicit", "implicit_block", "explicit", "auto"] = Field(
        "implicit", description="time integration of the lubrication dashpots (shear force "
        "and its torques, rolling, twist): 'implicit': backward Euler solved by conjugate "
        "gradients, stable at the elastic time step whatever the viscosity, dissipative and "
        "momentum-conserving; 'implicit_block': per-sphere 6x6 blocks, cheaper, but not "
        "momentum-conserving at large viscosity; 'explicit': with the rest of the forces, "
        "under the dashpots' viscous time-step limits; 'auto': 'implicit' or 'explicit', "
        "chosen again at every time-step estimate by the predicted CPU per unit strain "
        "(the ratio of the two steps against a fixed cost ratio of an implicit step to an "
        "explicit one, with a hysteresis band; docs/model.md section 2); the run records "
        "the share of its steps and strain that were implicit and its switches")
    implicit_tolerance: float = Field(
        1e-4, gt=0, le=0.1, description="relative residual at which the backward-Euler "
        "solve of the implicit dashpots stops: the relative error of the step's forces (and "
        "of momentum conservation); 1e-4 needs about 2 iterations at I_v = 0.2")
    maxwell_in_solve: bool = Field(
        False, description="with lubrication_integration = 'implicit': the visco-elastic "
        "normal lubrication element takes the mean of the step's old and new velocities "
        "from the backward-Euler solve (its coefficient k_n dt/(2 (1 + k_n dt/nu_n)) joins "
        "the dashpot matrix), so that its springs leave the time step and a wet run steps "
        "at the contacts' limit (maxwell_dt_factor has nothing left to act on); it damps "
        "the film springs' own oscillation numerically and moved mu by +3.2 % (7 paired "
        "errors) at I_v = 0.02, so maxwell_dt_factor = 0.5, which reaches the same step, is "
        "the more accurate way there (docs/model.md section 2); false: each pair's element "
        "is stepped on its own at the step's old velocities, its springs counted in the "
        "time step")

    @model_validator(mode="after")
    def _maxwell_in_solve_needs_the_solve(self) -> Numerics:
        if self.maxwell_in_solve and self.lubrication_integration != "implicit":
            raise ValueError(
                "numerics.maxwell_in_solve = true needs numerics.lubrication_integration = "
                f"'implicit' (the backward-Euler solve), not "
                f"'{self.lubrication_integration}'")
        return self


class Output(StrictModel):
    """What is recorded and how the steady state is averaged."""

    record_interval: float = Field(
        0.01, gt=0, le=1, description="shear strain between two recorded samples")
    steady_min_strain: float = Field(
        1.0, ge=0, description="earliest strain of the steady-state window; the window starts "
        "where the transient is detected to end, not before this strain, and runs to the end"
    )
    bulk_band: float = Field(
        0.6, gt=0, le=1, description="central fraction of the height H over which the bulk "
        "solid fraction φ_bulk is measured, away from the layering at the plates")
    profile_bins: int = Field(
        20, ge=2, le=1000, description="height bins of the mean velocity profile, from which "
        "the velocity fluctuations of the inertial stress are measured")
    microstructure_bins: int = Field(
        18, ge=2, le=360, description="angle bins on 0 ≤ θ < π of the angular microstructure "
        "(contacts, gaps, stresses) in the flow–gradient (xy) plane"
    )
    snapshots: bool = Field(
        True, description="write VTK snapshots (spheres, interaction network, cell box and "
        "plates, with ParaView .pvd collections) every snapshot_interval of strain from "
        "strain 0, and of the final state"
    )
    snapshot_interval: float | None = Field(
        0.5, gt=0, description="strain between VTK snapshots: 0.5 gives a time series of "
        "about 2 snapshots per unit strain (13 for a shear to strain 6), each about 1 MB at "
        "N = 1000 with lubrication (0.16 MB spheres, 0.8 MB network, a few kB box); a value "
        "above loading.strain keeps the first and final states only; unset: the final "
        "state only"
    )


class RunConfig(StrictModel):
    """Everything that determines one run; its hash is the run id."""

    seed: int = Field(
        0, ge=0, lt=2**32, description="seed of the random packing (radii and positions): "
        "runs that differ only in the seed are independent samples of the same material")
    material: Material = Field(Material(), description="spheres and their contacts")
    geometry: Geometry = Field(Geometry(), description="the shear cell")
    loading: Loading = Field(Loading(), description="normal stress, shear rate and viscous "
                             "number")
    hydrodynamics: Hydrodynamics = Field(
        Hydrodynamics(), description="interstitial fluid, lubrication and pore pressure")
    compaction: Compaction = Field(Compaction(), description="preparation of the packing")
    numerics: Numerics = Field(Numerics(), description="time step and neighbour search")
    output: Output = Field(Output(), description="recording and steady-state averaging")

    @property
    def run_id(self) -> str:
        """Stable id: hash of the canonical JSON (sorted keys) of the configuration, less
        the settings of how long it runs and what it writes besides its samples
        (NOT_IDENTITY): a longer strain continues a finished run, another VTK interval or
        steady-window start re-analyses it, neither makes it another run."""
        return _hash(self.identity())

    def plate_speed(self) -> float:
        """compaction.plate_speed, or its value for these grains when unset."""
        if self.compaction.plate_speed is not None:
            return self.compaction.plate_speed
        pressure = self.rates().pressure
        ratio = self.material.kappa(pressure) / pressure
        return PLATE_SPEED * min(1.0, SERVO_STIFFNESS / ratio)

    def _compaction_identity(self) -> dict[str, Any]:
        # the unset plate speed by its value: up to κ/P = 2000 the 0.05 that was the default
        # before it could be unset (the same ids), for stiffer grains a new value (new ids)
        return {**self.compaction.model_dump(mode="json"), "plate_speed": self.plate_speed()}

    def identity(self) -> dict[str, Any]:
        """The configuration (JSON form) that determines the run's trajectory and samples."""
        data = self.model_dump(mode="json")
        data["compaction"] = self._compaction_identity()
        for section, key in NOT_IDENTITY:
            del data[section][key]
        for (section, key), default in LATER_FIELDS.items():
            if data[section][key] == default:
                del data[section][key]
        return data

    @property
    def packing_id(self) -> str:
        """Hash of what determines the prepared packing, so that a series reuses one."""
        m = self.material
        return _hash(
            {
                "algorithm": PACKING_ALGORITHM,
                "seed": self.seed,
                "geometry": self.geometry.model_dump(mode="json"),
                "compaction": self._compaction_identity(),
                "pressure": self.rates().pressure,
                "material": m.model_dump(
                    mode="json", exclude={"friction_angle", "restitution"}
                ),
                "skin": self.numerics.skin,
                "dt_factor": self.numerics.dt_factor,
            }
        )

    @model_validator(mode="after")
    def _full_resistance_radii(self) -> RunConfig:
        # the O(1) terms are tabulated for ratios 1/10 … 10 and checked positive
        # semi-definite for 1/4 … 4 (docs/model.md §4.2)
        m = self.material
        if self.hydrodynamics.resistance == "full":
            ratio = (m.radius_mean + m.radius_halfwidth) / (m.radius_mean - m.radius_halfwidth)
            if ratio > 4.0:
                raise ValueError(
                    "hydrodynamics.resistance = 'full' needs radii within a ratio of 4: "
                    f"material.radius_mean ± radius_halfwidth gives {ratio:.3g} (at most "
                    "radius_halfwidth = 0.6 radius_mean)")
        return self

    @model_validator(mode="after")
    def _rates_consistent(self) -> RunConfig:
        try:
            rates = self.rates()  # raises ValueError naming the fields in conflict
        except ArithmeticError as exc:  # finite inputs whose combination overflows
            raise ValueError(f"the loading cannot be resolved: {exc}") from None
        bad = [f"{name} = {value!r}" for name, value in
               (("P [Pa]", rates.pressure), ("shear rate [1/s]", rates.shear_rate),
                ("viscosity [Pa s]", rates.viscosity),
                ("kappa [Pa]", self.material.kappa(rates.pressure)))
               if not math.isfinite(value) or (value <= 0 and not name.startswith("visc"))]
        if bad:
            raise ValueError("the loading resolves to " + ", ".join(bad)
                             + ": the values given are too large or too small to combine")
        return self

    def rates(self) -> Rates:
        """P, γ̇, η and the I target of this run, resolved as Loading's docstring says."""
        load, eta = self.loading, self.hydrodynamics.viscosity
        pressure = DEFAULT_PRESSURE if load.pressure is None else load.pressure
        d_mean = 2.0 * self.material.radius_mean
        rho = self.material.density
        iv = load.viscous_number
        if iv is not None and load.inertial_number is None and load.shear_rate is None:
            i_target = 0.14 if iv >= 0.028 else 5.0 * iv
        elif iv is None and load.inertial_number is None:
            i_target = 0.005 if not eta else 0.14
        else:
            i_target = load.inertial_number

        def rate_at(pressure: float) -> float:
            if load.shear_rate is not None:
                return load.shear_rate
            return i_target / (d_mean * math.sqrt(rho / pressure))

        if iv is None:
            return Rates(pressure, rate_at(pressure), eta or 0.0)
        if load.iv_control == "viscosity":
            if eta is not None:
                raise ValueError(
                    "hydrodynamics.viscosity is derived from loading.viscous_number when "
                    "loading.iv_control = 'viscosity': give one of them"
                )
            rate = rate_at(pressure)
            return Rates(pressure, rate, iv * pressure / rate)
        if eta is None or eta <= 0:
            raise ValueError(
                f"loading.iv_control = '{load.iv_control}' needs hydrodynamics.viscosity > 0"
            )
        if load.iv_control == "shear_rate":
            if load.shear_rate is not None or load.inertial_number is not None:
                raise ValueError(
                    "loading.shear_rate and loading.inertial_number are derived from "
                    "loading.viscous_number when loading.iv_control = 'shear_rate'"
                )
            return Rates(pressure, iv * pressure / eta, eta)
        if load.pressure is not None:
            raise ValueError(
                "loading.pressure is derived from loading.viscous_number when "
                "loading.iv_control = 'pressure'"
            )
        if load.shear_rate is None:
            raise ValueError("loading.iv_control = 'pressure' needs loading.shear_rate")
        return Rates(eta * load.shear_rate / iv, load.shear_rate, eta)

    def shear_rate(self) -> float:
        """Imposed γ̇ [1/s]."""
        return self.rates().shear_rate


@dataclass(frozen=True)
class Rates:
    """Resolved loading of a run: P [Pa], γ̇ [1/s], η [Pa s]."""

    pressure: float
    shear_rate: float
    viscosity: float

    @property
    def viscous_number(self) -> float:
        return self.viscosity * self.shear_rate / self.pressure


SECTIONS = ("material", "geometry", "loading", "hydrodynamics", "compaction", "numerics",
            "output")
# fields left out of the run id: they change neither the trajectory nor the samples
NOT_IDENTITY = (("loading", "strain"), ("output", "steady_min_strain"),
                ("output", "snapshots"), ("output", "snapshot_interval"))
# fields added after results existed, left out of the run id at these (their default)
# values: a run that does not use them keeps the id it had before they existed
LATER_FIELDS = {("numerics", "time_step"): "per_sphere", ("numerics", "maxwell_dt_factor"): None,
                ("numerics", "maxwell_in_solve"): False,
                ("hydrodynamics", "remesh_method"): "rebuild",
                ("hydrodynamics", "resistance"): "leading"}


def _hash(data: Any) -> str:
    text = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def format_errors(exc: ValidationError, prefix: str) -> str:
    lines = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"])
        where = f"{prefix}{loc}" if loc else prefix.rstrip(".") or "(top level)"
        value = err.get("input")
        shown = "" if isinstance(value, dict) else f" (got {value!r})"
        lines.append(f"{where}: {err['msg']}{shown}")
    return "; ".join(lines)
