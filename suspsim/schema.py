"""Names, units and long names of everything a run dataset and the collected dataset hold:
one place that the recorder, the dataset writer, the collection, the microstructure, the
figures and docs/datasets.md share.

`run_variables()` and `steady_variables()` list every variable and coordinate (name,
dimensions, units, long name); `variable(name)` and `steady_variable(name)` look one up, and
raise KeyError for a name that is not declared here, so that nothing reaches a dataset
without units and a long name. `markdown()` renders the tables of docs/datasets.md
(`python -m suspsim.schema docs/datasets.md` rewrites them there).

Imports neither numpy-heavy simulator modules nor numba: the collection and the report use it.
"""

from __future__ import annotations

import re
import sys
from dataclasses import dataclass
from pathlib import Path

from . import outputs

# stress shares recorded per sample (each term's, declared in outputs.py); shares of terms
# that are not in the model (lubrication, fluid) are recorded as exact zeros so that sums
# over shares stay defined
STRESS_TERMS = tuple(share.name for share in outputs.shares())
# the terms' sampled scalars (outputs.py)
TERM_SCALARS = {s.name: s for s in outputs.scalars()}
# scalar time series, in this order (the recorder's names: `strain` is stored as the
# variable `strain_measured`, the dimension coordinate `strain` is the sample mark)
SAMPLE_FIELDS = (
    "time", "strain", "shear_rate", "height", "T_x", "T_y", "mu", "phi", "phi_contact",
    "phi_bulk", "I", "I_v",
    *(f"tau_{t}" for t in STRESS_TERMS), *(f"sigma_yy_{t}" for t in STRESS_TERMS),
    *TERM_SCALARS, "dt",
)
# full tensors recorded as sigma_<term> [strain, 3, 3]
TENSOR_TERMS = tuple(share.name for share in outputs.shares() if share.tensor)
# per-sample angular sums [samples, len(MICRO_SUMS), bins], reduced over the steady window
MICRO_FIELD = "microstructure_sums"
# per-sample height-bin sums [samples, len(PROFILE_SUMS), bins], reduced over the window
PROFILE_FIELD = "profile_sums"
# steady-state means <name>_steady and errors <name>_steady_err (with the tau_* and
# sigma_yy_* shares)
STEADY_FIELDS = (
    "mu", "phi", "phi_bulk", "phi_contact", "T_x", "T_y", "I_v", "I", "coordination",
)
# suffixes of the steady statistics of a run dataset: <name>_steady<suffix>
STEADY_SUFFIXES = {
    "": "steady-state mean of {name} over the steady window",
    "_err": "standard error of {name}_steady, sqrt(var g / n)",
    "_n_eff": "effective number of independent samples of {name} in the steady window, n / g",
    "_inefficiency": "statistical inefficiency g of {name} (samples per independent sample)",
}
# the statuses a run dataset can have (attribute and coordinate `status`)
STATUSES = {
    "done": "the run reached its strain and a steady state: the *_steady values are its "
            "steady means",
    "unsteady": "the run reached its strain without a steady state (too short, still "
                "drifting or too few effective samples: attribute steady_reason says which); "
                "the *_steady values are averages over the best window there was, or NaN "
                "when there was none",
    "failed": "the run stopped early (diverged): the samples up to the failure are kept, "
              "every steady value is NaN and attribute error says why",
}

STRESS_SIGN_CONVENTION = (
    "compression-positive Love-Weber sums (= -Cauchy): sigma_yy_* > 0 in compression, "
    "tau_* = -sigma_xy > 0 resisting the imposed shear; T_x = -F_x/S, T_y = F_y/S with F "
    "the load of the sample on the top plate"
)
CONVENTIONS = "CF-1.10"
REFERENCES = (
    "Marzougui, D., Chareyre, B., Chauchat, J. (2015) Microscopic origins of shear stress "
    "in dense fluid-grain mixtures. Granular Matter 17, 297-309, "
    "doi:10.1007/s10035-015-0560-6; Boyer, F., Guazzelli, E., Pouliquen, O. (2011) Unifying "
    "suspension and granular rheology. Phys. Rev. Lett. 107, 188301, "
    "doi:10.1103/PhysRevLett.107.188301"
)

