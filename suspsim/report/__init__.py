"""Figures of the paper and the campaign report (the only place that imports matplotlib).

- `figures`: pure functions, dataset(s) -> matplotlib Axes, one per paper figure;
- `build`: `build_report(DIR)` renders them into DIR/report/ with a summary page.

The Boyer et al. (2011) law the figures and the table compare with, and its fit, are
suspsim.analysis's (its names are also here, for scripts that import them from here).
"""

from ..analysis.boyer import I0, MU1, MU2, PHI_M, boyer_mu, boyer_mu_contact, boyer_phi

__all__ = ["I0", "MU1", "MU2", "PHI_M", "boyer_mu", "boyer_mu_contact", "boyer_phi"]
