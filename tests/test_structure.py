"""Each concept has one home: the configuration fields carry the CLI's help and choices, the
estimation methods are registered by name behind one interface, one JSON encoder, one table."""

from __future__ import annotations

import dataclasses
import typing

import numpy as np
import pytest

from effprof import config, methods
from effprof.cli import build_parser
from effprof.config import EstimateConfig


def _estimate_actions() -> dict[str, object]:
    parser = build_parser()
    sub = next(a for a in parser._actions if hasattr(a, "choices") and a.choices)
    return {a.dest: a for a in sub.choices["estimate"]._actions}


def test_every_field_has_help_and_the_cli_uses_it():
    actions = _estimate_actions()
    for field in dataclasses.fields(EstimateConfig):
        text = field.metadata.get("help")
        assert text, f"EstimateConfig.{field.name} has no help"
        assert actions[f"cfg__{field.name}"].help.startswith(text)


def test_choices_come_from_the_literal_types():
    hints = typing.get_type_hints(EstimateConfig)
    actions = _estimate_actions()
    literal_fields = {
        f.name: typing.get_args(hints[f.name])
        for f in dataclasses.fields(EstimateConfig)
        if typing.get_origin(hints[f.name]) is typing.Literal
    }
    assert set(literal_fields) == {"method", "inverse_filter", "deflation", "noise_shrinkage"}
    for name, values in literal_fields.items():
        assert tuple(actions[f"cfg__{name}"].choices) == values
    assert config.METHODS == literal_fields["method"]
    assert config.DEFLATIONS == literal_fields["deflation"]


def test_old_import_paths_keep_working():
    import effprof
    from effprof import pipeline, profile

    assert effprof.EstimateConfig is pipeline.EstimateConfig is EstimateConfig
    assert profile.METHODS == config.METHODS
    assert profile.profiles_from_sources is methods.sources.profiles_from_sources


def test_methods_are_registered_by_name():
    assert set(methods.registered()) == set(config.METHODS)
    for name in config.METHODS:
        method = methods.get_method(name)
        assert method.name == name
        assert method.needs_separation == (name in ("sources", "subspace"))
    with pytest.raises(ValueError, match="method must be one of"):
        methods.get_method("magic")


def test_a_method_runs_on_its_own():
    """A stage used without the pipeline: integrate on two displacement rows."""
    rng = np.random.default_rng(1)
    x = rng.normal(size=(2, 64))
    data = methods.MethodInput(x, ["left", "right"], x, 100.0, np.ones(64), EstimateConfig())
    result = methods.get_method("integrate").estimate_profiles(data)
    np.testing.assert_array_equal(result.left, x[0] - x[0].mean())
    assert result.projection is None
    with pytest.raises(ValueError, match="needs an ICA separation"):
        methods.get_method("sources").estimate_profiles(data)


def test_one_json_encoding():
    from effprof import report, serialize

    assert report.to_jsonable is serialize.to_jsonable
    text = serialize.dumps({"a": np.float64(np.nan), "b": (1, np.int32(2)), "c": 1 + 2j})
    assert text == (
        '{\n  "a": null,\n  "b": [\n    1,\n    2\n  ],\n  "c": {\n    "re": 1.0,\n'
        '    "im": 2.0\n  }\n}\n'
    )


def test_one_table_formatter():
    from effprof import batch, tables

    assert batch.format_table is tables.format_table
    text = tables.format_table(["a", "bb"], [["x", 1.5], ["yy", 10]], align="lr")
    assert text.splitlines() == ["a    bb", "--  ---", "x   1.5", "yy   10"]
