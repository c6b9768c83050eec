"""The configuration reference, generated from the pydantic models of suspsim.config and
suspsim.campaign_file.

Everything here is read from the models, so that the reference cannot drift from the code:
the type and default of each field from its annotation, the allowed range from its Field
constraints (gt/ge/lt/le, Literal choices, list lengths, patterns), the meaning and the unit
from its description. A description is text, then " [unit]" when the quantity has one
(SI, or deg); dimensionless quantities end without a bracket.

Outputs (shared by `suspsim config` and this module's command line):

- text_reference(): every field, for a terminal;
- defaults_toml(): a complete campaign file with every default written out;
- schema_json(): the JSON schema of a campaign file, for editors;
- markdown_reference(): docs/configuration.md, regenerated with
  `python -m suspsim.config_reference > docs/configuration.md`.
"""

from __future__ import annotations

import inspect
import json
import re
import textwrap
import tomllib
import types
from dataclasses import dataclass
from typing import Any, Literal, Union, get_args, get_origin

import annotated_types as at
from pydantic import BaseModel
from pydantic.fields import FieldInfo

from . import campaign_file as cf
from . import config as cfg

REGENERATE = "python -m suspsim.config_reference > docs/configuration.md"

# the units a description may end with; anything else in a trailing bracket is a typo
UNITS = ("kg/m³", "m", "Pa", "Pa s", "1/s", "kg", "deg")
_UNIT = re.compile(r" \[([^\[\]]+)\]$")


@dataclass(frozen=True)
class FieldDoc:
    """One configuration field as the reference shows it (all strings, '' when empty)."""

    name: str  # key in its TOML table
    path: str  # dotted path: in the run configuration (material.density) or the campaign
    type: str
    default: str
    unit: str
    range: str
    text: str  # the description without its unit
    unset: bool  # default None: the field is absent from a file that keeps the default


@dataclass(frozen=True)
class Section:
    """One TOML table of a campaign file and its fields."""

    header: str  # e.g. "[base.material]"
    title: str
    intro: str
    fields: tuple[FieldDoc, ...]


def split_unit(description: str) -> tuple[str, str]:
    """(text, unit) of a description "text [unit]"; unit '' when there is no bracket."""
    m = _UNIT.search(description)
    if m is None:
        return description, ""
    return description[: m.start()], m.group(1)


def _number(value: float) -> str:
    return repr(value).removesuffix(".0")


