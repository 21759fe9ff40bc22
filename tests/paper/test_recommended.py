"""The study's settings (deepirl.paper.recommended): the table is well formed, every value reaches the
configs by its rule, and the records leave the later options out at their defaults."""

from __future__ import annotations

import dataclasses

import pytest

from deepirl.methods import default_configs, get_method, registered
from deepirl.paper.records import ADDED_AFTER_RESULTS, config_record
from deepirl.paper.recommended import recommended_configs, recommended_table, setting_value, study_configs
from deepirl.paper.benchmarks import Binaryworld, Objectworld
from deepirl.train import ModelConfig, OptimiserConfig, TrainConfig

RULES = ("at_most", "at_least", "exactly")


def _settings():
    """``(method, kind, config name, field, setting)`` for every tuned field of the table."""
    for method, kinds in recommended_table().items():
        if method == "about":
            continue
        for kind, configs in kinds.items():
            for name, fields in configs.items():
                if name in ("about", "refused"):
                    continue
                for field, setting in fields.items():
                    yield method, kind, name, field, setting


def test_every_setting_names_a_field_of_its_methods_config_and_says_where_it_was_measured():
    kinds = {*Objectworld.feature_kinds, *Binaryworld.feature_kinds}
    assert set(recommended_table()) - {"about"} <= set(registered())
    settings = list(_settings())
    assert len(settings) >= 15
    for method, kind, name, field, setting in settings:
        where = f"{method}/{kind}/{name}.{field}"
        assert kind in kinds, where
        config = default_configs(method)[name]
        assert field in {f.name for f in dataclasses.fields(config)}, where
        assert setting.get("measured"), f"{where} has no provenance"
        assert set(setting) <= {"value", "by_demonstrations", "from_features", "measured"}, where
        assert ("value" in setting) != ("by_demonstrations" in setting), where
        if "by_demonstrations" in setting:
            smallest = [row[0] for row in setting["by_demonstrations"]]
            assert smallest == sorted(smallest, reverse=True) and smallest[-1] == 1, where  # every N >= 1 has a row
        if "from_features" in setting:
            depth, rule, _ = setting["from_features"]
            assert depth >= 1 and rule in RULES, where


def test_a_setting_is_its_value_or_its_row_by_n_then_bounded_from_its_depth_on():
    table = {"by_demonstrations": [[64, 8], [16, 4], [1, 0]], "from_features": [10, "at_most", 1], "measured": "-"}
    assert [setting_value(table, n, None) for n in (1, 15, 16, 63, 64, 1000)] == [0, 0, 4, 4, 8, 8]
    assert [setting_value(table, 64, d) for d in (1, 9, 10, 500)] == [8, 8, 1, 1]
    assert setting_value(table, 1, 10) == 0  # at most 1: a smaller value stays
    floor = {"value": 0.03, "from_features": [5, "at_least", 0.1], "measured": "-"}
    assert [setting_value(floor, 1, d) for d in (None, 4, 5)] == [0.03, 0.03, 0.1]
    exact = {"value": 0, "from_features": [3, "exactly", [0, 300]], "measured": "-"}
    assert setting_value(exact, 1, 2) == 0 and setting_value(exact, 1, 3) == (0, 300)  # lists become tuples


def test_study_configs_are_the_method_defaults_with_the_tables_fields_and_the_seed():
    for method in registered():
        for kind in ("continuous", "discrete", "raw", "neighbourhood"):
            tuned = recommended_table().get(method, {}).get(kind, {})
            if "refused" in tuned:
                with pytest.raises(ValueError, match=method):
                    study_configs(method, kind, 8)
                continue
            for n in (1, 32, 128):
                configs, plain = study_configs(method, kind, n, seed=5), default_configs(method, seed=5)
                assert set(configs) == set(plain)
                for name, config in configs.items():
                    fields = tuned.get(name, {})
                    expected = {field: setting_value(fields[field], n, None) for field in fields}
                    assert config == dataclasses.replace(plain[name], **expected), (method, kind, n, name)
    assert study_configs("deepirl", "neighbourhood", 64) == default_configs("deepirl")
    assert recommended_configs("raw", 8) == tuple(study_configs("deepirl", "raw", 8).values())
    assert recommended_configs("raw", 8)[0].hidden == (32, 32, 32, 32)


def test_study_configs_refuse_n_or_a_depth_below_one():
    with pytest.raises(ValueError, match="num_demonstrations must be positive"):
        study_configs("deepirl", "continuous", 0)
    with pytest.raises(ValueError, match="num_features must be positive, got 0"):
        study_configs("deepirl", "continuous", 32, num_features=0)
    with pytest.raises(ValueError, match="unknown method 'nope'"):
        study_configs("nope", "continuous", 32)


def test_the_depth_changes_only_the_fields_whose_rules_say_so():
    for kind in ("continuous", "discrete"):
        for n in (8, 32, 128):
            few = study_configs("deepirl", kind, n)
            for depth in (8, 16, 496, 744):
                many = study_configs("deepirl", kind, n, num_features=depth)
                for name in few:
                    changed = {f.name for f in dataclasses.fields(few[name]) if getattr(few[name], f.name) != getattr(many[name], f.name)}
                    ruled = {field for field, s in recommended_table()["deepirl"][kind].get(name, {}).items() if "from_features" in s}
                    assert changed <= ruled, (kind, n, depth, name, changed)


def test_records_leave_the_options_added_later_out_at_their_defaults():
    for config_type, added in ADDED_AFTER_RESULTS.items():
        plain = config_record(config_type())
        assert not set(added) & set(plain)
        assert set(plain) | set(added) == {f.name for f in dataclasses.fields(config_type)}
    assert config_record(OptimiserConfig(input_penalty=0.1))["input_penalty"] == 0.1
    assert set(config_record(OptimiserConfig())) == {"name", "learning_rate", "weight_decay"}
    assert config_record(OptimiserConfig(layer_decay=(1, 1, 0.1)))["layer_decay"] == (1.0, 1.0, 0.1)
    assert "input_warp" not in config_record(ModelConfig()) and config_record(ModelConfig(input_warp=8))["input_warp"] == 8
    assert config_record(TrainConfig(horizon=5))["horizon"] == 5
    assert config_record(get_method("gpirl").default_configs()["gpirl"]) == dataclasses.asdict(get_method("gpirl").default_configs()["gpirl"])