_SHARE_NAMES = {share.name: share.long_name for share in outputs.shares()}

UNITS = {
    "time": "s", "strain": "1", "shear_rate": "1/s", "height": "m", "T_x": "Pa", "T_y": "Pa",
    "mu": "1", "phi": "1", "phi_contact": "1", "phi_bulk": "1", "I": "1", "I_v": "1",
    "dt": "s", **{name: s.units for name, s in TERM_SCALARS.items()},
}
LONG_NAMES = {
    "time": "simulated time since the start of shear",
    "strain": "shear strain of the sample mark (k * output.record_interval)",
    "strain_measured": "shear strain reached when the sample was taken (the integral of "
                       "the shear rate; at most one time step past the mark `strain`)",
    "shear_rate": "measured shear rate V / H (relative speed of the plates over the gap)",
    "height": "gap height H between the plates",
    "T_x": "shear stress on the top plate", "T_y": "normal stress on the top plate",
    "mu": "stress ratio T_x / T_y", "phi": "solid fraction (smooth radii, whole cell)",
    "phi_contact": "solid fraction with the contact radii: a (1 + eps_r / 2) in threshold "
    "mode, a in offset mode",
    "phi_bulk": "solid fraction of the central band (output.bulk_band of H)",
    "I": "inertial number shear_rate d sqrt(rho / T_y)",
    "I_v": "viscous number eta shear_rate / T_y", "dt": "time step",
    **{name: s.long_name for name, s in TERM_SCALARS.items()},
    **{f"sigma_{t}": f"stress tensor of {_SHARE_NAMES[t]}, compression-positive"
       for t in TENSOR_TERMS},
    **{f"tau_{t}": f"share of the shear stress -sigma_xy carried by {n}"
       for t, n in _SHARE_NAMES.items()},
    **{f"sigma_yy_{t}": f"share of the normal stress sigma_yy carried by {n}"
       for t, n in _SHARE_NAMES.items()},
}


def unit(name: str) -> str:
    """Unit of a time series or steady variable name (stresses in Pa)."""
    if name.startswith(("tau_", "sigma_")):
        return "Pa"
    return UNITS.get(name, "1")


def steady_names(sample_names) -> list[str]:
    """The series that get steady statistics, in order: STEADY_FIELDS, then the tau_* and
    sigma_yy_* shares among `sample_names`."""
    return [*STEADY_FIELDS, *(k for k in sample_names if k.startswith(("tau_", "sigma_yy_")))]


# every series with steady statistics in a run dataset (the recorder records all shares)
RUN_STEADY_NAMES = tuple(steady_names(SAMPLE_FIELDS))

# -- angular microstructure (dimension theta) ------------------------------------------
# per-bin sums of one sample, in this order (the row of a sample is [len(MICRO_SUMS), bins])
MICRO_SUMS = ("n_contact", "n_pairs", "gap", "vn", "vs", "tau_lub_normal", "tau_lub_shear",
              "tau_contact")
MICRO_PROFILES = ("contact_density", "gap_mean", "vn_mean", "vs_mean", "tau_lub_density",
                  "tau_lub_normal_density", "tau_lub_shear_density", "tau_contact_density")
MICRO_UNITS = {"contact_density": "1/rad", "tau_lub_density": "1/rad",
               "tau_lub_normal_density": "1/rad", "tau_lub_shear_density": "1/rad",
               "tau_contact_density": "1/rad"}
MICRO_LONG_NAMES = {
    "contact_density": "contacts per sphere and per radian, N_c / (dtheta N_s)",
    "gap_mean": "mean gap h / (a_i + a_j) of the interactions",
    "vn_mean": "mean normal relative velocity / ((a_i + a_j) shear rate), > 0 separating",
    "vs_mean": "mean in-plane shear velocity of the surfaces / ((a_i + a_j) shear rate)",
    "tau_lub_density": "lubrication (normal + shear) share of tau per radian / P",
    "tau_lub_normal_density": "normal lubrication share of tau per radian / P",
    "tau_lub_shear_density": "shear lubrication share of tau per radian / P",
    "tau_contact_density": "contact share of tau per radian / P (sphere pairs)",
}

