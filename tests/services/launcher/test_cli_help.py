"""`pcvr --help` and every subcommand's --help explain every option."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import pytest

from services.launcher.cli import SUBCOMMANDS, build_parser

PCVR = str(Path(sys.executable).with_name("pcvr"))


def test_top_level_help_lists_every_subcommand():
    out = subprocess.run([PCVR, "--help"], capture_output=True, text=True, check=True).stdout
    for name in SUBCOMMANDS:
        assert name in out


@pytest.mark.parametrize("name", sorted(SUBCOMMANDS))
def test_every_option_of_every_subcommand_has_help(name):
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices[name]
    assert not sub.get_default("_missing"), f"pcvr {name} is wired to a module that does not exist"
    for action in sub._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        assert action.help and action.help.strip(), f"pcvr {name}: {action.option_strings or action.dest} has no help"
    proc = subprocess.run([PCVR, name, "--help"], capture_output=True, text=True)
    assert proc.returncode == 0 and "usage: pcvr" in proc.stdout
