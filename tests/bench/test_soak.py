"""The soak's own logic on a real run, for a few seconds with one SIGKILL: every figure of its
report is filled in, the fault is counted and restarted, and the stopped run leaves no segment."""

from __future__ import annotations

import numpy as np
import pytest

from bench.cpu_share import stolen_ms
from bench.soak import SERVICES, Fault, SoakPlan, as_received, fault_stalls, print_report, soak, stall_figures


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
    assert report["fault_stall"]["quiet_gaps"] > 0
    stall = report["stall"]
    assert stall["windows"] == 1 and stall["worst_fault"] in (None, "kill lod")
    assert stall["longest_stall_frames"] >= 1.0 and stall["median_frame_ms"] > 0
    assert stall["quiet_longest_gap_frames"] >= 1.0
    for proc in ("launcher", "render", "render_last_process"):
        assert report["rss_mb"][proc]["start"] > 10 and report["rss_mb"][proc]["end"] > 10
    assert report["frames"] > 10
    cpu = report["cpu"]  # the run drew and served requests: it took CPU, as did this process
    assert len(cpu["series"]["t"]) >= 5 and cpu["summary"]["run"]["mean"] > 0.02
    assert cpu["summary"]["bench"]["mean"] > 0 and 0 <= cpu["summary"]["steal"]["mean"] < 1

    print_report(report)
    out = capsys.readouterr().out
    assert "shared-memory segments left: 0" in out and "unanswered 0" in out
    assert "CPU, share of the machine's cores" in out


def _frames(seconds: float, dt: float, noise_every_s: float, stalls: dict[float, int]):
    """A render at ``dt`` that, from noise alone, takes 4 intervals for one frame every
    ``noise_every_s``, and ``stalls[t]`` intervals for the first frame after each time ``t``."""
    out, t, frame, next_noise, pending = [], 0.0, 0, noise_every_s, sorted(stalls.items())
    while t < seconds:
        step = dt
        if t >= next_noise:
            step, next_noise = 4 * dt, next_noise + noise_every_s
        if pending and t >= pending[0][0]:
            step = pending.pop(0)[1] * dt
        t += step
        frame += 1
        out.append((t, frame))
    return out


def test_the_stall_a_fault_caused_is_what_it_adds_to_the_machines_noise():
    """Noise alone (a 4-interval frame every 3 s, as a loaded machine gives) is no excess; a
    fault followed by a 7-interval frame has an excess of 3 over fault-free windows of as many
    frames, and its window lies beyond their 95th percentile; the raw longest gap is 7 either way."""
    caused = {30.0 + 40 * k: 7 for k in range(4)}
    frames = _frames(400.0, 0.0444, 3.0, caused)
    faults = [Fault(t, "lod", "kill", 1) for t in caused] + [
        Fault(50.0 + 40 * k, "loader", "kill", 2) for k in range(4)
    ]
    got = fault_stalls(frames, sorted(faults, key=lambda f: f.t))
    rows = {r["fault"]: [] for r in got["per_fault"]}
    for r in got["per_fault"]:
        rows[r["fault"]].append(r)
    assert len(rows["kill lod"]) == len(rows["kill loader"]) == 4
    assert all(r["longest"] == 7.0 and r["quiet_p50"] == 4.0 and r["excess"] == 3.0 for r in rows["kill lod"])
    assert all(r["excess"] <= 0.0 and r["lost_excess"] <= 0.0 for r in rows["kill loader"])
    assert got["excess_stall_frames"] == 3.0 and got["beyond_quiet_p95"] == 4
    assert got["longest_by_kind"] == {"kill": 7.0, "stop": None}
    assert all(3.0 <= r["lost_excess"] <= 6.0 for r in rows["kill lod"])  # 6 skipped, give or take a noise frame


def test_each_fault_window_names_the_frame_behind_its_longest_gap_and_the_faults_beside_it():
    frames = _frames(200.0, 0.0444, 3.0, {30.0: 7, 100.0: 6})
    stats = [(20.0 + i % 5, 15.0, 5.0, 1.0, 0.0, 0, 5319, 1) for i in range(len(frames))]
    slow = 1 + next(i for i, (t, _) in enumerate(frames) if t >= 30.0)  # the frame that ends the 7-interval gap
    stats[slow] = (300.0, 280.0, 9.0, 1.0, 12.5, 4, 5319, 6)
    faults = [Fault(30.0, "lod", "kill", 1), Fault(32.0, "loader", "stop", 2), Fault(100.0, "loader", "kill", 3)]
    rows = fault_stalls(frames, faults, stats)["per_fault"]
    lod = next(r for r in rows if r["fault"] == "kill lod")
    assert lod["longest"] == 7.0 and 0.0 < lod["at_s"] < 1.0
    assert lod["frame"]["wall_ms"] == 300.0 and lod["frame"]["uploads"] == 4 and lod["frame"]["missed"] == 6
    assert lod["frame_before"]["wall_ms"] < 30.0
    assert lod["other_faults"] == ["stop loader at +2.0 s"]
    assert next(r for r in rows if r["fault"] == "kill loader")["other_faults"] == []
    assert all("frame" not in r for r in fault_stalls(frames, faults)["per_fault"])  # without stats: as before


