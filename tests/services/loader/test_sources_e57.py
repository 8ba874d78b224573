"""E57 reader on real files written with pye57: several scans, poses, colour, intensity, invalid points."""

from __future__ import annotations

import numpy as np
import pytest

from services.loader.sources import SourceError, open_source
from services.loader.sources.e57 import E57Source

from .float_fixtures import quat_z, read_all, rot_z, world, write_e57, write_e57_spherical


def _scans():
    rng = np.random.default_rng(5)
    a = rng.random((600, 3)) * [20, 10, 3]
    b = rng.random((400, 3)) * [5, 5, 8]
    inv = np.zeros(400, bool)
    inv[[0, 17, 399]] = True
    return [
        {
            "points": a,
            "rotation": quat_z(90),
            "translation": (500000.0, 5400000.0, 250.0),
            "intensity": rng.random(600) * 0.5 + 0.25,
            "rgb": rng.integers(0, 256, (600, 3)),
        },
        {
            "points": b,
            "rotation": quat_z(-30),
            "translation": (500050.0, 5400020.0, 252.0),
            "intensity": rng.random(400),
            "rgb": rng.integers(0, 256, (400, 3)),
            "invalid": inv,
        },
    ]


def test_every_scan_with_its_pose(tmp_path):
    scans = _scans()
    write_e57(tmp_path / "s.e57", scans)
    src = open_source(str(tmp_path / "s.e57"))
    assert isinstance(src, E57Source)
    assert src.info.format == "E57 (2 scans)" and src.info.point_count == 1000
    assert [a.name for a in src.attributes] == ["red", "green", "blue", "intensity"]
    assert src.info.rgb_bits == 8
    raw = read_all(src, 128)
    assert len(raw) == 997 and src.dropped_invalid == 3 and src.dropped_nonfinite == 0
    # pye57 stores coordinates as float32: compare with the float32 values it wrote
    want = [
        np.asarray(s["points"], np.float32).astype(np.float64) @ rot_z(d).T + np.asarray(s["translation"])
        for s, d in zip(scans, (90, -30))
    ]
    want[1] = want[1][~scans[1]["invalid"]]
    want = np.concatenate(want)
    assert np.abs(world(src, raw) - want).max() <= 0.0005 + 1e-6
    assert src.info.offset == tuple(float(np.floor(want[:600, a].min())) for a in range(3))
    cols = src.decode(raw)
    rgb = np.concatenate([scans[0]["rgb"], scans[1]["rgb"][~scans[1]["invalid"]]])
    assert np.array_equal(cols["red"], rgb[:, 0]) and np.array_equal(cols["blue"], rgb[:, 2])
    # intensity: rescaled from each scan's declared limits (its own min..max) to 0..65535
    assert cols["intensity"][:600].min() == 0 and cols["intensity"][:600].max() == 65535
    i0 = np.asarray(scans[0]["intensity"], np.float32).astype(np.float64)
    np.testing.assert_allclose(cols["intensity"][:600], np.rint((i0 - i0.min()) / np.ptp(i0) * 65535), atol=1.5)
    assert np.array_equal(read_all(src, 1000), raw)  # re-iterable, chunk size independent
    src.close()


def test_invalid_points_are_no_data_but_nan_is_refused_when_strict(tmp_path):
    scans = _scans()
    write_e57(tmp_path / "s.e57", scans)
    assert len(read_all(open_source(str(tmp_path / "s.e57"), strict=True))) == 997
    rae = np.ones((50, 3))
    rae[7, 0] = np.nan  # pye57's writer refuses NaN; libE57 does not
    write_e57_spherical(tmp_path / "n.e57", rae)
    src = open_source(str(tmp_path / "n.e57"))
    assert len(read_all(src)) == 49 and src.dropped_nonfinite == 1 and src.dropped_invalid == 0
    with pytest.raises(SourceError, match=r"n\.e57: point 8 has a NaN or infinite coordinate \(strict mode\)"):
        read_all(open_source(str(tmp_path / "n.e57"), strict=True))


def test_scan_without_colour_or_intensity(tmp_path):
    p = np.array([[0.0, 0, 0], [1, 2, 3], [4, 5, 6]])
    write_e57(tmp_path / "plain.e57", [{"points": p, "translation": (10.5, 20.5, 30.5)}])
    src = open_source(str(tmp_path / "plain.e57"))
    assert src.attributes == () and src.info.offset == (10.0, 20.0, 30.0)
    assert np.abs(world(src, read_all(src)) - (p + [10.5, 20.5, 30.5])).max() < 1e-6


def test_spherical_scan(tmp_path):
    rng = np.random.default_rng(2)
    rae = np.stack([rng.random(300) * 30 + 1, rng.uniform(-np.pi, np.pi, 300), rng.uniform(-1.2, 1.2, 300)], 1)
    write_e57_spherical(tmp_path / "sph.e57", rae, translation=(500000.0, 5400000.0, 250.0))
    src = open_source(str(tmp_path / "sph.e57"))
    r, az, el = rae.T
    want = np.stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el)], 1)
    assert np.abs(world(src, read_all(src, 64)) - (want + [500000.0, 5400000.0, 250.0])).max() <= 0.0005 + 1e-9


