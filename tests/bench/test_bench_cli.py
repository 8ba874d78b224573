"""Every benchmark is reachable as `pcvr bench NAME` and explains its options (benchmarks measure;
they are run by hand, not here)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from bench.cli import BENCHMARKS

PCVR = str(Path(sys.executable).with_name("pcvr"))


@pytest.mark.parametrize("name", sorted(BENCHMARKS))
def test_each_benchmark_has_help(name):
    proc = subprocess.run([PCVR, "bench", name, "--help"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert f"usage: pcvr bench {name}" in proc.stdout


@pytest.mark.parametrize("name", sorted(BENCHMARKS))
def test_every_benchmark_option_has_help(name):
    import argparse
    import importlib

    parser = argparse.ArgumentParser()
    importlib.import_module(f"bench.{name}").add_arguments(parser)
    for action in parser._actions:
        if not isinstance(action, argparse._HelpAction):
            assert action.help and action.help.strip(), f"pcvr bench {name}: {action.option_strings} has no help"


def test_unknown_benchmark_is_refused():
    proc = subprocess.run([PCVR, "bench", "nope"], capture_output=True, text=True)
    assert proc.returncode == 2 and "invalid choice" in proc.stderr
