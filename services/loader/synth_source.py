"""`synth:town?points=1e9&seed=1` as a `pcvr build` input: the `pcvr synth` file, never written.

Why: a billion-point LAS file is 34 GB, and its dataset ~40 GB more, beyond this disk; the build
reads its input twice (a sample of runs spread over the file, then every record), and a synthetic
point is a function of (seed, index) alone (:mod:`services.loader.synth_kernel`), so both passes
can generate exactly the records the file would hold, in any order or chunking. The source
presents itself as that uncompressed LAS file (format, scale, offset, CRS records, point layout),
so the dataset is the one `pcvr synth OUT.las` followed by `pcvr build OUT.las` makes.

Parameters (query string): ``points`` (required; 1e9, 10M, ...), ``seed`` (0), ``scale`` (0.001),
``point_format`` (3), ``origin`` (``E,N,H``; 500000,5400000,250), ``order`` (scan or random;
scan).
"""

from __future__ import annotations

import base64
from collections.abc import Iterator
from urllib.parse import parse_qsl

import laspy
import numpy as np

from services.loader.sources.base import Attribute, SourceError, SourceInfo
from services.loader.sources.las import COORDS, LasSource, bit_fields
from services.loader.synth import BLOCK, GEOKEYS_32632, ORDERS, WKT_32632, Town

PREFIX = "synth:"
SCENES = ("town",)
PARAMETERS = ("points", "seed", "scale", "point_format", "origin", "order")


def is_synth(spec: str) -> bool:
    return str(spec).startswith(PREFIX)


def parse_spec(spec: str) -> dict:
    """``synth:town?points=N&...`` -> Town keyword arguments; bad specs are one sentence."""
    from services.runtime.sizes import parse_count

    body = spec[len(PREFIX) :]
    scene, _, query = body.partition("?")
    if scene not in SCENES:
        raise SourceError(f"{spec}: unknown synthetic scene {scene!r} (use {', '.join(PREFIX + s for s in SCENES)}).")
    args: dict = {}
    for key, value in parse_qsl(query, keep_blank_values=True, strict_parsing=False):
        if key not in PARAMETERS:
            raise SourceError(f"{spec}: unknown parameter {key!r} (use {', '.join(PARAMETERS)}).")
        try:
            if key == "points":
                args["n_points"] = parse_count(value)
            elif key == "seed":
                args["seed"] = int(value)
            elif key == "scale":
                args["scale"] = float(value)
            elif key == "point_format":
                args["point_format"] = int(value)
            elif key == "order":
                if value not in ORDERS:
                    raise ValueError(value)
                args["order"] = value
            else:
                origin = tuple(float(v) for v in value.split(","))
                if len(origin) != 3:
                    raise ValueError(value)
                args["origin"] = origin
        except Exception:
            raise SourceError(f"{spec}: {key}={value!r} is not a valid value.") from None
    if "n_points" not in args:
        raise SourceError(f"{spec}: says no number of points (add ?points=N, e.g. ?points=1e9).")
    return args


class SynthSource(LasSource):
    """A :class:`LasSource` whose records are generated, not read; decoding is the file's own."""

    uncompressed = True  # pass 1 samples runs of records, as it seeks in an uncompressed LAS file

    def __init__(self, spec: str):
        self.path = spec
        self.town = Town(**parse_spec(spec))
        h = self.town.header
        self.header = h
        self.raw_dtype = h.point_format.dtype()
        sample = laspy.PackedPointRecord.zeros(1, h.point_format)
        self._dims = [d for d in h.point_format.dimension_names if d not in COORDS and np.asarray(sample[d]).ndim == 1]
        self._raw_extra: set = set()
        self.attributes = tuple(Attribute(d, np.asarray(sample[d]).dtype) for d in self._dims)
        self._bits = bit_fields(h.point_format)
        crs_vlrs = [
            {
                "user_id": v.user_id,
                "record_id": v.record_id,
                "description": v.description,
                "data": base64.b64encode(bytes(v.record_data)).decode(),
            }
            for v in h.vlrs
        ]
        self.info = SourceInfo(
            path=spec,
            format=f"LAS {h.version} point format {h.point_format.id}",
            point_count=self.town.n_points,
            scale=tuple(float(s) for s in h.scales),
            offset=tuple(float(o) for o in h.offsets),
            crs_wkt=WKT_32632,
            crs_geotiff_keys=tuple(GEOKEYS_32632),
            las_point_format=int(h.point_format.id),
            las_version=str(h.version),
            extra={"crs_vlrs": crs_vlrs, "extra_bytes": []},
        )

    def chunks(self, chunk_points: int) -> Iterator[np.ndarray]:
        n = self.town.n_points
        step = max(min(int(chunk_points), BLOCK), 1)
        for lo in range(0, n, step):
            yield self.town.records(lo, min(step, n - lo))

    def sample_blocks(self, n_blocks: int, block: int) -> np.ndarray:
        """The runs :meth:`LasSource.sample_blocks` would read from the file, generated."""
        n = self.town.n_points
        starts = np.unique(np.linspace(0, max(n - block, 0), max(n_blocks, 1)).astype(np.int64))
        runs = (starts[:, None] + np.arange(block)).ravel()
        return self.town.records_at(runs[runs < n])

    def close(self) -> None:
        pass


def open_synth(spec: str) -> SynthSource:
    return SynthSource(spec)
