"""Resuming across code versions: a key the saved run config lacks is the same when it holds the code default
(lit/config_defaults.config_differences)."""

from __future__ import annotations

import pytest

from safemap_geo.lit.config_defaults import callable_defaults, config_differences, locate

SAFEMAP = "safemap_geo.models.safemap.SafeMap"


@pytest.fixture
def current():
    defaults = callable_defaults(locate(SAFEMAP))
    return {
        "_target_": SAFEMAP,
        "num_vec": 50,
        "depth_bins": defaults["depth_bins"],
        "gpvr": {"enabled": True, "lift": defaults["gpvr"]["lift"], "sampler": "image"},
        "rig": {"_target_": "safemap_geo.lit.factories.camera_rig", "preset": "nuscenes", "cameras": None},
    }


def test_the_same_config_has_no_differences(current):
    assert config_differences(current, current) == []


def test_an_option_added_later_at_its_default_is_the_same(current):
    saved = {k: v for k, v in current.items() if k != "depth_bins"}
    saved["gpvr"] = {k: v for k, v in current["gpvr"].items() if k != "lift"}  # nested block: SafeMap's gpvr
    saved["rig"] = {k: v for k, v in current["rig"].items() if k != "cameras"}  # nested node: its own target
    assert config_differences(saved, current) == []


def test_an_option_added_later_at_another_value_differs(current):
    saved = {k: v for k, v in current.items() if k != "depth_bins"}
    saved["gpvr"] = {k: v for k, v in current["gpvr"].items() if k != "lift"}
    changed = {**current, "depth_bins": 60, "gpvr": {**current["gpvr"], "lift": "gate"}}
    assert config_differences(saved, changed) == ["depth_bins", "gpvr.lift"]


def test_changed_removed_and_unknown_keys_differ(current):
    assert config_differences(current, {**current, "num_vec": 12}) == ["num_vec"]
    assert config_differences({**current, "old_option": 1}, current) == ["old_option"]
    assert config_differences(current, {**current, "not_an_argument": 3}) == ["not_an_argument"]
    # without a target there are no defaults to fill: a key the saved config lacks differs
    assert config_differences({"a": 1}, {"a": 1, "b": 2}) == ["b"]
    assert config_differences({"_target_": "no.such.Thing"}, {"_target_": "no.such.Thing", "b": 2}) == ["b"]
