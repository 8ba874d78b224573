"""The hold sweep's arithmetic: each target placed between the references measured beside it."""

from __future__ import annotations

import pytest

from bench.lod_hold import target_between, target_row, targets_figures


def refs(empty: float, full: float, floor: float | None = None) -> dict:
    floor = empty if floor is None else floor
    return {"empty": {"wall_p50": empty}, "floor": {"wall_p50": floor, "budget": 10521}, "full": {"wall_p50": full}}


def held(ms: float) -> dict:
    return {
        "wall_p50": ms,
        "p95_over_p50": 1.1,
        "frame": {"budget": 5000},
        "load": 1.0,
        "first_frame": 100,
        "last_frame": 189,
    }


def test_a_target_lies_at_its_fraction_of_the_way_from_empty_to_full():
    assert target_between(20.0, 120.0, 0.0) == 20.0
    assert target_between(20.0, 120.0, 0.25) == 45.0
    assert target_between(20.0, 120.0, 1.0) == 120.0


def test_the_error_is_against_the_references_before_and_against_both_sides():
    """References that drifted from 20/120 to 30/140 ms: the target set at F=0.5 is 70 ms (the
    ones before); the range across the target's minutes puts it at 77.5 ms."""
    row = target_row(0.5, refs(20.0, 120.0), refs(30.0, 140.0), held(77.5))
    assert row["target_ms"] == pytest.approx(70.0)
    assert row["target_mid_ms"] == pytest.approx(77.5)
    assert row["error"] == pytest.approx(77.5 / 70.0 - 1.0)
    assert row["error_mid"] == pytest.approx(0.0)
    assert (row["empty_after"], row["full_after"]) == (30.0, 140.0)


def test_the_headline_counts_targets_within_five_percent_and_the_range_of_the_references():
    rows = [
        target_row(0.1, refs(20.0, 120.0, floor=35.0), refs(20.0, 120.0), held(30.0 * 1.04)),
        target_row(0.5, refs(20.0, 120.0), refs(25.0, 100.0), held(70.0 * 0.9)),
    ]
    head = targets_figures(rows)
    assert head["targets"] == 2
    assert head["error"]["within_5pct"] == 1
    assert head["error"]["worst"] == pytest.approx(0.1)
    assert head["empty_ms"] == (20.0, 25.0) and head["full_ms"] == (100.0, 120.0)
    assert head["full_over_empty"] == pytest.approx((4.0, 6.0))
    assert head["below_floor"] == 1  # the 30 ms target lies under the floor's 35 ms frame
    assert head["above_full"] == 0 and head["inside"] == {"targets": 1, "within_5pct": 0}
    above = target_row(0.9, refs(20.0, 120.0), refs(20.0, 100.0), held(95.0))  # 110 ms: the full frame took 100 after
    assert targets_figures([*rows, above])["above_full"] == 1


def test_a_setting_that_is_not_key_value_is_one_sentence_and_status_2(capsys):
    import argparse

    from bench.lod_hold import main_hold
    from protocol.exit_codes import USER_ERROR

    assert main_hold(argparse.Namespace(hold_set=["edl"], targets=[0.5])) == USER_ERROR
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["pcvr bench lod: --set 'edl' is not KEY=VALUE (e.g. --set edl=off)."]
