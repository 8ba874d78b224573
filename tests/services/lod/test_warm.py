"""The selection kernels compile beside the lod service's loop, not in it.

With numba's cache empty (a fresh install, or a kernel source just edited) the first selection
compiles for ~20 s. Done in the loop, that silenced the heartbeat and the launcher killed lod as
hung, again and again (CI saw nothing drawn for a minute). Here a real run starts with an empty
cache of its own (NUMBA_CACHE_DIR) and a 4 s hang timeout: it must draw with lod never restarted,
and the log must say the kernels were compiled.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from tests.live_run import build_autzen, diagnosis, start_run, stop_run, wait_drawn


def test_a_cold_numba_cache_compiles_without_lod_being_killed_as_hung(tmp_path_factory, tmp_path):
    cache = tmp_path / "numba-cache"
    cache.mkdir()
    dataset = build_autzen(tmp_path_factory, "cold")
    proc, info, c, _ = start_run(dataset, tmp_path / "runs", hang_timeout=4.0,
                                 env_extra={"NUMBA_CACHE_DIR": str(cache)})
    try:
        lo, hi = np.asarray(info.scene["bbox_min"]), np.asarray(info.scene["bbox_max"])
        centre, ext = (lo + hi) / 2, float((hi - lo).max())
        c.pose([centre[0], lo[1] - 0.6 * ext, hi[2] + 0.5 * ext], 0.0, -35.0)
        wait_drawn(c, info, timeout=180)
        lod = c.status()["services"]["lod"]
        assert lod["restarts"] == 0, diagnosis(c, info)
        log = (Path(info.run_dir) / "pcvr.log").read_text()
        assert "selection kernels ready" in log and "compiled, now in numba's cache" in log, log[-3000:]
        assert "hung" not in log, log[-3000:]
        assert any(cache.rglob("*.nbc")), "nothing was compiled into the run's own cache"
    finally:
        stop_run(proc, info)