# -- gap profiles (dimension y) --------------------------------------------------------
# per-bin values of one sample, in this order (the row of a sample is
# [len(PROFILE_SUMS), bins]): mass [kg], x momentum [kg m/s], x momentum over shear rate
# times height [kg], solid fraction, and the pair shares of tau per bin volume [Pa]
PROFILE_TAU_SHARES = tuple(share.name for share in outputs.shares() if share.pair)
PROFILE_SUMS = ("mass", "momentum_x", "momentum_x_scaled", "phi",
                *(f"tau_{t}" for t in PROFILE_TAU_SHARES))
PROFILES = ("profile_velocity", "profile_velocity_scaled", "profile_phi",
            *(f"profile_tau_{t}" for t in PROFILE_TAU_SHARES))
# the standard error of each profile bin over the steady window, from the per-sample
# values' statistical inefficiency (as for the steady means)
PROFILE_ERRORS = tuple(f"{n}_err" for n in PROFILES)
PROFILE_UNITS = {"profile_velocity": "m/s", "profile_velocity_scaled": "1",
                 "profile_phi": "1", **{f"profile_tau_{t}": "Pa" for t in PROFILE_TAU_SHARES}}
PROFILE_LONG_NAMES = {
    "profile_velocity": "mean x velocity of the spheres whose centre is in the height bin "
                        "(mass-weighted, glued spheres included)",
    "profile_velocity_scaled": "profile_velocity / (shear rate H), from -1/2 at the bottom "
                               "plate to 1/2 at the top one in a uniform shear",
    "profile_phi": "solid fraction of the height bin (exact sphere-slice volumes)",
    **{f"profile_tau_{t}": f"pair part of tau_{t} per height bin: the Love-Weber sum of "
       "the pairs whose midpoint is in the bin over the bin volume (their mean over the "
       f"bins is the pair part of tau_{t})" for t in PROFILE_TAU_SHARES},
}


# -- bulk values (suspsim.analysis.bulk) ----------------------------------------------
# the shear rate and viscous number of the central band (output.bulk_band of H, y/H in
# [0.2, 0.8] by default) from the steady scaled velocity profile; the solid fraction of
# that band is phi_bulk, the bulk mu the boundary mu (uniform in steady plane shear)
BULK_LONG_NAMES = {
    "shear_rate_ratio_bulk": "central shear rate over the nominal one V / H: mean over "
    "the steady window of the least-squares slope of each sample's scaled velocity profile "
    "against y / H over the bins inside the band of phi_bulk (output.bulk_band of H); for "
    "datasets written without it, collect takes the slope of profile_velocity_scaled, "
    "weighted by its errors",
    "shear_rate_ratio_bulk_err": "standard error of shear_rate_ratio_bulk, from the time "
    "series of the per-sample slopes (statistical inefficiency); for datasets written "
    "without it, the weighted fit's, the bins taken as independent (2-3 times too small)",
    "I_v_bulk": "bulk viscous number eta shear_rate_ratio_bulk (V / H) / P, P the imposed "
    "normal stress (sigma_yy is uniform across the gap and its mean T_y equals P)",
    "I_v_bulk_err": "standard error of I_v_bulk (from that of shear_rate_ratio_bulk)",
}


# -- the catalogue ---------------------------------------------------------------------
@dataclass(frozen=True)
class Var:
    """One variable or coordinate of a dataset: dimensions, units, long name. A text
    variable (a label, an id) has units TEXT: none on disk (CF)."""

    name: str
    dims: tuple[str, ...]
    units: str
    long_name: str

    @property
    def attrs(self) -> dict[str, str]:
        if self.units == TEXT:
            return {"long_name": self.long_name}
        return {"units": self.units, "long_name": self.long_name}


TEXT = ""  # the units of a text variable: it has none


# scalar coordinates of a run dataset (each becomes a coordinate along `run` when runs are
# concatenated), and the campaign labels they come from
LABEL_COORDS = {"series": "series", "variant": "variant", "I_v": "I_v_nominal",
                "roughness": "roughness", "seed": "seed"}
