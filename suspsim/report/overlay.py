"""Reference results beside a campaign's own (`suspsim report DIR --reference FILE`).

FILE is another campaign's collected steady.nc, typically one of the N = 1000 reference
results shipped in the repository's validation/ folder. Its lubricated runs of one variant
are averaged over seeds for each I_v (and roughness, where it varies). Each point's error
is the larger of the runs' largest standard error and half the spread of the seeds, as in
docs/validation.md. figures.draw_reference draws them in figures 9 to 12 beside the
campaign's own, and
report.md gets a table of the differences at the I_v values the two have in common.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import xarray as xr

from . import figures as F


@dataclass(frozen=True)
class ReferenceSeries:
    """One line of reference points: label (legend), iv [k] (nominal I_v), mu, mu_err,
    phi, phi_err [k] (dimensionless), runs [k] (seeds averaged per point)."""

    label: str
    roughness: float
    iv: np.ndarray
    mu: np.ndarray
    mu_err: np.ndarray
    phi: np.ndarray
    phi_err: np.ndarray
    runs: np.ndarray


@dataclass(frozen=True)
class Reference:
    """The reference points of a collected steady.nc: source path, its campaign name,
    the variant used ('' when it has none), one ReferenceSeries per roughness."""

    source: Path
    campaign: str
    variant: str
    series: tuple[ReferenceSeries, ...]
    commit: str = ""


def _text(ds: xr.Dataset, coord: str) -> np.ndarray:
    n = ds.sizes["run"]
    return ds[coord].values.astype(str) if coord in ds.coords else np.full(n, "")


def _combine(values: np.ndarray, errors: np.ndarray) -> tuple[float, float]:
    """Mean over seeds; error: the larger of the largest standard error and half the
    spread."""
    spread = 0.5 * (values.max() - values.min())
    err = np.nanmax(errors) if np.isfinite(errors).any() else np.nan
    return float(values.mean()), float(np.nanmax([err, spread]))


def load_reference(path: Path, variant: str | None = None,
                   campaign_variants: Sequence[str] = ()) -> Reference:
    """The reference points of the collected dataset at `path`.

    variant: the variant whose runs to use. None: the only one the file has, else the
    only one it shares with the campaign (campaign_variants), else ValueError asking for
    one. ValueError too when the file is not a readable collected dataset, or has no
    lubricated run with a steady state."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"--reference {path}: no such file")
    try:
        with xr.open_dataset(path, engine="netcdf4") as ds:
            ds = ds.load()
    except (OSError, ValueError) as exc:
        raise ValueError(f"--reference {path}: not a readable netCDF file ({exc})") from None
    missing = [v for v in ("mu", "phi", "I_v") if v not in ds]
    if "run" not in ds.dims or missing:
        raise ValueError(f"--reference {path}: not a collected steady.nc (no "
                         f"{', '.join(missing) or 'run dimension'})")
    mu, mu_err = F.steady_values(ds, "mu")
    usable = ~F.dry_runs(ds) & np.isfinite(mu) & np.isfinite(ds["I_v"].values.astype(float))
    names = _text(ds, "variant")
    have = list(dict.fromkeys(names[usable].tolist()))
    if not have:
        raise ValueError(f"--reference {path}: no lubricated run with a steady state")
    if variant is None:
        shared = [v for v in have if v in set(campaign_variants)]
        if len(have) == 1:
            variant = have[0]
        elif len(shared) == 1:
            variant = shared[0]
        else:
            raise ValueError(f"--reference {path} holds the variants {', '.join(have)}: "
                             "choose one with --reference-variant")
    elif variant not in have:
        raise ValueError(f"--reference-variant {variant!r}: {path} has lubricated runs of "
                         f"the variants {', '.join(have)}")
    sel = np.flatnonzero(usable & (names == variant))
    phi, phi_err = F.steady_values(ds, "phi")
    iv = ds["I_v"].values.astype(float)
    eps = (ds["roughness"].values.astype(float) if "roughness" in ds.coords
           else np.full(ds.sizes["run"], np.nan))
    campaign = str(ds.attrs.get("campaign", "") or path.stem)
    series = []
    for e in np.unique(eps[sel]):
        in_e = sel[(eps[sel] == e) | (np.isnan(e) & np.isnan(eps[sel]))]
        points = sorted(set(np.round(iv[in_e], 12).tolist()))
        rows = []
        for x in points:
            k = in_e[np.round(iv[in_e], 12) == x]
            rows.append((x, *_combine(mu[k], mu_err[k]), *_combine(phi[k], phi_err[k]), k.size))
        label = f"reference: {campaign}" + (f", {variant}" if variant else "")
        if np.isfinite(e):
            label += rf", $\varepsilon_r$ = {e:g}"
        cols = np.array(rows, dtype=float).T
        series.append(ReferenceSeries(label, float(e), *cols[:5], cols[5].astype(int)))
    return Reference(path, campaign, variant, tuple(series), str(ds.attrs.get("git_commit", "")))


