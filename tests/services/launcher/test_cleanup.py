"""A launcher killed with -9 leaves its pool behind; the next launcher removes it (pid in the name)."""
import os
import subprocess

from protocol import shm
from services.launcher.launcher import clean_stale_segments


def test_segments_of_dead_launchers_are_removed_live_ones_kept():
    dead = subprocess.Popen(["true"])
    dead.wait()
    stale = shm.PoolSpec(f"pcvr_{dead.pid}_test_pool", 1, 4096)
    live = shm.PoolSpec(f"pcvr_{os.getpid()}_test_pool", 1, 4096)
    old_style = shm.PoolSpec(f"pcvr_20261213185958{os.getpid()}_pool", 1, 4096)   # no pid: never touched
    pools = [shm.Pool.create(s) for s in (stale, live, old_style)]
    try:
        gone = clean_stale_segments()
        assert stale.name in gone
        left = shm.segments("pcvr_")
        assert stale.name not in left and live.name in left and old_style.name in left
    finally:
        for p, s in zip(pools, (stale, live, old_style)):
            p.close()
            shm.unlink(s.name)
