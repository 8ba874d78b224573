"""A real X display for the desktop view's tests and benchmark: Xvfb started here, and what a user
does to a window through the X server itself (libX11 and the XTEST extension, by ctypes): find the
window, read back its pixels as the server holds them, move the pointer, press buttons and keys.

Why through the server: the window's pixels read back this way are what is on the screen (what
the swap delivered), not the renderer's offscreen target; injected events travel the same path
as a real mouse's (server -> glfw -> the backend's callbacks).
"""

from __future__ import annotations

import ctypes
import os
import re
import shutil
import subprocess
import time

import numpy as np


class XError(RuntimeError):
    """No X display to work with (one sentence: what is missing)."""


def start_xvfb(size: str = "1600x1000x24") -> tuple[subprocess.Popen, str]:
    xvfb = shutil.which("Xvfb")
    if xvfb is None:
        raise XError("Xvfb is not installed (Debian: apt-get install -y xvfb); the desktop HMD tests need it.")
    try:
        import glfw  # noqa: F401
    except ImportError:
        raise XError("the glfw package is not installed (pip install glfw); the desktop HMD tests need it.") from None
    r, w = os.pipe()  # -noreset: the server stays up between clients (each test opens its own)
    proc = subprocess.Popen(
        [xvfb, "-displayfd", str(w), "-screen", "0", size, "-nolisten", "tcp", "-noreset"],
        pass_fds=(w,),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    os.close(w)
    number = b""
    deadline = time.monotonic() + 20
    os.set_blocking(r, False)
    while not number.endswith(b"\n") and time.monotonic() < deadline and proc.poll() is None:
        try:
            number += os.read(r, 16)
        except BlockingIOError:
            time.sleep(0.05)
    os.close(r)
    if not number.strip().isdigit():
        proc.kill()
        why = proc.stderr.read().decode(errors="replace")[-500:] if proc.poll() is not None else "no display number"
        raise XError(f"Xvfb did not start: {why}")
    return proc, f":{number.strip().decode()}"


def stop_xvfb(proc: subprocess.Popen) -> None:
    proc.terminate()
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()


class _XImage(ctypes.Structure):
    _fields_ = [
        ("width", ctypes.c_int),
        ("height", ctypes.c_int),
        ("xoffset", ctypes.c_int),
        ("format", ctypes.c_int),
        ("data", ctypes.c_void_p),
        ("byte_order", ctypes.c_int),
        ("bitmap_unit", ctypes.c_int),
        ("bitmap_bit_order", ctypes.c_int),
        ("bitmap_pad", ctypes.c_int),
        ("depth", ctypes.c_int),
        ("bytes_per_line", ctypes.c_int),
        ("bits_per_pixel", ctypes.c_int),
    ]


class XDisplay:
    """One connection to the X server at ``display``."""

    ZPIXMAP = 2

    def __init__(self, display: str):
        self.name = display
        self.x11 = ctypes.CDLL("libX11.so.6")
        self.xtst = ctypes.CDLL("libXtst.so.6")
        x = self.x11
        x.XOpenDisplay.restype = ctypes.c_void_p
        x.XOpenDisplay.argtypes = [ctypes.c_char_p]
        x.XGetImage.restype = ctypes.POINTER(_XImage)
        x.XGetImage.argtypes = [ctypes.c_void_p, ctypes.c_ulong, ctypes.c_int, ctypes.c_int, ctypes.c_uint]
        x.XGetImage.argtypes += [ctypes.c_uint, ctypes.c_ulong, ctypes.c_int]
        x.XFlush.argtypes = [ctypes.c_void_p]
        x.XSync.argtypes = [ctypes.c_void_p, ctypes.c_int]
        x.XKeysymToKeycode.argtypes = [ctypes.c_void_p, ctypes.c_ulong]
        x.XStringToKeysym.restype = ctypes.c_ulong
        x.XStringToKeysym.argtypes = [ctypes.c_char_p]
        x.XCloseDisplay.argtypes = [ctypes.c_void_p]
        x.XResizeWindow.argtypes = [ctypes.c_void_p, ctypes.c_ulong, ctypes.c_uint, ctypes.c_uint]
        t = self.xtst
        t.XTestFakeMotionEvent.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_ulong]
        t.XTestFakeButtonEvent.argtypes = [ctypes.c_void_p, ctypes.c_uint, ctypes.c_int, ctypes.c_ulong]
        t.XTestFakeKeyEvent.argtypes = [ctypes.c_void_p, ctypes.c_uint, ctypes.c_int, ctypes.c_ulong]
        self.dpy = x.XOpenDisplay(display.encode())
        if not self.dpy:
            raise XError(f"cannot open X display {display}")

    def close(self) -> None:
        self.x11.XCloseDisplay(self.dpy)

    def window(self, title: str, timeout: float = 60.0) -> dict:
        """``{"id", "x", "y", "width", "height"}`` of the window named ``title`` (xwininfo)."""
        deadline = time.monotonic() + timeout
        while True:
            out = subprocess.run(
                ["xwininfo", "-display", self.name, "-name", title], capture_output=True, text=True
            ).stdout
            if "Window id" in out:
                num = {k: int(v) for k, v in re.findall(r"(Absolute upper-left [XY]|Width|Height):\s+(-?\d+)", out)}
                return {
                    "id": int(re.search(r"Window id: (0x[0-9a-f]+)", out).group(1), 16),
                    "x": num["Absolute upper-left X"],
                    "y": num["Absolute upper-left Y"],
                    "width": num["Width"],
                    "height": num["Height"],
                }
            if time.monotonic() > deadline:
                raise XError(f"no window named {title!r} on {self.name}")
            time.sleep(0.2)

    def grab(self, window_id: int, width: int, height: int) -> np.ndarray:
        """(height, width, 3) uint8 RGB of the window as the server holds it (top row first)."""
        self.x11.XSync(self.dpy, 0)
        img = self.x11.XGetImage(self.dpy, window_id, 0, 0, width, height, 0xFFFFFFFF, self.ZPIXMAP)
        if not img:
            raise XError("XGetImage returned nothing")
        im = img.contents
        assert im.bits_per_pixel == 32, im.bits_per_pixel
        raw = ctypes.string_at(im.data, im.bytes_per_line * im.height)
        a = np.frombuffer(raw, np.uint8).reshape(im.height, im.bytes_per_line // 4, 4)[:, : im.width]
        return a[:, :, 2::-1].copy()  # BGRX -> RGB

    def resize(self, window_id: int, width: int, height: int) -> None:
        """What a window manager does when the user drags the window's corner."""
        self.x11.XResizeWindow(self.dpy, window_id, int(width), int(height))
        self.x11.XFlush(self.dpy)

    def move(self, x: int, y: int) -> None:
        self.xtst.XTestFakeMotionEvent(self.dpy, -1, int(x), int(y), 0)
        self.x11.XFlush(self.dpy)

    def button(self, number: int, press: bool) -> None:
        """X buttons: 1 left, 2 middle, 3 right, 4 wheel up, 5 wheel down."""
        self.xtst.XTestFakeButtonEvent(self.dpy, int(number), int(bool(press)), 0)
        self.x11.XFlush(self.dpy)

    def click(self, number: int = 1) -> None:
        self.button(number, True)
        self.button(number, False)

    def key(self, keysym: str, press: bool) -> None:
        code = self.x11.XKeysymToKeycode(self.dpy, self.x11.XStringToKeysym(keysym.encode()))
        self.xtst.XTestFakeKeyEvent(self.dpy, code, int(bool(press)), 0)
        self.x11.XFlush(self.dpy)
