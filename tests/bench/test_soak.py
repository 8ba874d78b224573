"""The soak's own logic on a real run, for a few seconds with one SIGKILL: every figure of its
report is filled in, the fault is counted and restarted, and the stopped run leaves no segment."""

from __future__ import annotations

from bench.soak import SERVICES, SoakPlan, print_report, soak


def test_a_short_soak_with_one_kill_fills_every_figure(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("PCVR_RUN_BASE", str(tmp_path / "runs"))
    report = soak(SoakPlan(seconds=5.0, services=("lod",), kinds=("kill",), max_faults=1, first_after=1.0))

    assert [(f["service"], f["kind"]) for f in report["faults"]] == [("lod", "kill")]
    assert report["faults_by"]["lod"] == {"kill": 1, "stop": 0}
    assert report["restarts"] == {s: int(s == "lod") for s in SERVICES}
    assert report["segments_left"] == [] and report["launcher_exit"] == 0
    assert report["unanswered"] == []
    sent = report["requests"]["sent"]
    assert set(sent) <= {"status", "stats_past", "config_set", "measure_list", "malformed"} and sum(sent.values()) > 10
    assert report["requests"]["error_replies"].get("malformed", 0) == sent.get("malformed", 0)
    stall = report["stall"]
    assert stall["windows"] == 1 and stall["worst_fault"] in (None, "kill lod")
    assert stall["longest_stall_frames"] >= 1.0 and stall["median_frame_ms"] > 0
    assert stall["quiet_longest_gap_frames"] >= 1.0
    for proc in ("launcher", "render", "render_last_process"):
        assert report["rss_mb"][proc]["start"] > 10 and report["rss_mb"][proc]["end"] > 10
    assert report["frames"] > 10

    print_report(report)
    out = capsys.readouterr().out
    assert "shared-memory segments left: 0" in out and "unanswered 0" in out
