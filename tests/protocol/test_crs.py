"""Lengths in sentences: a CRS without a unit is not a unit called "unknown"."""

from protocol.crs import crs_unit, length_text


def test_a_length_names_its_unit_or_says_there_is_none():
    assert length_text(1.0, "foot") == "1 foot"
    assert length_text(0.5, "metre") == "0.5 metre"
    unit = crs_unit(None)["name"]
    assert length_text(1.0, unit) == "1 coordinate unit (the dataset's CRS names no unit)"
    assert length_text(2.0, None) == "2 coordinate units (the dataset's CRS names no unit)"
    assert "unknown" not in length_text(1.0, unit)
