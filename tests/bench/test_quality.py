"""`pcvr bench quality`'s measures: the image-error metrics on known images, and one small real
measurement (autzen_trim, 64x72 per eye): fewer points give a worse image than more, and every row
is also scored against the one common reference."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bench.quality import DEPTH_BITS, image_error, measure, point_path_cost
from tests.shaders.conftest import _egl_unbind

ROOT = Path(__file__).resolve().parents[2]
BG = (26, 30, 40)


def _img(h=20, w=30, fill=(200, 100, 50)):
    img = np.zeros((h, w, 4), np.uint8)
    img[..., :3] = BG
    img[5:15, 5:25, :3] = fill
    depth = np.zeros((h, w), np.float32)
    depth[5:15, 5:25] = 0.1
    return img, depth


def test_image_error_on_known_images():
    ref, rdep = _img()
    same = image_error(ref, rdep, ref, rdep, BG)
    assert same["psnr_db"] == float("inf") and same["holes"] == 0 and same["extra"] == 0
    half, hdep = ref.copy(), rdep.copy()
    half[5:15, 15:25, :3], hdep[5:15, 15:25] = BG, 0  # half the covered pixels gone
    e = image_error(half, hdep, ref, rdep, BG)
    assert e["holes"] == pytest.approx(0.5) and e["extra"] == 0 and e["depth_rel_p95"] == 0
    assert 0 < e["psnr_db"] < 40
    farther = rdep / 1.01  # the surface 1 % farther away
    assert image_error(ref, farther, ref, rdep, BG)["depth_rel_p50"] == pytest.approx(0.01, rel=1e-4)


def test_a_small_real_measurement(tmp_path):
    moderngl = pytest.importorskip("moderngl")
    from protocol.dataset import open_dataset
    from services.loader.build import build_dataset

    out = tmp_path / "autzen.pcvr"
    build_dataset([str(ROOT / "data" / "autzen_trim.laz")], str(out), leaf_size=5000, quiet=True)
    ds = open_dataset(out)
    ctx = moderngl.create_standalone_context(backend="egl", require=450)
    try:
        rows = measure(ds, ctx, (64, 72), (0.03, 1.0), frames=1, log=lambda *_: None)
        paths = point_path_cost(ds, ctx, (64, 72), frames=1, log=lambda *_: None)
    finally:
        ctx.release()
        _egl_unbind()  # else a GLX window later in this pytest process (desktop HMD tests) cannot bind
        ds.close()
    assert {r["view"] for r in rows} == {"overview", "close"} and len(rows) == 2 * 3 * 2
    total = 110_000
    for r in rows:
        assert r["points"] <= min(r["budget"] * total, r["full_points"]) and r["frame_ms"] > 0
        assert 0 <= r["holes"] <= 1 and r["psnr_db"] > 0 and 0 <= r["holes_common"] <= 1 and r["psnr_common_db"] > 0
    adaptive = [r for r in rows if r["variant"] == "adaptive size"]  # the common reference's own way
    assert all(r["holes_common"] == r["holes"] and r["psnr_common_db"] == r["psnr_db"] for r in adaptive)
    for low, high in zip(rows[0::2], rows[1::2]):  # per view and variant: 3 % then 100 %
        assert low["budget"] == 0.03 and high["budget"] == 1.0
        assert low["points"] < high["points"] and low["psnr_db"] < high["psnr_db"]
    # at this tiny size the default detail culling (min_node_px) alone leaves most points out of
    # the full budget: what remains of the reference's image is the culling's own cost
    assert all(r["points"] < r["full_points"] for r in rows[1::2])
    # the compute path's word: its image cost shrinks with the bits a side gets
    assert [r["path"] for r in paths[: 1 + len(DEPTH_BITS)]][0] == "gl_points"
    for view in ("overview", "close"):
        ref, *cs = [r for r in paths if r["view"] == view]
        assert ref["color_err_max"] == 0 and ref["depth_rel_max"] == 0 and ref["speedup"] == 1.0
        assert all(r["points"] == ref["points"] > 0 and r["coverage_diff"] < 0.02 for r in cs)
        # 16 depth bits: 5-6-5 colour, depth to 2^-11; 22: 4-3-3 colour, depth to 2^-17
        by_bits = dict(zip(DEPTH_BITS, cs))
        assert by_bits[16]["color_err_mean"] < 4 and by_bits[16]["depth_rel_p95"] <= 2.0**-11
        assert by_bits[22]["depth_rel_p95"] <= 2.0**-17 < by_bits[16]["depth_rel_p95"]
        assert by_bits[22]["color_err_mean"] > by_bits[16]["color_err_mean"]