_RUN_SCALAR_COORDS = (
    Var("run", (), TEXT, "run id: hash of the run configuration (attribute run_id)"),
    Var("campaign", (), TEXT, "name of the campaign the run was run for ('' if none)"),
    Var("task", (), "1", "index of the run in its campaign's expansion (-1 if none)"),
    Var("status", (), TEXT, "how the run ended: done, unsteady or failed"),
    Var("series", (), TEXT, "campaign label: the control series of the run ('' if none)"),
    Var("variant", (), TEXT, "campaign label: the variant of the run ('' if none)"),
    Var("I_v_nominal", (), "1", "campaign label I_v: the nominal viscous number (eta "
        "shear_rate / P of the configuration for runs outside a series)"),
    Var("roughness", (), "1", "roughness eps_r of the spheres (material.roughness, in "
        "units of the radius)"),
    Var("seed", (), "1", "random seed of the packing"),
)


def run_variables() -> list[Var]:
    """Every variable and coordinate of a run dataset (a sweep label adds one scalar
    coordinate more: see label_variable)."""
    out = [Var("strain", ("strain",), "1", LONG_NAMES["strain"]),
           Var("strain_measured", ("strain",), "1", LONG_NAMES["strain_measured"])]
    out += [Var(name, ("strain",), unit(name), LONG_NAMES[name])
            for name in SAMPLE_FIELDS if name != "strain"]
    out += [Var(f"sigma_{t}", ("strain", "row", "col"), "Pa", LONG_NAMES[f"sigma_{t}"])
            for t in TENSOR_TERMS]
    out += [Var("row", ("row",), TEXT, "row (first index) of a stress tensor: x, y or z"),
            Var("col", ("col",), TEXT, "column (second index) of a stress tensor: x, y or z")]
    for name in RUN_STEADY_NAMES:
        for suffix, text in STEADY_SUFFIXES.items():
            units = unit(name) if suffix in ("", "_err") else "1"
            out.append(Var(f"{name}_steady{suffix}", (), units, text.format(name=name)))
    out += [Var("steady_strain_start", (), "1", "strain at the start of the steady window"),
            Var("steady_strain_end", (), "1", "strain at the end of the steady window")]
    out.append(Var("theta", ("theta",), "rad",
                   "angle of the pair direction in the xy-plane from x (bin centres on "
                   "[0, pi))"))
    out += [Var(n, ("theta",), MICRO_UNITS.get(n, "1"), MICRO_LONG_NAMES[n])
            for n in MICRO_PROFILES]
    out.append(Var("y", ("y",), "1", "height y / H of the bin centre (bins of equal "
                   "height on [0, 1], output.profile_bins of them)"))
    out += [Var(n, ("y",), PROFILE_UNITS[n], PROFILE_LONG_NAMES[n]) for n in PROFILES]
    out += [Var(f"{n}_err", ("y",), PROFILE_UNITS[n], f"standard error of {n} (per-sample "
                "values over the steady window, sqrt(var g / n))") for n in PROFILES]
    out += list(_RUN_SCALAR_COORDS)
    out += [Var(n, (), "1", t) for n, t in BULK_LONG_NAMES.items()]
    return out


