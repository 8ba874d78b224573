"""`synth:town?points=N`: a build input that is the `pcvr synth` file without the file."""

from __future__ import annotations

import json
import signal
from pathlib import Path

import numpy as np
import pytest

from protocol.dataset import HIERARCHY_FILE, META_FILE
from services.loader.build import build_dataset
from services.loader.sources import open_source
from services.loader.synth import synthesize
from services.loader.synth_source import SynthSource, parse_spec
from services.runtime.errors import UserError


def _meta(path: Path) -> dict:
    meta = json.loads((path / META_FILE).read_text())
    meta["build"].pop("seconds")
    for key in ("name", "source_files"):
        meta.pop(key)
    return meta


@pytest.mark.parametrize(
    "n, limit",
    [
        (40_000, "1G"),  # in memory: one read of every record
        (300_000, "1M"),  # out of core: runs sampled as from an uncompressed file, then every record
    ],
)
def test_streamed_build_is_the_file_build(tmp_path, n, limit):
    spec = f"synth:town?points={n}&seed=5&point_format=3"
    las = tmp_path / "town.las"
    synthesize(str(las), n, seed=5, point_format=3)
    a = build_dataset([str(las)], str(tmp_path / "file.pcvr"), memory_limit=limit, leaf_size=4000)
    b = build_dataset([spec], str(tmp_path / "stream.pcvr"), memory_limit=limit, leaf_size=4000)
    assert a.points == b.points == n and a.nodes == b.nodes and a.buckets == b.buckets
    assert (a.buckets > 1) == (limit == "1M")
    fa, fb = tmp_path / "file.pcvr", tmp_path / "stream.pcvr"
    assert _meta(fa) == _meta(fb)
    assert json.loads((fb / META_FILE).read_text())["source_files"] == [spec]
    assert (fa / HIERARCHY_FILE).read_bytes() == (fb / HIERARCHY_FILE).read_bytes()
    files = sorted(p.relative_to(fa) for p in (fa / "points").iterdir())
    assert files == sorted(p.relative_to(fb) for p in (fb / "points").iterdir()) and len(files) > 1
    for rel in files:
        assert (fa / rel).read_bytes() == (fb / rel).read_bytes(), rel


def test_source_presents_itself_as_the_file(tmp_path):
    synthesize(str(tmp_path / "s.las"), 20_000, seed=2, point_format=8, scale=0.01, origin=(300000.0, 4e6, 10.0))
    f = open_source(str(tmp_path / "s.las"))
    s = SynthSource("synth:town?points=20k&seed=2&point_format=8&scale=0.01&origin=300000,4e6,10")
    for name in ("format", "point_count", "scale", "offset", "crs_wkt", "crs_geotiff_keys", "extra"):
        assert getattr(f.info, name) == getattr(s.info, name), name
    assert f.raw_dtype == s.raw_dtype and f.attributes == s.attributes
    raw = np.concatenate(list(s.chunks(7_000)))
    assert np.array_equal(raw, np.concatenate(list(f.chunks(50_000))))
    assert np.array_equal(s.sample_blocks(9, 300), f.sample_blocks(9, 300))
    decoded = s.decode(raw[:100])
    assert set(decoded) == {a.name for a in s.attributes}
    assert np.array_equal(decoded["classification"], f.decode(raw[:100])["classification"])


@pytest.mark.parametrize(
    "spec, words",
    [
        ("synth:city?points=10", "unknown synthetic scene 'city'"),
        ("synth:town", "says no number of points"),
        ("synth:town?points=lots", "points='lots' is not a valid value"),
        ("synth:town?points=10&colour=red", "unknown parameter 'colour'"),
        ("synth:town?points=10&origin=1,2", "origin='1,2' is not a valid value"),
        ("synth:town?points=0", "--points must be at least 1"),
        ("synth:town?points=10&order=sorted", "order='sorted' is not a valid value"),
    ],
)
def test_bad_specs_are_one_sentence(spec, words):
    with pytest.raises(UserError, match=words.replace("?", r"\?")):
        SynthSource(spec)


def test_parse_spec_reads_every_parameter():
    assert parse_spec("synth:town?points=1e9&seed=7&scale=0.01&point_format=6&origin=1,2,3&order=random") == {
        "n_points": 1_000_000_000,
        "seed": 7,
        "scale": 0.01,
        "point_format": 6,
        "origin": (1.0, 2.0, 3.0),
        "order": "random",
    }


def test_cli_builds_a_spec_and_refuses_a_bad_one(tmp_path, capsys):
    from services.launcher.cli import main

    before = signal.getsignal(signal.SIGTERM)  # pcvr build turns SIGTERM into a clean interrupt
    try:
        assert main(["build", "synth:town?points=20k&seed=1", "-o", str(tmp_path / "t.pcvr"), "-q"]) == 0
        assert "20,000 points" in capsys.readouterr().out
        assert main(["build", "synth:town?points=many", "-o", str(tmp_path / "u.pcvr")]) == 2
    finally:
        signal.signal(signal.SIGTERM, before)
    err = capsys.readouterr().err
    assert err.strip().count("\n") == 0 and "Traceback" not in err
    assert "points='many'" in err and not (tmp_path / "u.pcvr").exists()
