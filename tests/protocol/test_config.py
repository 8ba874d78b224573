"""protocol.config: every key's default is valid, text and typed values parse, bad ones are refused
with one sentence naming the key."""

from __future__ import annotations

import math

import pytest

from protocol import config as cfg


def test_every_default_parses_to_itself():
    for key in cfg.KEYS:
        v = cfg.parse_value(key.name, key.default)
        assert v == key.default or (isinstance(v, float) and math.isnan(v) and math.isnan(key.default)), key.name


@pytest.mark.parametrize(
    "name,text,expected",
    [
        ("edl", "on", True),
        ("edl", "off", False),
        ("hidden_mesh", "0", False),
        ("fill", True, True),
        ("msaa", "4", 4),
        ("msaa", 8, 8),
        ("budget", "2500000", 2_500_000),
        ("budget", 2e6, 2_000_000),
        ("target_fps", "72", 72.0),
        ("color_scheme", "classification", "classification"),
        ("elevation.min", "nan", None),
        ("elevation.max", "123.5", 123.5),
        ("post_order", "edl, fill,blur,ssao", "edl,fill,blur,ssao"),
        ("post_order", "blur,edl", "blur,edl,fill,ssao"),
    ],
)
def test_values_parse_from_text_and_types(name, text, expected):
    v = cfg.parse_value(name, text)
    if expected is None:
        assert math.isnan(v)
    else:
        assert v == expected and type(v) is type(expected)


@pytest.mark.parametrize(
    "name,value,needle",
    [
        ("edl", "maybe", "on or off"),
        ("edl", 2, "on or off"),
        ("msaa", 3, "one of 0, 2, 4, 8"),
        ("budget", 10, "in [1000"),
        ("budget", 1.5e3 + 0.5, "an integer"),
        ("budget", True, "an integer"),
        ("target_fps", "inf", "a number"),
        ("target_fps", "nan", "a number"),
        ("color_scheme", "plasma", "one of rgb"),
        ("post_order", "edl,glow", "permutation"),
        ("post_order", "edl,fill,blur,ssao,edl", "permutation"),
        ("no_such_key", 1, "unknown config key"),
    ],
)
def test_bad_values_are_refused_with_one_sentence(name, value, needle):
    with pytest.raises(cfg.ConfigError) as err:
        cfg.parse_value(name, value)
    text = str(err.value)
    assert needle in text and repr(name) in text and "\n" not in text


def test_merged_validates_and_keeps_the_rest():
    base = cfg.defaults()
    out = cfg.merged(base, {"edl": "off", "fill.kernel": "7"})
    assert out["edl"] is False and out["fill.kernel"] == 7 and out["budget"] == base["budget"]
    with pytest.raises(cfg.ConfigError):
        cfg.merged(base, {"fill.kernel": 4})