# coordinates of the collected dataset (dimension run), in this order
STEADY_COORDS = (
    Var("run", ("run",), TEXT, "run id: hash of the run configuration"),
    Var("run_id", ("run",), TEXT, "run id (the same as the index run, for older scripts)"),
    Var("task", ("run",), "1", "index of the run in its campaign's expansion"),
    Var("status", ("run",), TEXT, "how the run ended: done or unsteady"),
    Var("I_v", ("run",), "1", "nominal viscous number: the campaign label I_v, else eta "
        "shear_rate / P of the configuration (the measured one is I_v_measured)"),
    Var("pressure", ("run",), "Pa", "imposed normal stress P"),
    Var("viscosity", ("run",), "Pa s", "fluid viscosity eta (0: dry)"),
    Var("shear_rate", ("run",), "1/s", "imposed shear rate"),
    Var("roughness", ("run",), "1", "roughness eps_r of the spheres (in units of the "
        "radius)"),
    Var("variant", ("run",), TEXT, "campaign label: variant ('' if none)"),
    Var("series", ("run",), TEXT, "campaign label: control series ('' if none)"),
    Var("seed", ("run",), "1", "random seed of the packing"),
    Var("wet", ("run",), "1", "1 if a fluid acts (lubrication or pore pressure), else 0"),
    Var("git_commit", ("run",), TEXT, "commit of the suspsim code that ran the run, "
        "'-dirty' appended when it had uncommitted changes ('' if not recorded: runs "
        "collected before it was kept)"),
)
# what each run cost, from its attributes (NaN if not recorded): a collected file made of
# runs from several machines and sessions keeps them beside the code that ran each
RUN_COST = (
    Var("steps", ("run",), "1", "time steps of the shear"),
    Var("wall_time_shear", ("run",), "s", "wall time of the shear, over all its invocations "
        "(of the last one only for a run resumed from a checkpoint of before this was "
        "kept)"),
)
# each run's whole configuration, so that steady.nc alone says how every run was made
RUN_CONFIG = Var("config", ("run",), TEXT, "the run's full configuration, every field, as "
                 "JSON (the attribute config of its run dataset; '' for a run collected "
                 "before it was kept)")
CAMPAIGN_COORD = Var("campaign", ("run",), TEXT,
                     "campaign of the run (only when runs of several campaigns are merged)")


def steady_out_name(name: str) -> str:
    """Name in steady.nc of a run's steady series: the coordinate names (I_v) take the
    suffix _measured."""
    return f"{name}_measured" if name in {c.name for c in STEADY_COORDS} else name


def steady_variables() -> list[Var]:
    """Every variable and coordinate of the collected dataset steady.nc (a sweep label adds
    one coordinate more, the coordinate campaign appears when several are merged)."""
    out = list(STEADY_COORDS) + [CAMPAIGN_COORD]
    for name in RUN_STEADY_NAMES:
        base = steady_out_name(name)
        what = f"{base} (= {name}_steady of the run)" if base != name else name
        out += [Var(base, ("run",), unit(name), f"steady-state mean of {what}"),
                Var(f"{base}_err", ("run",), unit(name), f"standard error of {base}"),
                Var(f"{base}_n_eff", ("run",), "1",
                    f"effective number of independent samples of {base}")]
    out += [Var("steady_strain_start", ("run",), "1", "strain at the start of the steady "
                "window"),
            Var("steady_strain_end", ("run",), "1", "strain at the end of the steady window"),
            *RUN_COST, RUN_CONFIG]
    out += [Var(n, ("run",), "1", t) for n, t in BULK_LONG_NAMES.items()]
    for v in run_variables():
        if v.dims in (("theta",), ("y",)) and v.name not in ("theta", "y"):
            out.append(Var(v.name, ("run", *v.dims), v.units, v.long_name))
        elif v.name in ("theta", "y"):
            out.append(v)
    return out


def _index(variables: list[Var]) -> dict[str, Var]:
    return {v.name: v for v in variables}


_RUN = _index(run_variables())
_STEADY = _index(steady_variables())


def variable(name: str) -> Var:
    """The run-dataset variable or coordinate `name`; KeyError if it is not declared."""
    return _RUN[name]


def steady_variable(name: str) -> Var:
    """The steady.nc variable or coordinate `name`; KeyError if it is not declared."""
    return _STEADY[name]


def label_variable(name: str, dims: tuple[str, ...] = ()) -> Var:
    """A campaign label that is not one of LABEL_COORDS: a sweep over the configuration
    field `name` (a dotted path), with the unit its description gives."""
    return Var(name, dims, config_unit(name),
               f"campaign label: swept value of the configuration field {name}")


def config_unit(path: str) -> str:
    """Unit of a configuration field (dotted path) from the '[unit]' of its description;
    '1' when it gives none."""
    from .config import RunConfig  # pydantic only: no simulator import

    model, field = RunConfig, None
    for key in path.split("."):
        fields = getattr(model, "model_fields", {})
        if key not in fields:
            return "1"
        field = fields[key]
        model = field.annotation
    found = [u for u in re.findall(r"\[([^\[\],]+)\]", (field.description or "") if field else "")
             if u.strip() not in ("", "float", "int")]
    return found[-1].strip() if found else "1"


