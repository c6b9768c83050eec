"""The force terms, declared once each: where a term's parameters are made and what it
records (its stress shares, its sampled scalars, its pair kind in the VTK files and its run
counters).

TERMS is the one list of terms: the run spec makes the optional terms from it (spec.resolve,
in this order), and the dataset catalogue (schema.py), the recorder, the figures and the VTK
writer derive their lists from it, so that a new term is declared here and nowhere else.
Each term class names its declaration (ForceTerm.records); tests/test_outputs.py checks that
a term produces what it declares.

Imports nothing: the collection and the report use it through schema.py.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Share:
    """A share of the stress: recorded as tau_<name> and sigma_yy_<name> [Pa] at every
    sample (exact zeros when its term is off, so that sums over shares stay defined), with
    its full tensor sigma_<name> [Pa] when `tensor`; `pair`: carried by pair forces (binned
    by height in the profiles); long_name: what carries it, in words (datasets); label and
    symbol: its short name and LaTeX symbol in the figures."""

    name: str
    long_name: str
    label: str
    symbol: str
    tensor: bool = True
    pair: bool = True


@dataclass(frozen=True)
class Scalar:
    """A sampled scalar of a term: name, units, long name, and the value recorded when the
    term is off (None: the term is always on)."""

    name: str
    units: str
    long_name: str
    absent: float | None = None


@dataclass(frozen=True)
class TermOutputs:
    """The declaration of one force term: `term` its name (ForceTerm.name); `params` where
    its parameters are made, "module:class" of a physics.term.TermParams ("" for the
    contacts, which every run has); its shares and scalars in recording order, `pair_kind`
    the code of its pairs in the VTK network files (None: no pairs), and its run counters
    (name -> description, for the dataset attributes)."""

    term: str
    params: str = ""
    shares: tuple[Share, ...] = ()
    scalars: tuple[Scalar, ...] = ()
    pair_kind: int | None = None
    statistics: dict[str, str] = field(default_factory=dict)


CONTACT = TermOutputs(
    term="contact",
    shares=(Share("contact", "contacts (sphere pairs, free spheres on the plates, glued "
                  "layers)", "contacts", r"\tau_c"),),
    scalars=(Scalar("coordination", "1", "contacts per free sphere"),
             Scalar("overlap_max", "1", "largest overlap of two spheres over the smaller "
                    "radius")),
    pair_kind=0,
    statistics={"neighbour_rebuilds": "Verlet list rebuilds"},
)
LUBRICATION = TermOutputs(
    term="lubrication",
    params="suspsim.physics.lubrication:LubricationParams",
    shares=(Share("lub_normal", "normal lubrication", "normal lubrication", r"\tau_{lub,n}"),
            Share("lub_shear", "shear lubrication", "shear lubrication", r"\tau_{lub,s}")),
    pair_kind=1,
    statistics={
        "lubrication_remeshes": "re-selections of the lubrication pairs (wet runs)",
        "lubrication_pairs_last": "lubrication pairs at the end (wet runs)",
        "lubrication_floor_fraction": "fraction of lubrication pair-steps at the gap floor "
                                      "h_min (wet runs)",
    },
)
PORE_FLOW = TermOutputs(
    term="pore_flow",
    params="suspsim.physics.pore_flow:PoreFlowParams",
    shares=(Share("fluid", "pore pressure (fluid drag)", "pore pressure", r"\tau_f",
                  tensor=False, pair=False),),
    scalars=(Scalar("pore_pressure", "Pa", "mean pore pressure", absent=0.0),),
    statistics={
        "pore_flow_remeshes": "re-triangulations of the pore network (runs with the pore "
                              "pressure)",
        "drag_iterations_per_estimate": "mean power iterations of the fluid drag-rate "
                                        "estimate per re-mesh (runs with the pore pressure)",
    },
)
# the recorder's own share: the streaming stress of the velocity fluctuations
INERTIA = Share("inertial", "inertia (velocity fluctuations)", "inertia", r"\tau_i",
                pair=False)

TERMS = (CONTACT, LUBRICATION, PORE_FLOW)  # in the order a Simulation evaluates them


def shares() -> tuple[Share, ...]:
    """Every share of the stress, the terms' in order, then inertia."""
    return (*(s for t in TERMS for s in t.shares), INERTIA)


def scalars() -> tuple[Scalar, ...]:
    """Every term's sampled scalars, in order."""
    return tuple(s for t in TERMS for s in t.scalars)


def pair_kinds() -> dict[str, int]:
    """VTK pair kind code of each term with pairs, by term name."""
    return {t.term: t.pair_kind for t in TERMS if t.pair_kind is not None}


def statistics() -> dict[str, str]:
    """Every term's run counters with their descriptions."""
    return {k: v for t in TERMS for k, v in t.statistics.items()}
