"""The configuration reference: generated from the models, complete, and committed up to date."""

import difflib
import inspect
import json
import tomllib
from pathlib import Path
from typing import Literal

import pytest
from pydantic import BaseModel, Field
from typer.testing import CliRunner

from suspsim import campaign_file as cf
from suspsim import config as cfg
from suspsim import config_reference as ref
from suspsim.cli import app

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "configuration.md"
cli = CliRunner()

MODELS = [m for module in (cfg, cf) for _, m in inspect.getmembers(module, inspect.isclass)
          if issubclass(m, BaseModel) and m.__module__ == module.__name__
          and m is not cfg.StrictModel]


def _fields():
    for model in MODELS:
        for name, info in model.model_fields.items():
            yield f"{model.__name__}.{name}", info


def test_the_models_are_found():
    names = {m.__name__ for m in MODELS}
    assert {"Campaign", "RunConfig", "Series", "Variant", "Sweep", "Overrides",
            "Material", "Output"} <= names


@pytest.mark.parametrize("where,info", list(_fields()), ids=[w for w, _ in _fields()])
def test_every_field_has_a_description_in_the_convention(where, info):
    text, unit = ref.split_unit(info.description or "")
    assert text.strip(), (f"{where} has no description: add Field(..., description='... "
                          f"[unit]') in suspsim/config.py, then run `{ref.REGENERATE}`")
    assert unit in ref.UNITS + ("",), f"{where}: unknown unit [{unit}]"
    assert not text.rstrip().endswith("]"), f"{where}: a unit must be ' [unit]' at the end"
    assert "None" not in text, f"{where}: say 'unset' (TOML cannot write None)"
    if not info.is_required() and info.get_default() is None:
        assert "unset" in text, f"{where}: say what the field does when it is unset"
    inner, _ = ref._without_none(info.annotation)
    if getattr(inner, "__origin__", None) is Literal:
        for choice in inner.__args__:
            assert f"'{choice}'" in text, f"{where}: say what '{choice}' means"


def test_field_docs_read_type_default_unit_and_range_from_the_metadata():
    class Demo(BaseModel):
        a: float = Field(2.0, gt=1, le=3, description="a stress [Pa]")
        b: int | None = Field(None, ge=0, description="a count; unset: none")
        c: Literal["x", "y", "z"] = Field("y", description="a choice")
        d: list[float] = Field(min_length=2, description="values of it")
        e: str = Field("", pattern=r"^[a-z]+$", description="a name")
        f: float = Field(0.5, lt=1, description="a fraction")
        g: bool = Field(True, description="a switch")

    docs = {d.name: d for d in ref.field_docs(Demo, "demo.")}
    assert (docs["a"].path, docs["a"].type, docs["a"].default) == ("demo.a", "float", "2")
    assert (docs["a"].unit, docs["a"].range, docs["a"].text) == ("Pa", "1 < x ≤ 3", "a stress")
    assert (docs["b"].type, docs["b"].default, docs["b"].range) == (
        "integer, optional", "unset", "x ≥ 0")
    assert docs["b"].unset and not docs["a"].unset
    assert (docs["c"].type, docs["c"].default, docs["c"].range) == (
        "string", '"y"', '"x", "y" or "z"')
    assert (docs["d"].type, docs["d"].default, docs["d"].range) == (
        "array of floats", "required", "at least 2 values")
    assert docs["e"].range == "matches ^[a-z]+$" and docs["e"].default == '""'
    assert docs["f"].range == "x < 1" and docs["f"].unit == ""
    assert (docs["g"].type, docs["g"].default) == ("boolean", "true")


def test_the_reference_lists_every_field_with_its_metadata():
    docs = {f.path: f for s in ref.sections() for f in s.fields}
    expected = {*cf.Campaign.model_fields, "seed"}
    expected |= {f"series[].{n}" for n in cf.Series.model_fields
                 if n not in cf.Overrides.model_fields}
    expected |= {f"variants[].{n}" for n in cf.Variant.model_fields
                 if n not in cf.Overrides.model_fields}
    expected |= {f"sweep.{n}" for n in cf.Sweep.model_fields}
    expected |= set(cf.Overrides.model_fields)
    for section in cfg.SECTIONS:
        model = cfg.RunConfig.model_fields[section].annotation
        expected |= {f"{section}.{n}" for n in model.model_fields}
    assert set(docs) == expected
    rough = docs["material.roughness"]
    assert (rough.default, rough.range, rough.unit) == ("0.035", "0 ≤ x ≤ 0.5", "")
    angle = docs["material.friction_angle"]
    assert (angle.default, angle.range, angle.unit) == ("30", "0 ≤ x < 90", "deg")
    assert docs["material.density"].unit == "kg/m³"
    assert docs["hydrodynamics.viscosity"].unit == "Pa s"
    assert docs["loading.shear_rate"].unit == "1/s"
    assert docs["material.roughness_mode"].range == '"threshold" or "offset"'
    assert docs["material.stiffness"].default == "unset"
    assert docs["geometry.n_particles"].range == "20 ≤ x ≤ 200000"
    assert docs["series[].viscous_number"].default == "required"


