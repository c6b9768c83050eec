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

from .. import collect
from ..uncertainty import pm, seed_mean
from . import figures as F
from .html import escape


@dataclass(frozen=True)
class ReferenceSeries:
    """One line of reference points: label (legend), its variant and roughness, iv [k]
    (nominal I_v), mu, mu_err, phi, phi_err [k] (dimensionless), runs [k] (seeds averaged
    per point), unsteady [k] (how many of them have status 'unsteady')."""

    label: str
    variant: str
    roughness: float
    iv: np.ndarray
    mu: np.ndarray
    mu_err: np.ndarray
    phi: np.ndarray
    phi_err: np.ndarray
    runs: np.ndarray
    unsteady: np.ndarray
    x: np.ndarray | None = None  # I_v where the points are drawn (bulk: mean I_v_bulk)


@dataclass(frozen=True)
class Reference:
    """The reference points of a collected steady.nc: source path, its campaign name, the
    variants used, one ReferenceSeries per variant and roughness; by_name: the campaign's
    runs go with the reference variant of their own name (else with the one variant used,
    whatever theirs)."""

    source: Path
    campaign: str
    variants: tuple[str, ...]
    series: tuple[ReferenceSeries, ...]
    by_name: bool = False
    commit: str = ""
    bulk: bool = False  # at the bulk values: I_v_bulk and phi_bulk (collect.at_bulk)

    def for_variants(self, variants: Sequence[str]) -> list[ReferenceSeries]:
        """The series to set beside the campaign's runs of these variants."""
        return [s for s in self.series if not self.by_name or s.variant in variants]


def _text(ds: xr.Dataset, coord: str) -> np.ndarray:
    n = ds.sizes["run"]
    return ds[coord].values.astype(str) if coord in ds.coords else np.full(n, "")


def _roughness(ds: xr.Dataset) -> np.ndarray:
    return (ds["roughness"].values.astype(float) if "roughness" in ds.coords
            else np.full(ds.sizes["run"], np.nan))


def _same_roughness(a: float, b: float | None) -> bool:
    """Equal, or unknown (NaN, None) on either side."""
    return b is None or a == b or not (np.isfinite(a) and np.isfinite(b))


def load_reference(path: Path, variant: str | None = None,
                   campaign_variants: Sequence[str] = (), bulk: bool = False) -> Reference:
    """The reference points of the collected dataset at `path`.

    variant: the variant whose runs to use, set beside every run of the campaign. None:
    the only one the file has; else every variant it shares with the campaign
    (campaign_variants), each set beside the campaign's runs of the same name; else
    ValueError asking for one. ValueError too when the file is not a readable collected
    dataset, or has no lubricated run with a steady state. bulk: the points at the bulk
    values (collect.at_bulk: phi is phi_bulk, each point drawn at its runs' mean I_v_bulk;
    computed from the file's profiles when it lacks them); they are still matched with the
    campaign's runs by nominal I_v."""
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
    if bulk:
        ds = collect.at_bulk(ds)
    mu, mu_err = F.steady_values(ds, "mu")
    phi, phi_err = F.steady_values(ds, "phi")
    iv = np.round(ds["I_v"].values.astype(float), 12)
    drawn_iv = np.asarray(ds["I_v_measured"].values, dtype=float) if bulk else iv
    eps = _roughness(ds)
    names = _text(ds, "variant")
    unsteady = F.unsteady_runs(ds)
    usable = ~F.dry_runs(ds) & np.isfinite(mu) & np.isfinite(iv)
    have = list(dict.fromkeys(names[usable].tolist()))
    if not have:
        raise ValueError(f"--reference {path}: no lubricated run with a steady state")
    by_name = False
    if variant is not None:
        if variant not in have:
            raise ValueError(f"--reference-variant {variant!r}: {path} has lubricated runs "
                             f"of the variants {', '.join(have)}")
        chosen = [variant]
    elif len(have) == 1:
        chosen = have
    else:
        chosen = [v for v in have if v in set(campaign_variants)]
        by_name = True
        if not chosen:
            raise ValueError(f"--reference {path} holds the variants {', '.join(have)}, "
                             "none of which this campaign has: choose one with "
                             "--reference-variant")
    campaign = str(ds.attrs.get("campaign", "") or path.stem)
    series = []
    for v in chosen:
        sel = np.flatnonzero(usable & (names == v))
        for e in np.unique(eps[sel]):
            in_e = sel[[_same_roughness(x, e) for x in eps[sel]]]
            rows = []
            for x in sorted(set(iv[in_e].tolist())):
                k = in_e[iv[in_e] == x]
                rows.append((x, *seed_mean(mu[k], mu_err[k]), *seed_mean(phi[k], phi_err[k]),
                             k.size, int(np.count_nonzero(unsteady[k])),
                             float(np.nanmean(drawn_iv[k])) if np.isfinite(drawn_iv[k]).any()
                             else x))
            label = f"reference: {campaign}" + (f", {v}" if v else "")
            if np.isfinite(e):
                label += rf", $\varepsilon_r$ = {e:g}"
            cols = np.array(rows, dtype=float).T
            series.append(ReferenceSeries(label, v, float(e), *cols[:5],
                                          cols[5].astype(int), cols[6].astype(int),
                                          cols[7] if bulk else None))
    return Reference(path, campaign, tuple(chosen), tuple(series), by_name,
                     str(ds.attrs.get("git_commit", "")), bulk)


