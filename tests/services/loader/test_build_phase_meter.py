"""The build's per-phase costs are measured, not estimated: memory held, CPU spent, disk read."""

import os
import time

import numpy as np

from services.loader.build.phase_meter import PhaseMeter, describe


def test_a_phase_reports_its_own_memory_peak_and_cpu_time():
    with PhaseMeter(every_s=0.001) as meter:
        with meter.phase("small"):
            time.sleep(0.05)
        with meter.phase("big"):
            held = np.ones(200 << 20, np.uint8)  # 200 MB, touched
            t = time.process_time()
            while time.process_time() - t < 0.1:
                pass
            time.sleep(0.05)
            del held
    small, big = meter.costs["small"], meter.costs["big"]
    assert big.peak_anon - small.peak_anon > 150 << 20
    assert big.cpu_seconds >= 0.1 and small.cpu_seconds < 0.05
    assert meter.peak >= big.peak_anon
    assert set(meter.seconds()) == {"small", "big"}
    assert "big" in describe(meter.costs)


def test_reads_the_page_cache_missed_count_as_disk_reads(tmp_path):
    path = tmp_path / "blob"
    data = os.urandom(32 << 20)
    with open(path, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    with PhaseMeter() as meter:
        with meter.phase("warm"):
            path.read_bytes()
        fd = os.open(path, os.O_RDONLY)
        os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)  # out of the page cache
        os.close(fd)
        with meter.phase("cold"):
            path.read_bytes()
    warm, cold = meter.costs["warm"], meter.costs["cold"]
    assert warm.read_asked >= len(data) and cold.read_asked >= len(data)
    assert warm.disk_read < len(data) // 4
    assert cold.disk_read >= len(data) * 3 // 4
