"""The Boyer, Guazzelli & Pouliquen (2011) rheology of dense suspensions (docs/model.md §7):
the reference curves of every I_v figure and of the report's table, in one place."""

from __future__ import annotations

import numpy as np

MU1 = 0.32  # friction coefficient at I_v -> 0
MU2 = 0.7  # limit of the contact part at large I_v
I0 = 0.005  # viscous number of the contact part's transition
PHI_M = 0.585  # solid fraction at I_v -> 0


def _iv(I_v) -> np.ndarray:
    iv = np.asarray(I_v, dtype=float)
    if np.any(iv < 0):
        raise ValueError("the viscous number I_v must be >= 0")
    return iv


def boyer_mu_contact(I_v, mu1=MU1, mu2=MU2, i0=I0):
    """Contact part of the friction coefficient, mu_c = mu1 + (mu2 - mu1) / (1 + I0 / I_v)
    (dimensionless; I_v dimensionless, scalar or array; mu_c(0) = mu1). The parameters
    default to Boyer et al.'s values (a fit passes its own)."""
    iv = _iv(I_v)
    # written as I_v / (I_v + I0) so that I_v = 0 (dry) gives mu1 without a division by zero
    return mu1 + (mu2 - mu1) * iv / (iv + i0)


def boyer_mu(I_v, mu1=MU1, mu2=MU2, i0=I0, phi_m=PHI_M):
    """Friction coefficient mu(I_v) = mu_c(I_v) + I_v + (5/2) phi_m I_v^(1/2)
    (dimensionless; I_v scalar or array)."""
    iv = _iv(I_v)
    return boyer_mu_contact(iv, mu1, mu2, i0) + iv + 2.5 * phi_m * np.sqrt(iv)


def boyer_phi(I_v, phi_m=PHI_M):
    """Solid fraction phi(I_v) = phi_m / (1 + I_v^(1/2)) (dimensionless; scalar or array)."""
    iv = _iv(I_v)
    return phi_m / (1.0 + np.sqrt(iv))
