"""A damaged points file costs its nodes, not the run, and not the nodes below them.

A real run on autzen; half of the bucket file is cut away under it and a colour scheme switch
makes the loader read every node again. The loader must not die (SIGBUS before its byte ranges
were checked: eleven restarts and the whole run stopped), must report each bad node once (log
and `status`), never read it again, and render must keep drawing. And a run whose top file (the
root) is truncated before it starts: lod, told by the loader, stops asking for the root and
draws the subtrees below it from the healthy bucket file (before, it asked for the root forever
and drew nothing).
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path

from services.runtime.service import HEARTBEAT_S
from tests.live_run import build_autzen, start_run, stop_run, until, wait_drawn


def test_a_file_truncated_during_the_run_is_reported_once_and_the_run_goes_on(tmp_path_factory):
    dataset = Path(build_autzen(tmp_path_factory))
    base = tmp_path_factory.mktemp("runs")
    proc, info, client, _ = start_run(str(dataset), base)
    try:
        wait_drawn(client, info)
        bucket = next(p for p in sorted((dataset / "points").iterdir()) if p.name != "top.arrow")
        with open(bucket, "r+b") as f:
            f.truncate(bucket.stat().st_size // 3)
        client.config_set("color_scheme", "classification")  # another layout: every node read again
        loader = until(
            lambda: (s := client.status().services["loader"])["counters"].get("bad_nodes") and s, 30, "bad nodes"
        )
        time.sleep(3.0)  # lod asks again twice a second: the loader must not read them again
        st = client.status()
        counters = st.services["loader"]["counters"]
        assert all(s["alive"] and s["restarts"] == 0 for s in st.services.values())
        assert counters["bad_nodes"] == len(counters["bad"]) >= loader["counters"]["bad_nodes"]
        assert any(str(bucket) in why and "truncated" in why for why in counters["bad_why"])
        log = (Path(info.run_dir) / "pcvr.log").read_text()
        for key in counters["bad"]:
            cloud, node = key.split(":")
            assert log.count(f"cloud {cloud} node {node} does not read") == 1, key
        assert "Bus error" not in log and "SIGBUS" not in log
        assert client.stats(frames=10).points["mean"] > 0  # render keeps drawing
    finally:
        stop_run(proc, info)
        shutil.rmtree(dataset, ignore_errors=True)


def test_a_truncated_top_file_costs_the_root_and_lod_draws_the_healthy_subtrees(tmp_path_factory):
    dataset = Path(build_autzen(tmp_path_factory))
    top = dataset / "points" / "top.arrow"
    with open(top, "r+b") as f:
        f.truncate(top.stat().st_size // 3)
    base = tmp_path_factory.mktemp("runs")
    proc, info, client, _ = start_run(str(dataset), base)
    try:
        wait_drawn(client, info)  # drawn at all: the root, the only node in top.arrow, is not
        lod = until(
            lambda: (s := client.status().services["lod"])["counters"].get("unavailable_nodes") and s, 20, "lod"
        )
        # a request sent before lod knew may still reach the loader, and each heartbeat is up to
        # HEARTBEAT_S old: the baseline is taken once both have passed
        time.sleep(4 * HEARTBEAT_S)
        asked = client.status().services["loader"]["counters"]
        time.sleep(3.0)  # long enough for lod to ask for an unknown bad root several times (twice a second)
        st = client.status()
        loader = st.services["loader"]["counters"]
        assert loader["bad"] == ["0:0"] and lod["counters"]["unavailable_nodes"] == 1
        assert loader["bad_requested"] == asked["bad_requested"] <= 3  # not named again once lod knew
        assert all(s["alive"] and s["restarts"] == 0 for s in st.services.values())
        assert loader["nodes"] >= 2  # nodes of the healthy file read...
        stats = client.stats(frames=10)
        assert stats.points["mean"] > 1000  # ...and drawn
    finally:
        stop_run(proc, info)
        shutil.rmtree(dataset, ignore_errors=True)
