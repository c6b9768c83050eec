"""Force-network picture: the interaction lines of a network_XXXX.vtu file in the xy plane."""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.lines import Line2D

from ..vtk import KIND_CODES, Network


def force_network(
    ax: Axes,
    net: Network,
    max_width: float = 3.0,
    colors: tuple[str, str] = ("tab:red", "tab:blue"),
    slab: float = 1.0,
) -> Axes:
    """Draw the network projected on the xy plane (shear plane), one line per interaction.

    slab: keep only the interactions whose midpoint lies in the central `slab` fraction of
    the z period (1: all; a thin slab keeps the chains of a 3-D packing readable).

    Line widths are proportional to |force|, max_width [points] for the largest force of
    all kinds together (one scale, so contact and lubrication widths compare); colours[k]
    for kind code k (KIND_CODES: 0 contact, 1 lubrication). A line that leaves the cell
    through the periodic x boundary is drawn a second time shifted by ∓length, so that the
    part outside reappears on the other side; the axes clip both to the cell
    [0, length] × [0, height]. Returns ax.
    """
    z_mid = net.segments[:, :, 2].mean(axis=1)
    keep = np.abs(np.mod(z_mid, net.width) - 0.5 * net.width) <= 0.5 * slab * net.width
    segments = net.segments[keep, :, :2]  # [m, 2, 2] (x, y) of both end points
    magnitude = net.force_magnitude[keep]
    kind = net.kind[keep]
    largest = magnitude.max() if len(magnitude) else 0.0
    widths = max_width * magnitude / largest if largest > 0 else np.zeros_like(magnitude)
    handles = []
    for name, code in KIND_CODES.items():
        selected = kind == code
        if not selected.any():
            continue
        segs, lw = _with_periodic_images(segments[selected], widths[selected], net.length)
        ax.add_collection(LineCollection(segs, linewidths=lw, colors=colors[code], label=name))
        # a proxy line, since the legend would copy the width of an arbitrary first segment
        handles.append(Line2D([], [], color=colors[code], linewidth=max_width, label=name))
    ax.set_xlim(0.0, net.length)
    ax.set_ylim(0.0, net.height)
    ax.set_aspect("equal")
    ax.set_xlabel("$x$ [m]")
    ax.set_ylabel("$y$ [m]")
    if handles:
        ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.18), ncols=2)
    return ax


def _with_periodic_images(
    segments: np.ndarray, widths: np.ndarray, length: float
) -> tuple[np.ndarray, np.ndarray]:
    """Segments [m, 2, 2] and widths [m] plus the x-shifted copies of the segments that
    stick out of [0, length) (a branch is shorter than length / 2, so one copy suffices)."""
    x = segments[:, :, 0]
    right = x.max(axis=1) > length
    left = x.min(axis=1) < 0.0
    shifted_left = segments[right] - [length, 0.0]
    shifted_right = segments[left] + [length, 0.0]
    return (
        np.concatenate([segments, shifted_left, shifted_right]),
        np.concatenate([widths, widths[right], widths[left]]),
    )
