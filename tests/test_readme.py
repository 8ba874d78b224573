"""The README stays true: its first lines are the two set-up commands, and it documents every
config key the runtime accepts."""

from __future__ import annotations

from pathlib import Path

from protocol.config import KEYS

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()


def test_readme_opens_with_the_two_commands():
    lines = README.splitlines()
    assert lines[0] == "```"
    assert lines[1] == "bash setup.sh && .venv/bin/pcvr demo"
    assert lines[2].startswith("bash setup.sh --test && .venv/bin/python -m pytest")
    ci = (Path(__file__).resolve().parents[1] / ".ci" / "run").read_text()
    assert lines[2] in ci, ".ci/run must call the README's test command"


def test_readme_documents_every_config_key():
    missing = [k.name for k in KEYS if f"`{k.name}`" not in README]
    assert not missing, f"README lacks config keys: {missing}"
