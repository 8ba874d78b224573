"""protocol.dataset: a built dataset opens, reads nodes by column, and every way a dataset can be
broken is one DatasetError sentence, never a traceback or a wrong node."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from protocol.dataset import DatasetError, DatasetMeta, open_dataset

DATA = Path(__file__).resolve().parents[2] / "data"


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    from services.loader.build import build_dataset

    out = tmp_path_factory.mktemp("ds") / "a.pcvr"
    build_dataset([str(DATA / "autzen_trim.laz")], str(out), leaf_size=10_000)
    return out


def copy(built, tmp_path) -> Path:
    dst = tmp_path / "c.pcvr"
    shutil.copytree(built, dst)
    return dst


def test_reads_only_the_columns_asked_and_world_coordinates(built):
    with open_dataset(built) as ds:
        b = ds.read_node(0, ["classification"])
        assert b.schema.names == ["classification"] and b.num_rows == ds.nodes.own_count[0]
        w = ds.node_xyz_world(0)
        q = ds.node_xyz_int(0)
        np.testing.assert_allclose(w, q * ds.scale + ds.offset, rtol=0, atol=0)
        assert (w >= ds.nodes.bbox_min[0] - 1e-9).all() and (w <= ds.nodes.bbox_max[0] + 1e-9).all()


def test_bad_node_ids_and_columns_are_refused(built):
    with open_dataset(built) as ds:
        for bad in (-1, len(ds.nodes)):
            with pytest.raises(DatasetError, match="no node"):
                ds.read_node(bad)
        with pytest.raises(DatasetError, match="no attribute 'colour'"):
            ds.read_node(0, ["colour"])


def test_newer_minor_fields_are_tolerated_and_a_new_major_refused(built, tmp_path):
    d = copy(built, tmp_path)
    meta = json.loads((d / "meta.json").read_text())
    meta["format_version"] = "1.7"
    meta["something_new"] = {"x": 1}
    (d / "meta.json").write_text(json.dumps(meta))
    with open_dataset(d) as ds:
        assert ds.meta.point_count == 110_000
    meta["format_version"] = "2.0"
    (d / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match="format version 2.0"):
        open_dataset(d)


@pytest.mark.parametrize(
    "breakage,needle",
    [
        ("no_dir", "not a pcvr dataset directory"),
        ("no_meta", "no meta.json"),
        ("bad_json", "not valid JSON"),
        ("not_object", "JSON object"),
        ("other_format", "not a pcvr dataset"),
        ("missing_field", "lacks the field"),
        ("no_point_files", "lists no point files"),
        ("missing_point_file", "cannot read its Arrow files"),
        ("count_mismatch", "hierarchy has"),
        ("bad_hierarchy", "cannot read its Arrow files"),
    ],
)
def test_broken_datasets_give_one_sentence(built, tmp_path, breakage, needle):
    d = copy(built, tmp_path)
    meta = json.loads((d / "meta.json").read_text())
    if breakage == "no_dir":
        d = tmp_path / "nothing"
    elif breakage == "no_meta":
        (d / "meta.json").unlink()
    elif breakage == "bad_json":
        (d / "meta.json").write_text("{ not json")
    elif breakage == "not_object":
        (d / "meta.json").write_text("[1, 2]")
    elif breakage == "other_format":
        meta["format"] = "potree"
    elif breakage == "missing_field":
        del meta["scale"]
    elif breakage == "no_point_files":
        meta["point_files"] = []
    elif breakage == "missing_point_file":
        meta["point_files"] = meta["point_files"] + ["points/gone.arrow"]
    elif breakage == "count_mismatch":
        meta["node_count"] += 1
    elif breakage == "bad_hierarchy":
        (d / "hierarchy.arrow").write_bytes(b"garbage")
    if breakage in ("other_format", "missing_field", "no_point_files", "missing_point_file", "count_mismatch"):
        (d / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError) as err:
        open_dataset(d)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_meta_round_trips_through_json(built):
    with open_dataset(built) as ds:
        again = DatasetMeta.from_json(ds.meta.to_json())
        assert again == ds.meta