def test_a_pose_is_read_by_name_and_one_missing_a_component_is_one_sentence(tmp_path):
    """pye57 reads a pose's components in file order: a translation written z first moved the
    scan along the wrong axes, and one without y raised IndexError (found by bench fuzz e57)."""
    rae = np.array([[10.0, 0.0, 0.0], [20.0, np.pi / 2, 0.0], [5.0, 0.0, np.pi / 2]])
    want = np.array([[10.0, 0.0, 0.0], [0.0, 20.0, 0.0], [0.0, 0.0, 5.0]]) + [500000.0, 5400000.0, 250.0]
    write_e57_spherical(tmp_path / "zfirst.e57", rae, translation=(250.0, 500000.0, 5400000.0), translation_keys="zxy")
    src = open_source(str(tmp_path / "zfirst.e57"))
    assert np.abs(world(src, read_all(src, 64)) - want).max() <= 0.0005 + 1e-9
    write_e57_spherical(tmp_path / "noy.e57", rae, translation=(1.0, 2.0), translation_keys="xz")
    with pytest.raises(
        SourceError, match=r"noy\.e57: scan 0's pose translation has no number y \(it needs x, y, z\)\.$"
    ):
        open_source(str(tmp_path / "noy.e57"))


def test_truncated_and_fake_e57_are_one_sentence(tmp_path):
    write_e57(tmp_path / "s.e57", _scans())
    data = (tmp_path / "s.e57").read_bytes()
    (tmp_path / "cut.e57").write_bytes(data[: len(data) // 2])
    with pytest.raises(
        SourceError, match=r"cut\.e57: its E57 header gives a length of \d+ bytes, the file has \d+ \(truncated\)\.$"
    ):
        open_source(str(tmp_path / "cut.e57"))
    (tmp_path / "fake.e57").write_bytes(b"not an e57 file at all" * 10)
    with pytest.raises(SourceError, match=r"fake\.e57: not an E57 file \(it does not start with 'ASTM-E57'\)\.$"):
        open_source(str(tmp_path / "fake.e57"))


@pytest.mark.parametrize(
    "field,value,says",
    [
        (8, 2, r"E57 version 2\.0; pcvr reads E57 1\.0"),
        (40, 4096, r"its E57 header gives a page size of 4096 bytes; E57 pages are 1024"),
        (24, 10**9, r"its E57 header puts the XML section at bytes 1000000000\.\.\+\d+, outside the file's \d+ bytes"),
        (32, 10**6, r"its E57 header puts the XML section at bytes \d+\.\.\+1000000, outside"),
    ],
)
def test_a_damaged_e57_header_is_named_before_libe57_reads_the_file(tmp_path, field, value, says):
    """The 48-byte header is checked first: its fields named (libE57 says "incompatible file
    version" or "bad file length" for all of these, if it says which at all)."""
    import struct

    write_e57(tmp_path / "s.e57", _scans())
    data = bytearray((tmp_path / "s.e57").read_bytes())
    struct.pack_into("<I" if field < 16 else "<Q", data, field, value)
    (tmp_path / "bad.e57").write_bytes(bytes(data))
    with pytest.raises(SourceError, match=rf"^{tmp_path / 'bad.e57'}: {says}"):
        open_source(str(tmp_path / "bad.e57"))
    (tmp_path / "bad.e57").write_bytes(bytes(data[:40]))
    with pytest.raises(SourceError, match=r"bad\.e57: 40 bytes, shorter than the 48-byte E57 header \(truncated\)\.$"):
        open_source(str(tmp_path / "bad.e57"))


def test_build_a_dataset_from_e57(tmp_path):
    from protocol.dataset import open_dataset
    from services.loader.build import build_dataset

    write_e57(tmp_path / "s.e57", _scans())
    report = build_dataset([str(tmp_path / "s.e57")], str(tmp_path / "s.pcvr"), leaf_size=200)
    assert report.dropped_nonfinite == 0
    with open_dataset(tmp_path / "s.pcvr") as ds:
        assert ds.meta.point_count == 997 and ds.meta.source_format == "E57 (2 scans)"


def test_scans_with_different_fields_share_one_layout(tmp_path):
    rng = np.random.default_rng(9)
    rgb = rng.integers(0, 256, (40, 3))
    write_e57(
        tmp_path / "m.e57",
        [{"points": rng.random((40, 3)), "rgb": rgb}, {"points": rng.random((25, 3)), "intensity": rng.random(25)}],
    )
    src = open_source(str(tmp_path / "m.e57"))
    assert [a.name for a in src.attributes] == ["red", "green", "blue", "intensity"]
    cols = src.decode(read_all(src))
    assert np.array_equal(cols["green"][:40], rgb[:, 1]) and not cols["green"][40:].any()
    assert not cols["intensity"][:40].any() and cols["intensity"][40:].max() == 65535