def _toml_value(value: Any) -> str:
    """A TOML literal (floats keep their decimal point, strings JSON-escaped)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + " }" \
            if value else "{}"
    raise TypeError(f"no TOML literal for {value!r}")


def _without_none(annotation: Any) -> tuple[Any, bool]:
    if get_origin(annotation) in (Union, types.UnionType):
        args = [a for a in get_args(annotation) if a is not type(None)]
        if len(args) == 1 and len(args) < len(get_args(annotation)):
            return args[0], True
    return annotation, False


def _type_name(annotation: Any) -> str:
    inner, optional = _without_none(annotation)
    origin = get_origin(inner)
    if origin is Literal:
        name = "string"
    elif inner is bool:
        name = "boolean"
    elif inner is int:
        name = "integer"
    elif inner is float:
        name = "float"
    elif inner is str:
        name = "string"
    elif origin is list:
        (item,) = get_args(inner) or (Any,)
        items = {bool: "booleans", int: "integers", float: "floats", str: "strings"}
        if isinstance(item, type) and issubclass(item, BaseModel):
            name = "array of tables"
        else:
            name = f"array of {items[item]}" if item in items else "array"
    elif origin is dict or (isinstance(inner, type) and issubclass(inner, BaseModel)):
        name = "table"
    else:  # pragma: no cover - a new kind of field: show it rather than fail
        name = str(inner)
    return f"{name}, optional" if optional else name


def _default(info: FieldInfo) -> str:
    if info.is_required():
        return "required"
    value = info.get_default(call_default_factory=True)
    if value is None:
        return "unset"
    if isinstance(value, BaseModel):
        return "defaults"
    if isinstance(value, bool | str | list | dict):
        return _toml_value(value)
    return _number(value)


def _range(info: FieldInfo) -> str:
    inner, _ = _without_none(info.annotation)
    if get_origin(inner) is Literal:
        choices = [json.dumps(c) for c in get_args(inner)]
        return ", ".join(choices[:-1]) + " or " + choices[-1] if len(choices) > 1 \
            else choices[0]
    lower = upper = ""
    parts = []
    for m in info.metadata:
        if isinstance(m, at.Gt):
            lower = f"{_number(m.gt)} <"
        elif isinstance(m, at.Ge):
            lower = f"{_number(m.ge)} ≤"
        elif isinstance(m, at.Lt):
            upper = f"< {_number(m.lt)}"
        elif isinstance(m, at.Le):
            upper = f"≤ {_number(m.le)}"
        elif isinstance(m, at.MinLen):
            what = "character" if inner is str else "value"
            parts.append(f"at least {m.min_length} {what}{'s' * (m.min_length != 1)}")
        elif getattr(m, "pattern", None):
            parts.append(f"matches {m.pattern}")
    if lower and upper:
        parts.insert(0, f"{lower} x {upper}")
    elif lower:
        value, op = lower.split(" ")
        parts.insert(0, f"x {'>' if op == '<' else '≥'} {value}")
    elif upper:
        parts.insert(0, f"x {upper}")
    return ", ".join(parts)


def field_docs(model: type[BaseModel], prefix: str = "",
               exclude: tuple[str, ...] = ()) -> tuple[FieldDoc, ...]:
    """The fields of one model, in declaration order; prefix makes their dotted paths."""
    docs = []
    for name, info in model.model_fields.items():
        if name in exclude:
            continue
        text, unit = split_unit(info.description or "")
        docs.append(FieldDoc(
            name=name, path=prefix + name, type=_type_name(info.annotation),
            default=_default(info), unit=unit, range=_range(info), text=text,
            unset=not info.is_required() and info.get_default() is None))
    return tuple(docs)


def _doc(model: type) -> str:
    return " ".join(inspect.cleandoc(model.__doc__ or "").split())


def _own(model: type[BaseModel]) -> tuple[str, ...]:
    """Fields inherited from the overrides base (shown once, in their own table)."""
    return tuple(n for n in cf.Overrides.model_fields if n in model.model_fields)


def sections() -> list[Section]:
    """Every table of a campaign file, campaign-level keys first, then the run sections."""
    out = [
        Section("(top level)", "Campaign keys (top level of the file)", _doc(cf.Campaign),
                field_docs(cf.Campaign)),
        Section("[[series]]", "[[series]]", _doc(cf.Series),
                field_docs(cf.Series, "series[].", exclude=_own(cf.Series))),
        Section("[[variants]]", "[[variants]]", _doc(cf.Variant),
                field_docs(cf.Variant, "variants[].", exclude=_own(cf.Variant))),
        Section("[[series]] and [[variants]]", "Overrides in [[series]] and [[variants]]",
                "A series or a variant may override any field of the run configuration, "
                "section by section, as inline tables; the fields they do not name keep the "
                "base's values.", field_docs(cf.Overrides)),
        Section("[sweep]", "[sweep]", _doc(cf.Sweep), field_docs(cf.Sweep, "sweep.")),
        Section("[base]", "[base]: the run configuration", _doc(cfg.RunConfig),
                field_docs(cfg.RunConfig, exclude=cfg.SECTIONS)),
    ]
    for name in cfg.SECTIONS:
        model = cfg.RunConfig.model_fields[name].annotation
        out.append(Section(f"[base.{name}]", f"[base.{name}]", _doc(model),
                           field_docs(model, f"{name}.")))
    return out


# --- text, for the terminal --------------------------------------------------------------

def text_reference(width: int = 100) -> str:
    """Every field: name, type, default, unit and range, then its meaning, table by table."""
    lines = textwrap.wrap("Every field of a campaign file (TOML), table by table. Units are "
                          "SI, '–' is dimensionless; `suspsim config --defaults` prints a "
                          "complete file with every default.", width)
    for sec in sections():
        lines += ["", *textwrap.wrap(f"{sec.header}  {sec.intro}", width)]
        rows = [("field", "type", "default", "unit", "range")]
        rows += [(f.name, f.type, f.default, f.unit or "–", f.range) for f in sec.fields]
        widths = [max(len(r[k]) for r in rows) for k in range(4)]
        for k, r in enumerate(rows):
            lines.append("  " + "  ".join(c.ljust(w) for c, w in zip(r, widths))
                         + "  " + r[4])
            if k:
                lines += textwrap.wrap(sec.fields[k - 1].text, width, initial_indent=" " * 6,
                                       subsequent_indent=" " * 6, break_on_hyphens=False)
    return "\n".join(line.rstrip() for line in lines) + "\n"


# --- a complete campaign file ----------------------------------------------------------------

def _comment(text: str, width: int = 92) -> list[str]:
    return textwrap.wrap(text, width, initial_indent="# ", subsequent_indent="# ",
                         break_on_hyphens=False)


def _field_comment(f: FieldDoc) -> list[str]:
    """The description (unit included), then the allowed range on a line of its own."""
    lines = _comment(f.text + (f" [{f.unit}]" if f.unit else ""))
    return lines + ([f"# allowed: {f.range}"] if f.range else [])


def defaults_toml(name: str = "defaults") -> str:
    """A valid campaign file with every default written out; the fields whose default is
    unset (None, which TOML cannot write) or an empty list (which a campaign file may not
    give) are commented out."""
    campaign = cf.Campaign(name=name)
    data = campaign.model_dump(mode="python")
    lines = _comment("A complete suspsim campaign file with every default written out "
                     "(`suspsim config --defaults`). Fields that are unset by default are "
                     "commented out. Units and ranges: `suspsim config`, "
                     "docs/configuration.md.") + [""]
    for f in field_docs(cf.Campaign):
        if f.name == "base":
            continue
        lines += _field_comment(f)
        if f.unset:
            lines.append(f"# {f.name}: unset")
        elif data[f.name] == []:  # an empty list is refused: "none" is the field left out
            lines.append(f"# {f.name}: none")
        else:
            lines.append(f"{f.name} = {_toml_value(data[f.name])}")
    lines += ["", "[base]"]
    for f in field_docs(cfg.RunConfig, exclude=cfg.SECTIONS):
        lines += _field_comment(f) + [f"{f.name} = {_toml_value(data['base'][f.name])}"]
    for section in cfg.SECTIONS:
        model = cfg.RunConfig.model_fields[section].annotation
        lines += ["", f"[base.{section}]"]
        for f in field_docs(model):
            lines += _field_comment(f)
            value = data["base"][section][f.name]
            lines.append(f"# {f.name}: unset" if value is None
                         else f"{f.name} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"


def schema_json() -> str:
    """The JSON schema of a campaign file (for editors that validate TOML against one)."""
    return json.dumps(cf.Campaign.model_json_schema(), indent=2, ensure_ascii=False) + "\n"


# --- docs/configuration.md ---------------------------------------------------------------

@dataclass(frozen=True)
class Example:
    title: str
    text: str
    toml: str


EXAMPLES = (
    Example(
        "A viscous-number series with a dry reference",
        "One series of viscous numbers realised through the viscosity, crossed with two "
        "variants: all lubrication terms, and normal lubrication alone. The dry variant is "
        "not crossed with the series: it is a single run at a low inertial number, without "
        "fluid. Everything is repeated for two packings (seeds).",
        '''name = "terms"
seeds = [1, 2]

[base.loading]
strain = 6.0

[base.output]
steady_min_strain = 2.0

[[series]]
control = "viscosity"
viscous_number = [0.05, 0.2]

[[variants]]
name = "all"

[[variants]]
name = "normal"
hydrodynamics = { shear = false, rolling = false, twist = false }

[[variants]]
name = "dry"
cross_series = false
loading = { inertial_number = 0.005 }
'''),
    Example(
        "The same viscous numbers reached by three control quantities",
        "Viscous scaling: I_v realised through η, through γ̇ at fixed η, and through P at "
        "fixed η and γ̇. The contact stiffness is given relative to the pressure, so that "
        "the grains are equally rigid in every run.",
        '''name = "scaling"

[base.material]
stiffness_per_pressure = 666.667

[[series]]
control = "viscosity"
viscous_number = [0.1, 0.3]

[[series]]
name = "rate"
control = "shear_rate"
viscous_number = [0.1, 0.3]
hydrodynamics = { viscosity = 98.0 }

[[series]]
control = "pressure"
viscous_number = [0.1, 0.3]
hydrodynamics = { viscosity = 98.0 }
loading = { shear_rate = 1.53 }
'''),
    Example(
        "Roughness values and a sweep",
        "Dry runs at three roughness values, each at two inertial numbers (a sweep of one "
        "field by its dotted path).",
        '''name = "rough_dry"
roughness = [0.01, 0.035, 0.1]

[sweep]
field = "loading.inertial_number"
values = [0.005, 0.02]
'''),
)


def _md(text: str) -> str:
    """Text safe in a Markdown table cell."""
    return re.sub(r"<(?=[A-Za-z/])", "&lt;", text.replace("|", "\\|"))  # no HTML tags


def _md_range(text: str) -> str:
    return re.sub(r"matches (\S+)", r"matches `\1`", _md(text)) if "matches" in text \
        else _md(text)


def _code(text: str) -> str:
    return f"`{text}`" if text else ""


def _table(sec: Section) -> list[str]:
    lines = ["| field | type | default | unit | range | meaning |",
             "|---|---|---|---|---|---|"]
    for f in sec.fields:
        default = f.default if f.default in ("required", "unset", "defaults") \
            else _code(f.default)
        lines.append(f"| `{f.path}` | {f.type} | {default} | {f.unit or '–'} | "
                     f"{_md_range(f.range) or '–'} | {_md(f.text)} |")
    return lines


def _expansion(example: Example) -> list[str]:
    campaign = cf.Campaign.model_validate(tomllib.loads(example.toml))
    planned = campaign.expand()
    cols: list[str] = []
    for p in planned:
        cols += [k for k in p.labels if k not in cols]
    lines = ["| task | " + " | ".join(cols) + " | P [Pa] | γ̇ [1/s] | η [Pa s] |",
             "|---" * (len(cols) + 4) + "|"]
    for k, p in enumerate(planned):
        r = p.config.rates()
        cells = [str(p.labels.get(c, "")) for c in cols]
        lines.append(f"| {k} | " + " | ".join(cells)
                     + f" | {r.pressure:.4g} | {r.shear_rate:.4g} | {r.viscosity:.4g} |")
    return [f"It expands to {len(planned)} runs:", "", *lines]


_INTRO = f"""\
# Configuration reference

