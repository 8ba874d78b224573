"""What the CI machine is: printed before the tests so a failure there can be told from one here."""

from __future__ import annotations

import os
import platform
import shutil
import subprocess
import sys
from importlib import metadata
from pathlib import Path


def line(name: str, value) -> None:
    print(f"ci-report {name}: {value}")


def main() -> None:
    line("python", sys.version.split()[0] + " on " + platform.platform())
    line("cpus", f"{os.cpu_count()} (usable {len(os.sched_getaffinity(0))})")
    try:
        cpuinfo = Path("/proc/cpuinfo").read_text().splitlines()
        line("cpu", next(l.split(":", 1)[1].strip() for l in cpuinfo if l.startswith("model name")))
    except (OSError, StopIteration):
        pass
    st = os.statvfs("/dev/shm")
    line("/dev/shm", f"{st.f_blocks * st.f_frsize >> 20} MiB, {st.f_bavail * st.f_frsize >> 20} MiB free")
    for f in ("/sys/fs/cgroup/cpu.max", "/sys/fs/cgroup/memory.max"):
        if os.path.exists(f):
            line(f, Path(f).read_text().strip())
    line("load", " ".join(f"{x:.2f}" for x in os.getloadavg()))
    line("TMPDIR", os.environ.get("TMPDIR", "(unset)"))
    fc = shutil.which("fc-list")
    if fc:
        out = subprocess.run([fc], capture_output=True, text=True).stdout
        line("fonts", f"{len(out.splitlines())} (fc-list)")
    for pkg in ("numpy", "pyzmq", "moderngl", "glcontext", "PySide6-Essentials", "numba", "pyarrow", "msgpack"):
        try:
            line(pkg, metadata.version(pkg))
        except metadata.PackageNotFoundError:
            line(pkg, "not installed")
    try:
        import moderngl

        ctx = moderngl.create_standalone_context(backend="egl", require=450)
        line("GL", f"{ctx.info['GL_RENDERER']} / {ctx.info['GL_VERSION']}")
        ctx.release()
    except Exception as exc:
        line("GL", f"unavailable: {exc}")
    try:
        os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
        from PySide6.QtGui import QFontMetrics
        from PySide6.QtWidgets import QApplication

        app = QApplication([])
        f = app.font()
        line("Qt font", f"{f.family()} {f.pointSizeF():g} pt, height {QFontMetrics(f).height()} px")
    except Exception as exc:
        line("Qt font", f"unavailable: {exc}")


if __name__ == "__main__":
    main()
