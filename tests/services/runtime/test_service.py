"""The service base: the heartbeat is built only when one is sent, and says what the report said."""

import os
import signal
import time

import zmq

from protocol import messages as M
from protocol.addresses import RunInfo, make_addresses
from services.runtime.service import HEARTBEAT_S, Service
from services.runtime.transport import receive


def test_the_heartbeats_report_is_built_only_when_a_heartbeat_is_due(tmp_path):
    info = RunInfo("t", str(tmp_path), make_addresses(tmp_path), [], f"pcvr_svctest{os.getpid()}_")
    info.write()
    launcher_in = zmq.Context.instance().socket(zmq.PULL)
    launcher_in.setsockopt(zmq.LINGER, 0)
    launcher_in.bind(info.addresses["launcher_in"])
    handlers = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}  # a service takes both
    svc = Service(str(tmp_path))
    built = []

    def report():
        built.append(time.monotonic())
        return f"working: report {len(built)}", {"reports": len(built)}

    try:
        for _ in range(50):  # a loop's iterations within one heartbeat period
            svc.beat(report)
        assert len(built) == 1
        time.sleep(HEARTBEAT_S * 1.2)
        svc.beat(report)
        svc.beat(report, force=True)
        assert len(built) == 3
        beats = []
        deadline = time.monotonic() + 5.0
        while len(beats) < 3 and time.monotonic() < deadline:
            if launcher_in.poll(100):
                beats += [m for _, m in receive(launcher_in, svc.log) if isinstance(m, M.Heartbeat)]
        assert [(b.state, b.counters) for b in beats] == [(f"working: report {i}", {"reports": i}) for i in (1, 2, 3)]
        assert all(b.pid == os.getpid() and b.service == "service" for b in beats)
    finally:
        svc.control.close()
        svc.to_launcher.close()
        launcher_in.close()
        for s, h in handlers.items():
            signal.signal(s, h)
