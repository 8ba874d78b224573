"""One percentile summary: the runtime benchmark uses the launcher's stats.describe, no copy of it."""

import ast
from pathlib import Path

import bench.runtime as runtime
from services.launcher import stats


def test_bench_runtime_uses_stats_describe():
    assert runtime.describe is stats.describe
    tree = ast.parse(Path(runtime.__file__).read_text())
    assert not [
        n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef) and n.name in ("_describe", "describe")
    ]
    assert runtime.describe([3.0, None, -1, 1.0])["n"] == 2
