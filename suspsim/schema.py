"""Names, units and long names of everything a run dataset holds: one place that the
recorder, the dataset writer, the collection, the microstructure and the figures share."""

from __future__ import annotations

# stress shares recorded per sample; shares of terms that are not in the model
# (lubrication, fluid) are recorded as exact zeros so that sums over shares stay defined
STRESS_TERMS = ("contact", "lub_normal", "lub_shear", "fluid", "inertial")
# scalar time series, in this order
SAMPLE_FIELDS = (
    "time", "strain", "shear_rate", "height", "T_x", "T_y", "mu", "phi", "phi_contact",
    "phi_bulk", "I", "I_v", "pore_pressure",
    *(f"tau_{t}" for t in STRESS_TERMS), *(f"sigma_yy_{t}" for t in STRESS_TERMS),
    "coordination", "overlap_max", "dt",
)
# full tensors recorded as sigma_<term> [time, 3, 3]
TENSOR_TERMS = ("contact", "lub_normal", "lub_shear", "inertial")
# per-sample angular sums [time, len(MICRO_SUMS), bins], reduced over the steady window
MICRO_FIELD = "microstructure_sums"
# steady-state means <name>_steady and errors <name>_steady_err (with the tau_* and
# sigma_yy_* shares)
STEADY_FIELDS = (
    "mu", "phi", "phi_bulk", "phi_contact", "T_x", "T_y", "I_v", "I", "coordination",
)

STRESS_SIGN_CONVENTION = (
    "compression-positive Love-Weber sums (= -Cauchy): sigma_yy_* > 0 in compression, "
    "tau_* = -sigma_xy > 0 resisting the imposed shear; T_x = -F_x/S, T_y = F_y/S with F "
    "the load of the sample on the top plate"
)

UNITS = {
    "time": "s", "strain": "1", "shear_rate": "1/s", "height": "m", "T_x": "Pa", "T_y": "Pa",
    "mu": "1", "phi": "1", "phi_contact": "1", "phi_bulk": "1", "I": "1", "I_v": "1",
    "pore_pressure": "Pa", "coordination": "1", "overlap_max": "1", "dt": "s",
}
LONG_NAMES = {
    "T_x": "shear stress on the top plate", "T_y": "normal stress on the top plate",
    "mu": "stress ratio T_x / T_y", "phi": "solid fraction (smooth radii, whole cell)",
    "phi_contact": "solid fraction with the contact radii: a (1 + eps_r / 2) in threshold "
    "mode, a in offset mode",
    "phi_bulk": "solid fraction of the central band", "I": "inertial number",
    "I_v": "viscous number", "pore_pressure": "mean pore pressure",
    "coordination": "contacts per free sphere", "dt": "time step",
    "overlap_max": "largest overlap of two spheres over the smaller radius",
    "sigma_contact": "contact stress tensor (Love-Weber, compression-positive)",
    "sigma_inertial": "inertial (streaming) stress tensor, compression-positive",
    "sigma_lub_normal": "normal lubrication stress tensor, compression-positive",
    "sigma_lub_shear": "shear lubrication stress tensor, compression-positive",
}


def unit(name: str) -> str:
    """Unit of a time series or steady variable name (stresses in Pa)."""
    if name.startswith(("tau_", "sigma_")):
        return "Pa"
    return UNITS.get(name, "1")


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
