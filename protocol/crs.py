"""A dataset's coordinate reference system, read from what LAS files carry: WKT (1 or 2) and
GeoTIFF key directories. Only what pcvr needs: the CRS's own EPSG code and name (``pcvr info``)
and its horizontal linear unit (measurements report feet as feet, and metres beside them).
No projection maths: the dataset's coordinates are kept in the input's CRS, untouched.
"""

from __future__ import annotations

import re

#: EPSG linear unit codes (GeoTIFF ProjLinearUnitsGeoKey 3076 / VerticalUnitsGeoKey 4099)
EPSG_UNITS = {
    9001: ("metre", 1.0),
    9002: ("foot", 0.3048),
    9003: ("US survey foot", 1200.0 / 3937.0),
    9036: ("kilometre", 1000.0),
}


def wkt_tree(text: str):
    """WKT1/WKT2 as nested (keyword, [args]) tuples; strings stay quoted-free strings."""
    tokens = re.findall(r'"(?:[^"]|"")*"|[A-Za-z_][A-Za-z0-9_]*|[-+0-9.eE]+|[\[\](),]', text)
    pos = 0

    def node():
        nonlocal pos
        kw = tokens[pos]
        pos += 1
        args = []
        if pos < len(tokens) and tokens[pos] in "[(":
            pos += 1
            while pos < len(tokens) and tokens[pos] not in "])":
                if tokens[pos] == ",":
                    pos += 1
                    continue
                t = tokens[pos]
                if t.startswith('"'):
                    args.append(t[1:-1].replace('""', '"'))
                    pos += 1
                elif re.match(r"[-+0-9.]", t):
                    args.append(float(t))
                    pos += 1
                else:
                    args.append(node())
            pos += 1
        return (kw.upper(), args)

    return node()


def geokey_entries(geokeys) -> dict[int, tuple[int, int]]:
    """A GeoTIFF key directory (``(version, revision, minor, count)`` then ``(key, location, count,
    value)`` per key) as ``{key: (location, value)}``; location 0 = the value is the number itself."""
    if not geokeys or len(geokeys) < 4:
        return {}
    keys = [int(k) for k in geokeys]
    n = min(keys[3], (len(keys) - 4) // 4)
    return {keys[4 + 4 * i]: (keys[5 + 4 * i], keys[7 + 4 * i]) for i in range(n)}


def unit_symbol(name: str | None) -> str:
    """The short form a label prints after a length: ``m``, ``km``, ``ft`` (international foot),
    ``ftUS`` (US survey foot), the name itself for any other unit (Clarke's foot is not a foot of
    0.3048 m), nothing for ``unknown``."""
    n = (name or "").strip().lower().replace("_", " ")
    if n in ("", "unknown"):
        return ""
    if n in ("foot", "feet", "international foot", "ft"):
        return "ft"
    if n in ("us survey foot", "foot us", "us foot", "survey foot", "ftus"):
        return "ftUS"
    if n.startswith(("kilomet",)):
        return "km"
    if n in ("metre", "meter", "metres", "meters", "m"):
        return "m"
    return str(name)


def length_text(value: float, unit: str | None) -> str:
    """A length for a sentence: ``1 foot``, ``0.5 metre``; where the CRS names no unit (``unknown``)
    it is in the dataset's own coordinate units, and says so rather than "1 unknown"."""
    if (unit or "").strip().lower() in ("", "unknown"):
        return f"{value:g} coordinate unit{'' if value == 1 else 's'} (the dataset's CRS names no unit)"
    return f"{value:g} {unit}"


def crs_unit(wkt: str | None, geokeys=None) -> dict:
    """The horizontal linear unit of a dataset's CRS: ``{"name", "metres"}`` (metres per unit);
    name ``unknown`` (metres None) when the dataset has no CRS."""
    if wkt:
        try:
            tree = wkt_tree(wkt)
        except (IndexError, ValueError):
            tree = None
        if tree is not None:
            found = _projected_unit(tree)
            if found is not None:
                return {"name": found[0], "metres": found[1]}
    loc, value = geokey_entries(geokeys).get(3076, (1, 0))  # ProjLinearUnitsGeoKey
    if loc == 0 and value in EPSG_UNITS:
        name, m = EPSG_UNITS[value]
        return {"name": name, "metres": m}
    return {"name": "unknown", "metres": None}


def _projected_unit(tree):
    kw, args = tree
    if kw in ("COMPD_CS", "COMPOUNDCRS"):
        for a in args:
            if isinstance(a, tuple):
                u = _projected_unit(a)
                if u is not None:
                    return u
        return None
    if kw in ("PROJCS", "PROJCRS", "PROJECTEDCRS", "LOCAL_CS", "ENGCRS", "ENGINEERINGCRS"):
        units = []

        def walk(t, top):
            k, a = t
            if k in ("GEOGCS", "BASEGEOGCRS", "BASEGEODCRS", "GEODCRS", "CONVERSION", "DATUM") and not top:
                return
            if k in ("UNIT", "LENGTHUNIT") and len(a) >= 2 and isinstance(a[1], float):
                units.append((str(a[0]), float(a[1])))
            for x in a:
                if isinstance(x, tuple):
                    walk(x, False)

        walk(tree, True)
        return units[-1] if units else None
    return None


def epsg_of(wkt: str | None, geokeys=None) -> int | None:
    """EPSG code of the CRS itself: an AUTHORITY/ID directly inside the outermost WKT node (inner
    ones name the datum or a unit), else GeoTIFF key 3072 (projected) or 2048 (geographic)."""
    if wkt:
        try:
            _, args = wkt_tree(wkt)
        except (IndexError, ValueError):
            args = []
        for a in args:
            if isinstance(a, tuple) and a[0] in ("AUTHORITY", "ID") and len(a[1]) >= 2 and a[1][0] == "EPSG":
                try:
                    return int(float(a[1][1]))
                except ValueError:
                    pass
    entries = geokey_entries(geokeys)
    for key in (3072, 2048):
        loc, value = entries.get(key, (1, 0))
        if loc == 0 and 0 < value < 32767:
            return int(value)
    return None


def crs_name(wkt: str | None) -> str | None:
    """The CRS's own name (the outermost WKT node's first string), or the first line of the WKT."""
    if not wkt:
        return None
    try:
        _, args = wkt_tree(wkt)
        if args and isinstance(args[0], str):
            return args[0]
    except (IndexError, ValueError):
        pass
    return wkt.strip().splitlines()[0][:80]
