"""The CPU shares come from /proc: a real child that spins shows as the run's CPU, and the time
it spends in this process's children once reaped still counts to it."""

from __future__ import annotations

import os
import subprocess
import sys
import time

from bench.cpu_share import SHARES, CpuSampler, around, machine_jiffies, summary, tree_cpu_s

# spins {s} s of its own CPU time (not of wall time: a loaded machine must not shorten it)
SPIN = "import time\nwhile time.process_time() < {s}: pass\n"


def test_a_spinning_child_is_the_runs_cpu_and_stays_counted_once_reaped():
    run = subprocess.Popen(
        [
            sys.executable,
            "-c",
            f"import subprocess, sys, time\n"
            f"subprocess.run([sys.executable, '-c', {SPIN.format(s=1.0)!r}])\ntime.sleep(30)",
        ]
    )
    sampler = CpuSampler(run.pid, period=0.25)
    try:
        sampler.start()
        time.sleep(2.0)  # the grandchild spins 1 s, is reaped by its parent, which then sleeps
        sampler.halt.set()
        sampler.join(timeout=5)
        spent = tree_cpu_s(run.pid)
    finally:
        run.kill()
        run.wait()
    cores = os.cpu_count() or 1
    assert spent >= 0.8  # the reaped grandchild's second, in its parent's cutime
    s = summary(sampler.series)
    assert set(s) == set(SHARES)
    # one core of ``cores`` spun for about half the sampled time
    assert 0.25 / cores < s["run"]["mean"] <= 1.0 and s["run"]["p95"] > 0.6 / cores
    assert s["busy"]["mean"] >= s["run"]["mean"] * 0.9
    assert s["bench"]["mean"] < s["run"]["mean"]
    t0 = sampler.series["t"][0]
    assert around(sampler.series, [t0 + 0.5], before=0.3)["run"] > 0.5 / cores
    assert around(sampler.series, [], before=0.3)["run"] is None


def test_the_machine_counters_only_grow():
    a = machine_jiffies()
    subprocess.run([sys.executable, "-c", SPIN.format(s=0.2)])
    b = machine_jiffies()
    assert b[0] > a[0] and b[1] >= a[1] and b[2] > a[2]
