"""Addresses and run files: ipc under the run dir by default, loopback tcp by option, newest run."""

import os

from protocol.addresses import SOCKETS, RunInfo, find_runs, make_addresses, newest_run


def test_ipc_addresses_live_in_the_run_dir(tmp_path):
    a = make_addresses(tmp_path)
    assert set(a) == set(SOCKETS)
    assert all(v == f"ipc://{tmp_path}/{k}.sock" for k, v in a.items())


def test_tcp_addresses_are_loopback_and_distinct(tmp_path):
    a = make_addresses(tmp_path, "tcp")
    assert all(v.startswith("tcp://127.0.0.1:") for v in a.values())
    assert len(set(a.values())) == len(a)


def test_newest_live_run_is_found(tmp_path):
    for i, pid in enumerate((os.getpid(), os.getpid(), 2**22 + 12345)):
        d = tmp_path / f"run{i}"
        d.mkdir()
        RunInfo(f"run{i}", str(d), {}, [], "pcvr_x_", launcher_pid=pid, started=100.0 + i).write()
    assert newest_run(tmp_path).run_id == "run1"  # run2's launcher pid is not alive
    assert len(find_runs(tmp_path, live_only=False)) == 3


def test_long_run_dirs_fall_back_to_a_short_socket_dir(tmp_path):
    deep = tmp_path / ("x" * 90) / "run-1"
    a = make_addresses(deep)
    assert all(len(v) - len("ipc://") <= 100 and v.endswith(".sock") for v in a.values())
    assert "run-1" in a["api"]