def table(reference: Reference, steady: xr.Dataset) -> str:
    """Markdown: the campaign's lubricated runs, averaged over seeds per variant, series,
    roughness and I_v, beside the reference point at the same I_v and roughness;
    differences with their combined error."""
    mu, mu_err = F.steady_values(steady, "mu")
    phi, phi_err = F.steady_values(steady, "phi")
    iv = np.round(steady["I_v"].values.astype(float), 12)
    eps = (steady["roughness"].values.astype(float) if "roughness" in steady.coords
           else np.full(steady.sizes["run"], np.nan))
    usable = ~F.dry_runs(steady) & np.isfinite(mu)
    keys = list(zip(_text(steady, "variant"), _text(steady, "series"), eps, iv, strict=True))
    lines = ["| runs | I_v | mu | mu reference | Δmu | phi | phi reference | Δphi |",
             "|---|---|---|---|---|---|---|---|"]
    for key in dict.fromkeys(k for k, u in zip(keys, usable, strict=True) if u):
        variant, series, e, x = key
        ref = next((s for s in reference.series
                    if s.roughness == e or not (np.isfinite(s.roughness) and np.isfinite(e))),
                   None)
        hit = np.flatnonzero(np.round(ref.iv, 12) == x) if ref is not None else []
        if len(hit) == 0:
            continue
        j = hit[0]
        idx = np.array([i for i, k in enumerate(keys) if k == key and usable[i]])
        m, me = _combine(mu[idx], mu_err[idx])
        p, pe = _combine(phi[idx], phi_err[idx])
        name = " / ".join(str(v) for v in (variant, series) if v) or "(runs)"
        if np.isfinite(e):
            name += f", ε_r = {e:g}"
        lines.append(
            f"| {name} ({idx.size}) | {x:g} | {m:.3f} ± {me:.3f} | "
            f"{ref.mu[j]:.3f} ± {ref.mu_err[j]:.3f} | "
            f"{_difference(m, me, ref.mu[j], ref.mu_err[j])} | {p:.4f} ± {pe:.4f} | "
            f"{ref.phi[j]:.4f} ± {ref.phi_err[j]:.4f} | "
            f"{_difference(p, pe, ref.phi[j], ref.phi_err[j], relative=False)} |")
    if len(lines) == 2:
        return "No lubricated run of this campaign has the I_v and roughness of a reference point."
    return "\n".join(lines)


def _difference(value, err, ref, ref_err, relative: bool = True) -> str:
    """value − ref, relative (%) or absolute, and in units of the combined error."""
    combined = float(np.hypot(err, ref_err))
    sigmas = (f" ({(value - ref) / combined:+.1f} σ)" if combined > 0 and np.isfinite(combined)
              else "")
    if relative:
        return f"{100 * (value / ref - 1):+.1f} %{sigmas}"
    return f"{value - ref:+.4f}{sigmas}"
