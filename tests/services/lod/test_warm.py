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
    proc, info, c, _ = start_run(
        dataset, tmp_path / "runs", hang_timeout=4.0, env_extra={"NUMBA_CACHE_DIR": str(cache)}
    )
    try:
        lo, hi = np.asarray(info.scene["bbox_min"]), np.asarray(info.scene["bbox_max"])
        centre, ext = (lo + hi) / 2, float((hi - lo).max())
        c.pose([centre[0], lo[1] - 0.6 * ext, hi[2] + 0.5 * ext], 0.0, -35.0)
        wait_drawn(c, info, timeout=180)
        lod = c.status().services["lod"]
        assert lod["restarts"] == 0, diagnosis(c, info)
        log = (Path(info.run_dir) / "pcvr.log").read_text()
        assert "selection kernels ready" in log and "compiled, now in numba's cache" in log, log[-3000:]
        assert "hung" not in log, log[-3000:]
        assert any(cache.rglob("*.nbc")), "nothing was compiled into the run's own cache"
    finally:
        stop_run(proc, info)


def test_a_compile_that_does_not_finish_in_time_ends_lod_with_one_error_line(tmp_path):
    """A stuck warm-up would beat forever and answer no pose: past its limit lod exits 1 (the
    launcher restarts it). An empty cache and a 1 s limit make a real compile 'stuck'."""
    import json
    import os
    import subprocess
    import sys

    from protocol.addresses import CONFIG_FILE, RunInfo, make_addresses
    from tests.live_run import ROOT

    dataset = build_autzen_small(tmp_path)
    info = RunInfo(
        "t",
        str(tmp_path),
        make_addresses(tmp_path),
        [dataset],
        f"pcvr_warmtest{os.getpid()}_",
        launcher_pid=os.getpid(),
    )
    info.write()
    (tmp_path / CONFIG_FILE).write_text(json.dumps({}))
    cache = tmp_path / "empty-cache"
    cache.mkdir()
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), PCVR_LOD_WARM_UP_LIMIT_S="1")
    proc = subprocess.run(
        [sys.executable, "-m", "services.lod.service", "--run-dir", str(tmp_path)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert "the selection kernels did not compile within 1 s" in proc.stderr, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr


def build_autzen_small(folder: Path) -> str:
    from services.loader.build import build_dataset

    out = folder / "autzen.pcvr"
    build_dataset([str(Path(__file__).resolve().parents[3] / "data" / "autzen_trim.laz")], str(out), leaf_size=20000)
    return str(out)
