"""What the desktop view's heads-up display says (config ``hud``): the frame rate and the image
size, the points drawn, the point budget (and whether the dynamic budget moves it), the colour
scheme and the CRS unit measurements are in.

Only backends with a window show it (``has_window``): a headset's or the simulated HMD's images
(screenshots, the quality benchmark's comparisons) stay free of text. The text is refreshed a
few times a second, so it can be read and the pipeline lays it out again only then.
"""

from __future__ import annotations

from protocol.crs import crs_unit, unit_symbol
from protocol.dataset import DatasetError, open_dataset

REFRESH_S = 0.25


def dataset_unit(paths) -> str:
    """The CRS unit of the first dataset (``ft``, ``m``, ...), ``no CRS`` without one."""
    for path in paths:
        try:
            meta = open_dataset(path).meta
        except (OSError, ValueError, DatasetError):
            continue
        name = crs_unit(meta.crs_wkt, meta.crs_geotiff_keys)["name"]
        return unit_symbol(name) or "no CRS"
    return "no CRS"


def hud_lines(fps: float, size, points: int, budget: int, dynamic: bool, scheme: str, unit: str) -> list[str]:
    return [
        f"{fps:.0f} fps  {size[0]}x{size[1]}",
        f"{points:,} points drawn",
        f"budget {budget:,}" + (" (dynamic)" if dynamic else "") if budget >= 0 else "budget: no draw list yet",
        f"colour: {scheme}",
        f"unit: {unit}",
    ]


class HudText:
    """The display's lines, refreshed every REFRESH_S; empty while config ``hud`` is off."""

    def __init__(self, unit: str):
        self.unit = unit
        self.lines: list[str] = []
        self._t = -1.0

    def update(self, now: float, on: bool, **values) -> list[str] | None:
        """New lines when they are due (or the display was switched), else None."""
        if not on:
            if self.lines:
                self.lines = []
                return []
            return None
        if self.lines and now - self._t < REFRESH_S:
            return None
        self._t = now
        self.lines = hud_lines(unit=self.unit, **values)
        return self.lines
