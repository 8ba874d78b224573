"""Small real PLY / text / E57 files for the reader tests (written with plyfile and pye57)."""

from __future__ import annotations

import numpy as np


def cloud(n: int = 500, seed: int = 0, coord: str = "f8") -> np.ndarray:
    """UTM-scale points with 8-bit colour, 16-bit intensity, a class and an extra scalar."""
    rng = np.random.default_rng(seed)
    v = np.zeros(
        n,
        dtype=[
            ("x", coord),
            ("y", coord),
            ("z", coord),
            ("red", "u1"),
            ("green", "u1"),
            ("blue", "u1"),
            ("intensity", "u2"),
            ("classification", "u1"),
            ("quality", "f4"),
        ],
    )
    v["x"] = 500123.25 + rng.random(n) * 80
    v["y"] = 5400456.5 + rng.random(n) * 60
    v["z"] = 250.0 + rng.random(n) * 20
    v["red"], v["green"], v["blue"] = (rng.integers(0, 256, n) for _ in range(3))
    v["intensity"] = rng.integers(0, 65536, n)
    v["classification"] = rng.choice([2, 5, 6], n)
    v["quality"] = rng.random(n)
    return v


def write_ply(path, vertices: np.ndarray, text: bool = False, byte_order: str = "<", before=None) -> None:
    from plyfile import PlyData, PlyElement

    elements = [PlyElement.describe(before[1], before[0])] if before is not None else []
    elements.append(PlyElement.describe(vertices, "vertex"))
    PlyData(elements, text=text, byte_order=byte_order).write(str(path))


def write_e57(path, scans: list[dict]) -> None:
    """scans: dicts with 'points' (n, 3) local coordinates, optional 'rotation' (w, x, y, z),
    'translation', 'intensity', 'rgb' (n, 3) uint8 and 'invalid' (n,) bool."""
    import pye57

    e = pye57.E57(str(path), mode="w")
    try:
        for s in scans:
            p = np.asarray(s["points"], np.float64)
            data = {"cartesianX": p[:, 0], "cartesianY": p[:, 1], "cartesianZ": p[:, 2]}
            if "intensity" in s:
                data["intensity"] = np.asarray(s["intensity"], np.float32)
            if "rgb" in s:
                rgb = np.asarray(s["rgb"], np.uint8)
                data.update(colorRed=rgb[:, 0].copy(), colorGreen=rgb[:, 1].copy(), colorBlue=rgb[:, 2].copy())
            if "invalid" in s:
                data["cartesianInvalidState"] = np.asarray(s["invalid"], np.int8)
            e.write_scan_raw(
                data,
                rotation=np.asarray(s.get("rotation", (1.0, 0, 0, 0)), np.float64),
                translation=np.asarray(s.get("translation", (0.0, 0, 0)), np.float64),
            )
    finally:
        e.close()


def quat_z(deg: float) -> tuple[float, float, float, float]:
    a = np.radians(deg) / 2
    return (float(np.cos(a)), 0.0, 0.0, float(np.sin(a)))


def rot_z(deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])


def read_all(source, chunk: int = 1 << 16) -> np.ndarray:
    parts = list(source.chunks(chunk))
    return np.concatenate(parts) if parts else np.empty(0, source.raw_dtype)


def world(source, raw: np.ndarray) -> np.ndarray:
    xyz = np.stack([raw["X"], raw["Y"], raw["Z"]], axis=1).astype(np.float64)
    return xyz * np.asarray(source.info.scale) + np.asarray(source.info.offset)


def write_e57_spherical(path, rae: np.ndarray, translation=(0.0, 0.0, 0.0), translation_keys="xyz") -> None:
    """One scan in spherical coordinates (range, azimuth, elevation), written through libE57
    directly: pye57's writer only writes cartesian scans. ``translation_keys``: the names of the
    translation's components, in the order written (``"zxy"``, or ``"xz"`` for one missing)."""
    import uuid

    import pye57
    from pye57 import libe57

    e = pye57.E57(str(path), mode="w")
    try:
        imf = e.image_file
        scan = libe57.StructureNode(imf)
        scan.set("guid", libe57.StringNode(imf, "{%s}" % uuid.uuid4()))
        pose, rot, tr = (libe57.StructureNode(imf) for _ in range(3))
        for k, v in zip("wxyz", (1.0, 0.0, 0.0, 0.0)):
            rot.set(k, libe57.FloatNode(imf, v))
        for k, v in zip(translation_keys, translation):
            tr.set(k, libe57.FloatNode(imf, float(v)))
        pose.set("rotation", rot)
        pose.set("translation", tr)
        scan.set("pose", pose)
        proto = libe57.StructureNode(imf)
        names = ("sphericalRange", "sphericalAzimuth", "sphericalElevation")
        for k in names:
            proto.set(k, libe57.FloatNode(imf, 0.0, libe57.E57_DOUBLE))
        points = libe57.CompressedVectorNode(imf, proto, libe57.VectorNode(imf, True))
        scan.set("points", points)
        e.data3d.append(scan)
        arrays = [np.ascontiguousarray(rae[:, i], np.float64) for i in range(3)]
        bufs = libe57.VectorSourceDestBuffer()
        for k, a in zip(names, arrays):
            bufs.append(libe57.SourceDestBuffer(imf, k, a, len(a), True, True))
        w = points.writer(bufs)
        w.write(len(rae))
        w.close()
    finally:
        e.close()
