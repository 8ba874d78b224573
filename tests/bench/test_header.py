"""The first line of a benchmark's printout carries the load average and the cpus."""

from __future__ import annotations

import os

from bench.header import bench_header


def test_the_header_names_the_run_and_ends_with_the_load_and_the_cpus(capsys):
    line = bench_header("pcvr bench x", "2 runs at scale 0.5")
    assert capsys.readouterr().out == line + "\n"
    head, _, tail = line.rpartition("; load ")
    assert head == "pcvr bench x: 2 runs at scale 0.5"
    load, cpus = tail.split(", ")
    assert float(load) >= 0.0 and cpus == f"{os.cpu_count()} cpus"