<!-- Generated from the models of suspsim/config.py and suspsim/campaign_file.py by `{REGENERATE}`:
     do not edit by hand; change the Field descriptions and regenerate. -->

A campaign file is a TOML file that describes a set of runs: one base run configuration and
the lists that vary it. `suspsim validate FILE` checks a file and prints its runs without
running them. The physics behind each field is in [model.md](model.md); this page lists every
field with its type, default, unit and allowed range. The same reference is printed by
`suspsim config`; `suspsim config --defaults` prints a complete campaign file with every
default written out, and `suspsim config --schema` the JSON schema of campaign files, for
editors that complete and check TOML against a schema.

Units are SI (angles in degrees); a dash in the unit column means a dimensionless quantity,
such as a ratio or a length in units of a radius. An *optional* field is unset unless the
file gives it: the description says what unset means. Unknown keys are errors, so a typo is
reported with its path instead of being ignored.

## How a campaign expands into runs

The runs of a campaign are the product

```text
variants × series values × roughness values × seeds × sweep values
```

in this order, the variants outermost and the sweep innermost: this is the task order that
`suspsim run --task N` and job arrays use. An empty list (or a missing `[sweep]`) is one
factor that changes nothing, so a file with none of them is the single base run. Each run
starts from a copy of `[base]` and applies, in order:

1. the series value: the series' own overrides, then `loading.viscous_number` = the value
   and `loading.iv_control` = the series' `control`;
2. the variant's overrides, after the series, so that a variant wins over a series on the
   same field;
3. the roughness value as `material.roughness`;
4. the seed as `seed`;
5. the sweep value at the sweep's dotted path (for example `loading.inertial_number`).

A variant with `cross_series = false` is not crossed with the series values: it makes one run
(per roughness value, seed and sweep value) from the base and its own overrides, without a
viscous number, for example the dry reference. Overrides replace single fields of a section;
the other fields of that section keep the base's values. Every run is then checked as a
complete run configuration: an error names the run, what varies in it, and the field.
Two runs with the same configuration are refused.

Each run is identified by a hash of its complete configuration, defaults included (the run
id, the name of its result files), so a changed default gives the runs that rely on it new
ids. Runs that agree in what determines the prepared packing (the seed, geometry,
compaction, the normal stress, the material except `friction_angle` and `restitution`, and
`numerics.skin` and `numerics.dt_factor`) share one packing: a viscous-number series at one
normal stress prepares it once.

## Rules between fields

Besides each field's range:

- `material.stiffness` and `material.stiffness_per_pressure` are alternatives: give at most
  one of them. `material.radius_halfwidth` must be smaller than `material.radius_mean`.