# -- attributes ------------------------------------------------------------------------
PROVENANCE_ATTRIBUTES = {
    "suspsim_version": "version of the suspsim package that wrote the file",
    "git_commit": "commit of the suspsim checkout that wrote the file ('' when the package "
                  "is not in a git checkout)",
    "git_dirty": "1 if that checkout had uncommitted changes to tracked files, 0 if not, "
                 "-1 when unknown",
    "python_version": "Python version", "numpy_version": "numpy version",
    "numba_version": "numba version", "scipy_version": "scipy version",
    "xarray_version": "xarray version", "netcdf4_version": "netCDF4 version",
    "host": "name of the machine that wrote the file",
    "command_line": "the command line of the process that wrote the file",
    "created": "when the file was written (UTC, ISO 8601)",
}
CF_ATTRIBUTES = {
    "Conventions": f"'{CONVENTIONS}': names, units and long names follow the CF conventions "
                   "where they apply",
    "title": "what the file holds", "history": "when and by which command the file was "
    "written", "source": "'suspsim <version>'", "references": "the papers of the model "
    "(Marzougui et al. 2015) and of the reference law (Boyer et al. 2011)",
}
RUN_ATTRIBUTES = {
    **CF_ATTRIBUTES, **PROVENANCE_ATTRIBUTES,
    "start_time": "when the run started (UTC; a resumed run keeps the time of its first "
                  "start)",
    "end_time": "when the run ended and its dataset was assembled (UTC)",
    "run_id": "run id: the first 12 hex digits of the SHA-256 of the configuration's "
              "canonical JSON",
    "campaign": "campaign name ('' for a run outside a campaign)",
    "config": "the full run configuration as JSON (RunConfig.model_validate_json reads it "
              "back)",
    "labels": "the campaign labels of the run as JSON (what varies: series, I_v, variant, "
              "roughness, seed, a sweep field); also scalar coordinates",
    "task": "index of the run in its campaign's expansion (-1 outside a campaign)",
    "seed": "random seed of the packing", "status": "done, unsteady or failed",
    "error": "why a failed run stopped ('' otherwise)",
    "steady_reason": "why an unsteady run has no steady state ('' otherwise)",
    "steady_strain_needed": "for a run short of effective samples: the strain to which it must "
                            "shear for its steady window to hold them, at its measured "
                            "statistical inefficiency (NaN otherwise)",
    "steady_method": "how the steady window was chosen and the errors computed",
    "stress_sign_convention": "the sign convention of the stresses",
    "packing_id": "id of the prepared packing the run started from",
    "threads": "numba threads the run's kernels used (its last invocation; results are "
               "bit-identical for one thread count only)",
    "format_version": "version of the run dataset's format (absent: written before it was "
                      "recorded); a newer one than the reading suspsim knows is skipped",
    "n_particles": "number of spheres",
    "n_glued_bottom": "spheres glued to the bottom plate",
    "n_glued_top": "spheres glued to the top plate",
    "cell_length": "cell length L in x [m]", "cell_width": "cell width W in z [m]",
    "steps": "time steps of the shear",
    "compaction_steps": "time steps the compaction of the packing took (also for a packing "
                        "reused from the cache)",
    "wall_time_preparation": "wall time of the packing preparation [s]",
    "wall_time_shear": "wall time of the shear [s], summed over its invocations (resumed "
                       "or extended; of the last one only when resumed from a checkpoint "
                       "written before the sum was kept)",
    "hydrodynamic_terms": "the hydrodynamic terms in the model",
    "wet": "1 if a fluid acts (lubrication or pore pressure)",
    "viscosity": "fluid viscosity eta [Pa s]", "pressure": "imposed normal stress P [Pa]",
    "imposed_shear_rate": "imposed shear rate [1/s]",
    "roughness": "roughness eps_r of the spheres (material.roughness)",
    "n_snapshots": "VTK snapshots written",
    **outputs.statistics(),
    "solver_iterations_per_step": "mean conjugate-gradient iterations of the implicit "
                                  "lubrication dashpots per step (implicit runs)",
    "solver_unconverged": "steps whose implicit solve stopped at its iteration limit above "
                          "numerics.implicit_tolerance (implicit runs)",
    "auto_implicit_step_fraction": "fraction of the shear's time steps whose lubrication "
                                   "dashpots were implicit (numerics.lubrication_integration "
                                   "= 'auto' only)",
    "auto_implicit_strain_fraction": "fraction of the shear strain made with implicit "
                                     "lubrication dashpots ('auto' only)",
    "auto_switches": "switches between explicit and implicit dashpots after the first choice "
                     "('auto' only)",
}
STEADY_ATTRIBUTES = {
    **CF_ATTRIBUTES, **PROVENANCE_ATTRIBUTES,
    "collected_as": "how the runs were selected, as JSON: the campaign name and the "
                    "campaign file (absolute path; '' for a whole folder), so that the "
                    "report collects them again the same way",
    "campaign": "name of the collected campaign (several: comma-separated, and the "
                "coordinate campaign)",
    "stress_sign_convention": "the sign convention of the stresses",
    "n_runs": "number of runs collected",
    "included": "the collected datasets whose runs were added (collect --include), as a "
                "JSON list of their absolute paths; absent when none",
    # Boyer et al.'s law fitted to the campaign (suspsim.analysis.fit): for a campaign with
    # several variants each fit's names carry the variant, fit_<variant>_mu1, ...
    "fit_reduced_chi2": "reduced chi-square of the fit of Boyer et al.'s law (per variant: "
                        "fit_<variant>_reduced_chi2, likewise for every fit_ attribute)",
    "fit_n_points": "runs in the fit of Boyer et al.'s law (dry runs as I_v = 0)",
    "fit_verdict": "'identifiable', or 'refused: <reason>' when the runs do not determine the "
                   "law's four parameters (then no fitted value is stored)",
    "fit_runs": "run ids of the runs fitted, space-separated",
    "fit_with_unsteady": "1 if the fits take the runs of status 'unsteady' too (collect "
                         "--fit-unsteady), 0 if they leave them out",
    "fit_basis": "'nominal': the law is fitted at I_v_measured and phi_contact; 'bulk' "
                 "(collect --bulk): at I_v_bulk and phi_bulk, the values of the central band "
                 "(absent: collected before the choice existed, nominal)",
    "fit_max_correlation": "largest |correlation| of two fitted parameters",
    "fit_condition": "condition number of the fit's normal matrix (unit columns)",
    **{f"fit_{k}{suffix}": f"{what} of {k} in Boyer et al.'s law fitted to the campaign"
       for k in ("mu1", "mu2", "I0", "phi_m")
       for suffix, what in (("", "fitted value"), ("_err", "standard error"),
                            ("_ci95_low", "lower end of the 95 % interval"),
                            ("_ci95_high", "upper end of the 95 % interval"))},
}