def table(reference: Reference, steady: xr.Dataset) -> str:
    """Markdown: the campaign's lubricated runs, averaged over seeds per variant, series,
    roughness and I_v, beside the reference point of the same I_v and roughness (and
    variant, when matched by name); differences with their combined error; how many of
    the runs averaged, on either side, are unsteady."""
    mu, mu_err = F.steady_values(steady, "mu")
    phi, phi_err = F.steady_values(steady, "phi")
    iv = np.round(steady["I_v"].values.astype(float), 12)
    usable = ~F.dry_runs(steady) & np.isfinite(mu)
    unsteady = F.unsteady_runs(steady)
    # NaN roughness (none recorded) as None: NaN keys would never compare equal
    eps = [float(e) if np.isfinite(e) else None for e in _roughness(steady)]
    keys = list(zip(_text(steady, "variant"), _text(steady, "series"), eps, iv, strict=True))
    bulk_iv = (np.asarray(steady["I_v_measured"].values, dtype=float) if reference.bulk
               and "I_v_measured" in steady else None)  # at_bulk: I_v_bulk
    extra = " I_v_bulk (runs / reference) |" if bulk_iv is not None else ""
    lines = [("| runs | I_v | mu | mu reference | Δmu | phi | phi reference | Δphi | "
              "unsteady (runs / reference) |" + extra),
             "|---|---|---|---|---|---|---|---|---|" + ("---|" if extra else "")]
    for key in dict.fromkeys(k for k, u in zip(keys, usable, strict=True) if u):
        variant, series, e, x = key
        match = [(s, int(np.flatnonzero(s.iv == x)[0]))
                 for s in reference.for_variants([variant])
                 if _same_roughness(s.roughness, e) and np.any(s.iv == x)]
        if not match:
            continue
        ref, j = match[0]
        idx = np.array([i for i, k in enumerate(keys) if k == key and usable[i]])
        m, me = seed_mean(mu[idx], mu_err[idx])
        p, pe = seed_mean(phi[idx], phi_err[idx])
        name = " / ".join(escape(v) for v in (variant, series) if v) or "(runs)"
        if e is not None:
            name += f", ε_r = {e:g}"
        lines.append(
            f"| {name} ({idx.size}) | {x:g} | {pm(m, me)} | "
            f"{pm(ref.mu[j], ref.mu_err[j])} | "
            f"{_difference(m, me, ref.mu[j], ref.mu_err[j])} | {pm(p, pe)} | "
            f"{pm(ref.phi[j], ref.phi_err[j])} | "
            f"{_difference(p, pe, ref.phi[j], ref.phi_err[j], relative=False)} | "
            f"{int(np.count_nonzero(unsteady[idx]))} of {idx.size} / "
            f"{ref.unsteady[j]} of {ref.runs[j]} |"
            + (f" {_mean(bulk_iv[idx]):.4g} / {ref.x[j]:.4g} |" if bulk_iv is not None
               and ref.x is not None else (" n/a |" if extra else "")))
    if len(lines) == 2:
        return ("No lubricated run of this campaign has the I_v and roughness of a "
                "reference point.")
    return "\n".join(lines)


def _mean(values: np.ndarray) -> float:
    """Mean of the finite values (NaN when there is none)."""
    finite = values[np.isfinite(values)]
    return float(finite.mean()) if finite.size else float("nan")


def _difference(value, err, ref, ref_err, relative: bool = True) -> str:
    """value − ref, relative (%) or absolute, and in units of the combined error."""
    combined = float(np.hypot(err, ref_err))
    sigmas = (f" ({(value - ref) / combined:+.1f} σ)" if combined > 0 and np.isfinite(combined)
              else "")
    if relative:
        return f"{100 * (value / ref - 1):+.1f} %{sigmas}"
    return f"{value - ref:+.4f}{sigmas}"
