"""What the desktop view's heads-up display says, and when it is refreshed."""

from pathlib import Path

from services.render.hud import REFRESH_S, HudText, dataset_unit, hud_lines

ROOT = Path(__file__).resolve().parents[3]


def test_the_lines_say_rate_size_points_budget_scheme_and_unit():
    lines = hud_lines(61.7, (1280, 800), 1234567, 3000000, True, "elevation", "ft")
    assert lines == [
        "62 fps  1280x800",
        "1,234,567 points drawn",
        "budget 3,000,000 (dynamic)",
        "colour: elevation",
        "unit: ft",
    ]
    assert hud_lines(0, (1, 1), 0, -1, False, "rgb", "m")[2] == "budget: no draw list yet"


def test_refreshed_a_few_times_a_second_and_emptied_when_switched_off():
    h = HudText("m")
    values = dict(fps=90.0, size=(8, 8), points=1, budget=2, dynamic=False, scheme="rgb")
    assert h.update(10.0, True, **values)[-1] == "unit: m"
    assert h.update(10.0 + REFRESH_S / 2, True, **values) is None  # not due yet
    assert h.update(10.0 + REFRESH_S, True, **dict(values, fps=45.0))[0].startswith("45 fps")
    assert h.update(11.0, False, **values) == []  # off: the renderer is told once
    assert h.update(11.1, False, **values) is None


def test_the_unit_is_the_datasets_crs_unit(tmp_path):
    from services.loader.build import build_dataset

    ds = tmp_path / "autzen.pcvr"
    build_dataset([str(ROOT / "data" / "autzen_trim.laz")], str(ds), quiet=True)
    assert dataset_unit([str(ds)]) == "ft"
    assert dataset_unit([str(tmp_path / "missing")]) == "no CRS"