def test_a_gap_that_ends_after_render_was_stopped_is_renders_not_the_faults_before_it():
    """A lod kill's window ends at +5 s; render is stopped 2.3 s at +5.01 s, inside the gap that
    began before the window's end. That gap is render's: the window is left out, not counted as
    the kill's 50-frame stall."""
    frames = [(k * 0.0444, k + 1) for k in range(int(100.0 / 0.0444))]
    cut = 5.0 + 30.0 - 0.01  # the last frame before render's stop, inside the lod window
    stalled = [(t, n) for t, n in frames if t <= cut] + [(t + 2.3, n) for t, n in frames if t > cut]
    faults = [Fault(30.0, "lod", "kill", 1), Fault(35.01, "render", "stop", 2, held_s=2.3)]
    assert stall_figures(stalled, faults)["windows"] == 0
    assert fault_stalls(stalled, faults)["per_fault"] == []
    alone = [Fault(30.0, "lod", "kill", 1), Fault(60.0, "render", "stop", 2, held_s=2.3)]
    assert stall_figures(stalled, alone)["windows"] == 1  # without the stop beside it the window counts


def test_a_stall_is_counted_in_the_vsyncs_render_took_not_in_when_this_process_received_the_frame():
    vsync = 11.111
    frames = [(k * 0.0222, k + 1, 2 * vsync) for k in range(2000)]  # every frame 2 vsyncs
    late = [(t + (0.06 if 1000 <= i < 1003 else 0.0), n, own) for i, (t, n, own) in enumerate(frames)]
    fault = [Fault(1000 * 0.0222 - 1.0, "lod", "kill", 1)]
    # received 60 ms late (this process was busy), drawn on time: no stall
    assert stall_figures(late, fault)["longest_stall_frames"] == 1.0
    assert stall_figures(as_received(late), fault)["longest_stall_frames"] > 3.0
    # drawn late (render's own count: 5 vsyncs) though received on time: a stall of 2.5 frames
    slow = [(t, n, 5 * vsync if i == 1001 else own) for i, (t, n, own) in enumerate(frames)]
    got = stall_figures(slow, fault)
    assert (got["longest_stall_frames"], got["worst_fault"]) == (2.5, "kill lod")
    assert abs(got["median_frame_ms"] - 2 * vsync) < 1e-9
    # stats lost on the way (frame numbers skipped) still count as missed frames
    dropped = [f for i, f in enumerate(frames) if not 1001 <= i < 1004]
    assert stall_figures(dropped, fault)["longest_stall_frames"] == 4.0


def test_a_gap_in_which_the_hypervisor_took_a_core_is_told_apart_from_the_faults_own():
    """Two lod kills, each followed by a 7-interval gap; during the first gap the hypervisor took
    a core for 200 ms (steal sampled every 0.1 s). The raw worst stays 7; left out are that gap
    and the noise frames that fell in stolen time, so the worst of the rest is the second kill's 7,
    and far from every fault the noise frames that were not stolen still count."""
    caused = {30.0: 7, 100.0: 7}
    frames = _frames(200.0, 0.0444, 3.0, caused)
    times = np.arange(0.0, 200.05, 0.1)
    steal = np.zeros(times.size)
    gap_start = next(t for t, _ in frames if t >= 30.0)
    steal[(times > gap_start) & (times <= gap_start + 0.25)] = 100.0  # core-ms per 0.1 s interval
    cpu = {"t": list(times), "steal_ms": list(steal)}
    faults = [Fault(t, "lod", "kill", 1) for t in caused]
    stats = [(20.0, 15.0, 5.0, 1.0, 0.0, 0, 5319, 1)] * len(frames)
    got = fault_stalls(frames, faults, stats, cpu)
    first, second = got["per_fault"]  # in the order of the faults
    assert first["longest"] == second["longest"] == 7.0
    assert first["stolen_ms"] >= 150.0 and second["stolen_ms"] == 0.0
    assert first["longest_unstolen"] < 7.0 and second["longest_unstolen"] == 7.0
    assert got["unstolen_stall_frames"] == 7.0 and got["stolen_gaps"] >= 1
    assert got["quiet_unstolen_longest"] == 4.0  # the noise frames far from the faults
    assert stolen_ms(cpu, 0.0, 200.0) == pytest.approx(steal[1:].sum())
