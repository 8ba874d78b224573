"""PanelModel against a real running pcvr: status, frame samples, config round trips, errors."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from protocol import config as cfg
from services.launcher.client import ApiError, Client
from services.ui.model import GROUP_TITLES, PanelModel, Widget, form_groups, widget_kind

from .conftest import until


@pytest.fixture
def model(run):
    m = PanelModel.attach(run["info"].run_dir, timeout=10)
    yield m
    m.close()


def test_attach_finds_the_newest_run(run, monkeypatch):
    monkeypatch.setenv("PCVR_RUN_BASE", str(run["base"]))
    m = PanelModel.attach()
    try:
        assert m.refresh_status().run_id == run["info"].run_id
        assert m.run_id == run["info"].run_id
    finally:
        m.close()


def test_attach_without_a_run_is_one_sentence(tmp_path, monkeypatch):
    monkeypatch.setenv("PCVR_RUN_BASE", str(tmp_path))
    with pytest.raises(ApiError, match=r"^no running pcvr found \(start one with `pcvr run` or `pcvr demo`\)\.$"):
        PanelModel.attach()


def test_status_lists_every_service_and_fetches_config(model, run):
    # every service up (under a loaded machine the launcher may have restarted one: wait it out)
    until(lambda: all(r["alive"] for r in (model.refresh_status(), model.services())[1]), 30, "every service alive")
    rows = {r["name"]: r for r in model.services()}
    assert set(rows) == {"loader", "lod", "render", "interaction"}
    for name, r in rows.items():
        s = model.status.services[name]
        assert r["alive"] and r["pid"] == s["pid"] > 0, rows
        assert r["restarts"] == s["restarts"] >= 0 and r["state"] == s["state"] != "", rows
        assert r["heartbeat_age_s"] == s["heartbeat_age_s"] < 10, rows
        assert r["niceness"] == s["niceness"] is not None, rows
    assert rows["render"]["niceness"] < rows["lod"]["niceness"], rows  # render first, whether privileged or not
    assert set(model.values) == set(cfg.BY_NAME)
    assert model.values["dynamic_budget"] is False  # the run's --set
    assert model.config_seq == run["client"].status().config_seq


def test_frame_samples_carry_rates_times_points_and_budget(model):
    def drawing():
        time.sleep(0.3)
        model.refresh_status()
        return len(model.history) >= 2 and (model.latest.points or 0) > 1000 and model.latest.budget

    until(drawing, 60, "points drawn")
    s = model.latest
    assert len(model.history) >= 2
    assert s.fps is not None and 0.5 < s.fps < 200
    assert s.cpu_ms > 0 and s.gpu_ms > 0 and s.wall_ms >= s.cpu_ms * 0.5
    assert s.points > 1000 and s.nodes >= 1
    assert s.budget == model.values["budget"]  # dynamic budget off: lod uses the configured one


def test_poll_returns_a_copy(model):
    snap = model.poll()
    n = len(snap.samples)
    model.refresh_status()
    assert len(snap.samples) == n and len(model.history) == n + 1
    snap.values["edl"] = "changed"
    assert model.values["edl"] != "changed"


@pytest.mark.parametrize(
    "name,value",
    [
        ("ssao", True),
        ("color_scheme", "elevation"),
        ("edl.strength", 2.5),
        ("fill.kernel", 7),
        ("ssao.samples", 20),
        ("elevation.min", 3.25),
    ],
)
def test_config_set_round_trips_through_config_get(model, run, restore, name, value):
    model.refresh_config()
    assert model.values[name] != value
    assert model.set_value(name, value) == value
    other = Client(run["info"], timeout=10)
    try:
        got = other.config_get(name).value
    finally:
        other.close()
    assert got == value and type(got) is type(value)
    assert model.refresh_config()[name] == value
    assert model.last_error is None


@pytest.mark.parametrize(
    "name,value",
    [
        ("edl.strength", 99),
        ("color_scheme", "purple"),
        ("ssao", "maybe"),
        ("fill.kernel", 4),
        ("elevation.min", "high"),
    ],
)
def test_a_bad_value_gives_the_servers_sentence(model, run, name, value):
    model.refresh_config()
    before = model.values[name]
    with pytest.raises(cfg.ConfigError) as expected:
        cfg.parse_value(name, value)
    with pytest.raises(ApiError) as got:
        model.set_value(name, value)
    assert str(got.value) == str(expected.value) == model.last_error
    assert "Traceback" not in str(got.value) and str(got.value).endswith(".")
    assert run["client"].config_get(name).value == before


def test_an_unknown_key_is_refused(model):
    with pytest.raises(ApiError, match=r"^unknown config key 'no_such_key'"):
        model.set_value("no_such_key", 1)


def test_screenshot_saves_a_png_per_eye(model, tmp_path):
    from PIL import Image

    for eye in ("left", "right"):
        png, path = model.screenshot(eye, tmp_path)
        assert path.parent == tmp_path and path.name.startswith(f"{model.run_id}-{eye}-")
        assert path.read_bytes() == png and png[:8] == b"\x89PNG\r\n\x1a\n"
        img = np.asarray(Image.open(path))
        assert img.shape[0] > 100 and img.shape[1] > 100
    _, again = model.screenshot("left", tmp_path)
    assert again.name.endswith("-002.png")
    png, none = model.screenshot("right")
    assert none is None and png[:4] == b"\x89PNG"


def test_path_play_moves_the_head(model):
    def head():
        h = model.refresh_status().head
        return np.asarray(h, np.float64).reshape(4, 4)[:3, 3]

    reply = model.play_path("orbit", speed=2.0)
    assert reply.path == "orbit" and reply.loop is True and reply.duration_s > 0
    start = head()
    until(lambda: np.linalg.norm(head() - start) > 1.0, 30, "the head to move along the orbit")


def test_form_groups_cover_every_key_once_in_order():
    groups = form_groups()
    names = [k.name for _, keys in groups for k in keys]
    assert sorted(names) == sorted(cfg.BY_NAME) and len(names) == len(set(names))
    assert [t for t, _ in groups] == list(GROUP_TITLES[:5])
    by = {k.name: t for t, keys in groups for k in keys}
    assert by["hidden_mesh"] == "Performance techniques" and by["paraboloids"] == "Point appearance"
    assert by["fill.kernel"] == by["msaa"] == "Post-processing" and by["elevation.max"] == "Colour"
    assert by["gpu_memory_points"] == "Budget"


def test_a_new_key_joins_its_neighbours_group_and_gets_a_widget():
    keys = list(cfg.KEYS)
    i = keys.index(cfg.BY_NAME["msaa"])
    new = [
        cfg.Key("edl.gamma", float, 1.0, "new", lo=0.1, hi=4.0),
        cfg.Key("bloom", bool, False, "new"),
        cfg.Key("zz_first", str, "a", "new", choices=("a", "b")),
    ]
    keys[i + 1 : i + 1] = new[:2]
    groups = dict(form_groups(tuple([new[2]] + keys)))
    assert [k.name for k in groups["Post-processing"]][-2:] == ["edl.gamma", "bloom"]
    assert [k.name for k in groups["Other"]] == ["zz_first"]
    assert widget_kind(new[0]) == Widget.SPIN_FLOAT and widget_kind(new[1]) == Widget.CHECK
    assert widget_kind(new[2]) == Widget.COMBO
    assert widget_kind(cfg.BY_NAME["elevation.min"]) == Widget.TEXT and math.isnan(cfg.BY_NAME["elevation.min"].default)


def test_reset_defaults_puts_every_key_back(model, run, restore):
    model.set_value("color_scheme", "level")
    model.set_value("elevation.max", 12.0)
    model.set_value("budget", 123_000)
    values = model.reset_defaults()
    now = run["client"].config_get().values
    for key in cfg.KEYS:
        want = None if isinstance(key.default, float) and math.isnan(key.default) else key.default
        assert values[key.name] == now[key.name] == want, key.name


def test_the_model_imports_no_qt():
    import subprocess
    import sys

    from .conftest import ROOT

    code = "import sys, services.ui.model; print([m for m in sys.modules if m.startswith(('PySide6', 'shiboken'))])"
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and proc.stdout.strip() == "[]", proc.stderr