def test_cli_config_prints_every_field():
    result = cli.invoke(app, ["config"])
    assert result.exit_code == 0, result.output
    blocks = result.output.split("\n\n")[1:]  # after the preamble, one block per table
    assert len(blocks) == len(ref.sections())
    for sec, block in zip(ref.sections(), blocks):
        assert block.startswith(sec.header), sec.header
        lines = block.splitlines()
        for f in sec.fields:
            row = [line for line in lines if line.split()[:2] == [f.name, f.type.split()[0]]
                   and f" {f.default} " in f"{line} "]
            assert row, f"no line for {f.path}"
            assert (f.unit or "–") in row[0] and f.range in row[0], row[0]


def test_defaults_file_loads_back_to_the_defaults(tmp_path):
    result = cli.invoke(app, ["config", "--defaults"])
    assert result.exit_code == 0, result.output
    path = tmp_path / "defaults.toml"
    path.write_text(result.output)
    assert cf.load_campaign(path) == cf.Campaign(name="defaults")
    # every default is written out, not left to the models: each field that has a value is
    # in the file, each unset one is a commented line
    data = tomllib.loads(result.output)
    defaults = cf.Campaign(name="defaults").model_dump()
    top = {k for k, v in defaults.items() if k != "base" and v not in (None, [])}
    assert top <= set(data) and data["base"]["seed"] == defaults["base"]["seed"]
    for k in (k for k, v in defaults.items() if v == []):  # an empty list is refused
        assert k not in data and f"# {k}: none" in result.output
    for section in cfg.SECTIONS:
        given = {k for k, v in defaults["base"][section].items() if v is not None}
        assert set(data["base"][section]) == given, section
        assert data["base"][section] == {k: defaults["base"][section][k] for k in given}
        for k, v in defaults["base"][section].items():
            if v is None:
                assert f"# {k}: unset" in result.output
    assert "# sweep: unset" in result.output


def test_schema_is_the_campaign_schema():
    result = cli.invoke(app, ["config", "--schema"])
    assert result.exit_code == 0, result.output
    schema = json.loads(result.output)
    assert schema == cf.Campaign.model_json_schema()
    assert schema["$defs"]["Material"]["properties"]["roughness"]["maximum"] == 0.5


def test_defaults_and_schema_together_are_refused():
    result = cli.invoke(app, ["config", "--defaults", "--schema"])
    assert result.exit_code == 2


def test_the_documented_expansion_order(write_toml):
    """A variant's override wins over its series'; seeds replace the variant's seed."""
    path = write_toml('''name = "order"
seeds = [3]
[[series]]
viscous_number = [0.1, 0.2]
loading = { strain = 7.0 }
[[variants]]
name = "long"
seed = 9
loading = { strain = 8.0 }
[[variants]]
name = "dry"
cross_series = false
''')
    planned = cf.load_campaign(path).expand()
    assert [p.labels.get("variant") for p in planned] == ["long", "long", "dry"]
    assert [p.config.loading.strain for p in planned] == [8.0, 8.0, 5.0]
    assert [p.config.loading.viscous_number for p in planned] == [0.1, 0.2, None]
    assert {p.config.seed for p in planned} == {3}


@pytest.mark.parametrize("example", ref.EXAMPLES, ids=[e.title for e in ref.EXAMPLES])
def test_examples_are_valid_campaign_files(example, write_toml):
    campaign = cf.load_campaign(write_toml(example.toml))
    counts = {"terms": 2 * 2 * 2 + 2, "scaling": 3 * 2, "rough_dry": 3 * 2}
    assert len(campaign.expand()) == counts[campaign.name]


def test_docs_configuration_md_is_up_to_date():
    fresh = ref.markdown_reference()
    committed = DOC.read_text() if DOC.exists() else ""
    if committed != fresh:
        diff = "".join(list(difflib.unified_diff(
            committed.splitlines(True), fresh.splitlines(True), "docs/configuration.md",
            "generated"))[:40])
        pytest.fail("docs/configuration.md does not match the configuration models (a field "
                    f"was added, or a default or description changed): regenerate it with "
                    f"`{ref.REGENERATE}` and commit it.\n{diff}")


# the developers' own files, which users do not have (spelled so that this file does not
# mention them itself)
PRIVATE = tuple(n + ".md" for n in ("MODEL", "INTERFACE", "VALIDATION", "ARCHITECTURE")) + (
    "sha" + "red/",)


def test_no_private_file_is_mentioned():
    texts = [ref.markdown_reference(), ref.text_reference(), ref.defaults_toml(),
             ref.schema_json(), Path(ref.__file__).read_text()]
    for text in texts:
        for word in PRIVATE:
            assert word not in text