# -- docs/datasets.md ------------------------------------------------------------------
BEGIN, END = "<!-- BEGIN schema tables -->", "<!-- END schema tables -->"


def _table(variables: list[Var]) -> list[str]:
    rows = ["| name | dimensions | units | meaning |", "|---|---|---|---|"]
    rows += [f"| `{v.name}` | {', '.join(v.dims) or '(scalar)'} | {v.units or '(text)'} | "
             f"{v.long_name} |" for v in variables]
    return rows


def _attr_table(attrs: dict[str, str]) -> list[str]:
    rows = ["| attribute | meaning |", "|---|---|"]
    rows += [f"| `{k}` | {v} |" for k, v in attrs.items()]
    return rows


def _stats_table(names, suffixes: tuple[str, ...], what: str) -> list[str]:
    """One row per steady quantity: its statistics' names (base + suffix) in one cell."""
    rows = ["| names | dimensions | units | meaning |", "|---|---|---|---|"]
    for name, base in names:
        cells = ", ".join(f"`{base}{s}`" for s in suffixes)
        units = unit(name)
        dimensionless = [f"`{base}{s}`" for s in suffixes if s in ("_n_eff", "_inefficiency")]
        if units != "1" and dimensionless:
            units = f"{units} ({', '.join(dimensionless)}: 1)"
        rows.append(f"| {cells} | {what} | {units} | {LONG_NAMES.get(name, name)} |")
    return rows