- With `loading.viscous_number` set, `loading.iv_control` decides which quantity is derived,
  and that quantity must not be given as well: `"viscosity"` derives η (leave
  `hydrodynamics.viscosity` unset); `"shear_rate"` derives γ̇ and needs
  `hydrodynamics.viscosity` > 0 (leave `loading.shear_rate` and `loading.inertial_number`
  unset); `"pressure"` derives P and needs `hydrodynamics.viscosity` > 0 and
  `loading.shear_rate` (leave `loading.pressure` unset).
- `loading.strain` must leave at least {cf.MIN_STEADY_SAMPLES} samples,
  `output.record_interval` apart, from `output.steady_min_strain` on, so that a steady
  state can be averaged.
- `suspsim validate` warns when, in `threshold` roughness mode, κ ε_r / P is below
  {cfg.MIN_STIFFNESS_MARGIN:g}: the contacts then deflect through the roughness onto the
  lubrication gap floor.

`suspsim config --defaults` prints a complete campaign file with every default written out
and each field's description as a comment: a starting point for a new campaign.
"""


def markdown_reference() -> str:
    """docs/configuration.md: the expansion rules, one table per section, examples."""
    lines = [_INTRO]
    for sec in sections():
        lines += [f"## {sec.title}", ""]
        intro = sec.intro.replace("docs/model.md", "[model.md](model.md)")
        lines += [intro, "", *_table(sec), ""]
    lines += ["## Examples", ""]
    for ex in EXAMPLES:
        lines += [f"### {ex.title}", "", ex.text, "", "```toml", ex.toml.rstrip(), "```", "",
                  *_expansion(ex), ""]
    return "\n".join(lines)


if __name__ == "__main__":  # python -m suspsim.config_reference > docs/configuration.md
    import sys

    sys.stdout.write(markdown_reference())