def markdown() -> str:
    """The generated tables of docs/datasets.md (between the BEGIN/END markers)."""
    run = run_variables()
    stats = {f"{n}_steady{s}" for n in RUN_STEADY_NAMES for s in STEADY_SUFFIXES}
    lines = ["### Run dataset `DIR/runs/<run_id>.nc`", "", "Coordinates and time series:", ""]
    lines += _table([v for v in run if v.dims[:1] in (("strain",), ("row",), ("col",))])
    lines += ["", ("Steady state, scalars (NaN when the run has no steady window): for each "
                   "quantity `<name>_steady` (mean), `<name>_steady_err` (standard error "
                   "sqrt(var g / n)), `<name>_steady_n_eff` (effective samples n / g), "
                   "`<name>_steady_inefficiency` (statistical inefficiency g):"), ""]
    lines += _stats_table([(n, f"{n}_steady") for n in RUN_STEADY_NAMES],
                          tuple(STEADY_SUFFIXES), "(scalar)")
    lines += ["", "The steady window:", ""]
    lines += _table([v for v in run if v.name.startswith("steady_strain")])
    lines += ["", ("Bulk values, from the steady profiles (NaN without them; "
                   "suspsim/analysis/bulk.py):"), ""]
    lines += _table([v for v in run if v.name in BULK_LONG_NAMES])
    lines += ["", ("Steady-window microstructure (dimension `theta`) and gap profiles "
                   "(dimension `y`):"), ""]
    lines += _table([v for v in run if v.dims in (("theta",), ("y",))])
    lines += ["", ("Scalar coordinates (labels of the run; along `run` once runs are "
                   "concatenated; a sweep adds one named by its field path, e.g. "
                   "`loading.inertial_number`):"), ""]
    lines += _table([v for v in run if v.dims == () and v.name not in stats
                     and not v.name.startswith("steady_strain")
                     and v.name not in BULK_LONG_NAMES])
    lines += ["", "Attributes:", ""] + _attr_table(RUN_ATTRIBUTES)
    lines += ["", "Statuses:", "", "| status | meaning |", "|---|---|"]
    lines += [f"| `{k}` | {v} |" for k, v in STATUSES.items()]
    lines += ["", "### Collected dataset `DIR/steady.nc`", "",
              ("Coordinates (dimension `run`, indexed by the run id; a sweep adds a "
               "coordinate named by its field path):"), ""]
    steady = steady_variables()
    coords = [*STEADY_COORDS, CAMPAIGN_COORD]
    lines += _table([v for v in steady if v in coords or v.name in ("theta", "y")])
    lines += ["", ("Steady values on `run`: for each quantity `<name>` (the run's "
                   "`<name>_steady`), `<name>_err` and `<name>_n_eff`:"), ""]
    lines += _stats_table([(n, steady_out_name(n)) for n in RUN_STEADY_NAMES],
                          ("", "_err", "_n_eff"), "run")
    collected = {f"{steady_out_name(n)}{s}" for n in RUN_STEADY_NAMES
                 for s in ("", "_err", "_n_eff")}
    lines += ["", "Other variables:", ""]
    lines += _table([v for v in steady if v not in coords and v.name not in ("theta", "y")
                     and v.name not in collected])
    lines += ["", "Attributes:", ""] + _attr_table(STEADY_ATTRIBUTES)
    return "\n".join([BEGIN, *lines, END])


def write_markdown(path: Path) -> None:
    """Replace the generated tables in `path` (between BEGIN and END) by markdown()."""
    text = Path(path).read_text()
    start, stop = text.index(BEGIN), text.index(END) + len(END)
    Path(path).write_text(text[:start] + markdown() + text[stop:])


if __name__ == "__main__":  # python -m suspsim.schema docs/datasets.md
    write_markdown(Path(sys.argv[1]))
