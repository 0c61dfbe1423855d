"""Read chart files into features in WGS84: S-57 ENC cells and vector land / depth data.

GDAL's S-57 driver (through pyogrio) decodes the ISO 8211 records, builds the geometry from
the topology and applies the cell's updates (``UPDATES=APPLY``: ``.001``, ``.002``... beside
the ``.000``); pyproj reprojects vector files that are not in WGS84.  What each S-57 object
class becomes is in ``docs/charts.md`` and in :data:`S57_TREATMENT`.
"""

from __future__ import annotations

import hashlib
import math
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from asv_autonomy.world.charts.spec import ChartError, SourceSpec, require_chart_libs

S57_OPEN = {"UPDATES": "APPLY", "SPLIT_MULTIPOINT": "OFF", "RETURN_PRIMITIVES": "OFF",
            "LNAM_REFS": "OFF"}

# S-57 object class -> what the planner makes of it (docs/charts.md has the reasons).
S57_TREATMENT = {
    "LNDARE": "land",
    "SLCONS": "land",           # shoreline construction: pier, breakwater, sea wall, ramp
    "PONTON": "land", "HULKES": "land", "FLODOC": "land", "CAUSWY": "land", "DAMCON": "land", "GATCON": "land",
    "PILPNT": "land", "MORFAC": "land", "OFSPLF": "land", "PYLONS": "land", "DRYDOC": "land",
    "COALNE": "coastline",      # barrier line: the land's edge is never crossed, even between polygons
    "DEPARE": "depth",          # DRVAL1: the shoalest depth of the area
    "DRGARE": "depth",          # dredged area: DRVAL1, the depth it is dredged to
    "UNSARE": "unknown",        # unsurveyed: no depth, not navigable
    "DEPCNT": "contour",        # VALDCO: depth along the line, where shoaler than the area's
    "SOUNDG": "sounding",       # spot depths: shoaler soundings lower the cell they are in
    "OBSTRN": "hazard", "WRECKS": "hazard", "UWTROC": "hazard",   # VALSOU / WATLEV
    "M_COVR": "coverage",       # CATCOV 1: data here; 2: no data
}

VECTOR_SUFFIXES = (".geojson", ".json", ".gpkg", ".shp", ".fgb", ".sqlite", ".kml", ".gml")
DEPTH_FIELDS = ("drval1", "depth_m", "depth", "valdco", "valsou", "elevation_m")
LAND_LAYERS = {"lndare", "land", "land_polygons", "coastline", "coalne", "simplified_land_polygons"}


@dataclass(frozen=True)
class Hazard:
    geometry: object            # shapely, WGS84
    depth_m: float              # nan: dangerous, depth unknown or dries -> not navigable
    what: str                   # "WRECKS", "OBSTRN", ...


@dataclass(frozen=True, eq=False)
class SourceFeatures:
    """One file's features in WGS84 (lon, lat): what the rasteriser needs, nothing more."""

    label: str                          # file name, for messages
    kind: str                           # "enc" | "vector"
    scale: int                          # 1:N used to rank overlapping sources (smaller N wins)
    description: str                    # "US4MD81M.000: ENC 1:80000, edition 31 update 3 (2025-09-23)"
    content_sha256: str
    coverage: object | None             # shapely polygon; None = the whole area
    land: list = field(default_factory=list)            # polygons, lines, points
    coastline: list = field(default_factory=list)       # lines
    depth_areas: list = field(default_factory=list)     # (polygon, depth_m); nan = unknown
    contours: list = field(default_factory=list)        # (line, depth_m)
    soundings: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))   # lon, lat, depth_m
    hazards: list = field(default_factory=list)         # Hazard
    default_depth_m: float | None = None                # water without a depth area (vector sources)
    intended_usage: int | None = None                   # ENC navigational purpose 1 (overview) .. 6 (berthing)


def _file_digest(paths: list[Path]) -> str:
    h = hashlib.sha256()
    for p in paths:
        h.update(p.name.encode())
        with open(p, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
    return h.hexdigest()


def enc_update_files(base: Path) -> list[Path]:
    """The cell's updates beside it, in order: ``X.001``, ``X.002``... (GDAL stops at a gap too)."""
    out = []
    for k in range(1, 1000):
        cands = [base.with_suffix(f".{k:03d}")]
        cands += [c for c in base.parent.glob(f"{base.stem}.{k:03d}") if c not in cands]
        hit = next((c for c in cands if c.exists()), None)
        if hit is None:
            break
        out.append(hit)
    return out


def expand_source(src: SourceSpec) -> list[tuple[str, str, SourceSpec, str]]:
    """(GDAL path, label, spec, content sha256) of every readable thing a source names:
    a zip of ENC cells gives one entry per cell inside it."""
    p = Path(src.path)
    if not p.exists():
        raise ChartError(f"{src.path}: no such chart file")
    if p.is_dir():
        cells = sorted(p.rglob("*.000"))
        if not cells:
            raise ChartError(f"{src.path}: a directory without S-57 cells (*.000) in it")
        return [e for c in cells for e in expand_source(SourceSpec(str(c), src.scale))]
    suffix = p.suffix.lower()
    if suffix == ".zip":
        try:
            with zipfile.ZipFile(p) as z:
                names = z.namelist()
        except (zipfile.BadZipFile, OSError) as exc:
            raise ChartError(f"{p.name}: not a readable zip file ({exc})") from None
        digest = _file_digest([p])
        cells = sorted(n for n in names if n.lower().endswith(".000"))
        vectors = sorted(n for n in names if n.lower().endswith(VECTOR_SUFFIXES))
        if not cells and not vectors:
            raise ChartError(f"{p.name}: the zip holds no S-57 cell (*.000) and no vector file")
        return [(f"/vsizip/{p.resolve()}/{n}", f"{p.name}:{Path(n).name}", src, f"{digest}:{n}")
                for n in cells + vectors]
    if suffix == ".000":
        return [(str(p), p.name, src, _file_digest([p, *enc_update_files(p)]))]
    if suffix == ".shp":
        sib = [q for q in (p.with_suffix(s) for s in (".shp", ".shx", ".dbf", ".prj", ".cpg")) if q.exists()]
        return [(str(p), p.name, src, _file_digest(sib))]
    return [(str(p), p.name, src, _file_digest([p]))]


def _read(gdal_path: str, label: str, layer: str | None = None, **kw):
    """pyogrio.raw.read with errors that name the file."""
    from pyogrio.errors import DataLayerError, DataSourceError
    from pyogrio.raw import read

    try:
        return read(gdal_path, layer=layer, **kw)
    except DataLayerError:
        return None
    except DataSourceError as exc:
        raise ChartError(f"{label}: cannot read: {str(exc).splitlines()[0]}") from None


def _geoms(wkb):
    import shapely

    g = shapely.from_wkb(wkb)
    return [x for x in g if x is not None and not x.is_empty]


def _column(meta, fields, name):
    names = [str(n).upper() for n in meta["fields"]]
    if name.upper() not in names:
        return None
    return fields[names.index(name.upper())]


def _num(v) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return math.nan
    return f if math.isfinite(f) else math.nan


def _enc_layer(gdal_path, label, layer, bbox):
    res = _read(gdal_path, label, layer, bbox=bbox, **S57_OPEN)
    if res is None:
        return [], None, None
    meta, _, geom, fields = res
    if geom is None or len(geom) == 0:
        return [], meta, fields
    import shapely

    g = shapely.from_wkb(geom)
    return g, meta, fields


def read_enc(gdal_path: str, label: str, spec: SourceSpec, digest: str, bbox=None) -> SourceFeatures:
    """One S-57 cell with its updates applied; ``bbox`` (lon_min, lat_min, lon_max, lat_max) filters."""
    require_chart_libs()
    import shapely
    from pyogrio import list_layers

    try:
        layers = {str(n) for n, _ in list_layers(gdal_path)}
    except Exception as exc:   # noqa: BLE001 - GDAL's error types vary by version; the message names the file
        raise ChartError(f"{label}: not a readable S-57 cell: {str(exc).splitlines()[0]}") from None
    if "DSID" not in layers:
        raise ChartError(f"{label}: not an S-57 cell (no DSID record); give a .000 cell, a .zip of cells or a "
                         f"vector file")
    res = _read(gdal_path, label, "DSID", read_geometry=False, **S57_OPEN)
    meta, _, _, fields = res

    def dsid(name, default=None):
        c = _column(meta, fields, name)
        return default if c is None or len(c) == 0 else c[0]

    scale = int(_num(dsid("DSPM_CSCL", 0)) or 0)
    duni = _num(dsid("DSPM_DUNI", 1))
    if not math.isnan(duni) and int(duni) != 1:
        raise ChartError(f"{label}: depth units code {int(duni)} (DSPM_DUNI): only metres (1) are supported, as the "
                         f"ENC product specification requires")
    edition = f"edition {dsid('DSID_EDTN', '?')} update {dsid('DSID_UPDN', '0')}"
    date = str(dsid("DSID_ISDT", "") or dsid("DSID_UADT", "") or "")
    if len(date) == 8:
        edition += f" ({date[:4]}-{date[4:6]}-{date[6:]})"
    usage = dsid("DSID_INTU")
    out = SourceFeatures(label, "enc", int(spec.scale or scale or 1_000_000),
                         f"{label}: ENC 1:{scale or '?'}, {edition}", digest, None,
                         intended_usage=None if usage is None or math.isnan(_num(usage)) else int(_num(usage)))

    cov_in, cov_out = [], []
    if "M_COVR" in layers:
        g, m, f = _enc_layer(gdal_path, label, "M_COVR", None)
        cat = _column(m, f, "CATCOV") if m is not None else None
        for i, x in enumerate(g):
            if x is None or x.is_empty or x.geom_type not in ("Polygon", "MultiPolygon"):
                continue
            (cov_out if cat is not None and _num(cat[i]) == 2 else cov_in).append(x)
    if cov_in:
        cov = shapely.union_all(cov_in)
        if cov_out:
            cov = cov.difference(shapely.union_all(cov_out))
        object.__setattr__(out, "coverage", cov)
    else:
        raise ChartError(f"{label}: the cell has no coverage (M_COVR with CATCOV 1): cannot tell where its data is")

    for layer, what in S57_TREATMENT.items():
        if layer not in layers or what == "coverage":
            continue
        g, m, f = _enc_layer(gdal_path, label, layer, bbox)
        if len(g) == 0:
            continue
        if what == "land":
            out.land.extend(x for x in g if x is not None and not x.is_empty)
        elif what == "coastline":
            out.coastline.extend(x for x in g if x is not None and not x.is_empty)
        elif what in ("depth", "unknown"):
            d1 = _column(m, f, "DRVAL1")
            for i, x in enumerate(g):
                if x is None or x.is_empty or x.geom_type not in ("Polygon", "MultiPolygon"):
                    continue
                out.depth_areas.append((x, math.nan if what == "unknown" or d1 is None else _num(d1[i])))
        elif what == "contour":
            v = _column(m, f, "VALDCO")
            for i, x in enumerate(g):
                d = math.nan if v is None else _num(v[i])
                if x is not None and not x.is_empty and not math.isnan(d):
                    out.contours.append((x, d))
        elif what == "sounding":
            pts = [shapely.get_coordinates(x, include_z=True) for x in g if x is not None and not x.is_empty]
            pts = [p for p in pts if p.shape[1] == 3]
            if pts:
                object.__setattr__(out, "soundings", np.concatenate([out.soundings, *pts]))
        elif what == "hazard":
            out.hazards.extend(_hazards(layer, g, m, f))
    return out


# WATLEV: 1 partly submerged at high water, 2 always dry, 3 always under water, 4 covers and
# uncovers, 5 awash, 6 subject to inundation, 7 floating.
_DRIES = {1, 2, 4, 5, 6, 7}


def _hazards(layer, g, m, f):
    valsou = _column(m, f, "VALSOU")
    watlev = _column(m, f, "WATLEV")
    catwrk = _column(m, f, "CATWRK")
    catobs = _column(m, f, "CATOBS")
    out = []
    for i, x in enumerate(g):
        if x is None or x.is_empty:
            continue
        d = math.nan if valsou is None else _num(valsou[i])
        wl = None if watlev is None else _num(watlev[i])
        if not math.isnan(d):
            out.append(Hazard(x, d, layer))
            continue
        if wl is not None and not math.isnan(wl) and int(wl) in _DRIES:
            out.append(Hazard(x, math.nan, layer))          # dries or floats: never navigable
            continue
        # Depth unknown and under water: dangerous, unless charted as safe to pass over.
        if layer == "WRECKS" and catwrk is not None and _num(catwrk[i]) == 1:
            continue                                         # non-dangerous wreck
        if layer == "OBSTRN" and catobs is not None and _num(catobs[i]) == 7:
            continue                                         # foul ground: safe for navigation
        out.append(Hazard(x, math.nan, layer))
    return out


def _to_wgs84(geoms, crs, label):
    """Reproject shapely geometries from ``crs`` to WGS84 lon/lat (pyproj)."""
    import shapely
    from pyproj import CRS, Transformer
    from pyproj.exceptions import CRSError, ProjError

    if crs is None:
        xy = np.concatenate([shapely.get_coordinates(g) for g in geoms]) if geoms else np.zeros((0, 2))
        if len(xy) and (np.abs(xy[:, 0]).max() > 180.0 or np.abs(xy[:, 1]).max() > 90.0):
            raise ChartError(f"{label}: no coordinate reference system, and the coordinates are not longitude / "
                             f"latitude degrees: add a .prj (shapefile) or save it with its CRS")
        return geoms
    try:
        src = CRS.from_user_input(crs)
        if src.equals(CRS.from_epsg(4326), ignore_axis_order=True):
            return geoms
        tr = Transformer.from_crs(src, CRS.from_epsg(4326), always_xy=True)
    except (CRSError, ProjError) as exc:
        raise ChartError(f"{label}: unsupported coordinate reference system {crs!r}: {exc}") from None

    def fn(xy):
        lon, lat = tr.transform(xy[:, 0], xy[:, 1], errcheck=False)
        return np.column_stack([lon, lat])

    out = [shapely.transform(g, fn) for g in geoms]
    bad = [g for g in out if not np.isfinite(shapely.get_coordinates(g)).all()]
    if bad:
        raise ChartError(f"{label}: {len(bad)} features could not be transformed from {crs} to WGS84")
    return out


def read_vector(gdal_path: str, label: str, spec: SourceSpec, digest: str, default_depth_m: float,
                bbox=None) -> SourceFeatures:
    """Land and depth polygons (and coastline lines, soundings) from a GeoJSON / GeoPackage /
    shapefile, any CRS pyproj knows.  A feature is a depth feature when it has a depth
    attribute (DRVAL1, depth_m, depth, VALDCO, VALSOU), land otherwise - or when its layer is
    named like land (LNDARE, land, land_polygons)."""
    require_chart_libs()
    import shapely
    from pyogrio import list_layers, read_info

    try:
        layers = [str(n) for n, _ in list_layers(gdal_path)]
    except Exception as exc:   # noqa: BLE001
        raise ChartError(f"{label}: not a readable vector file: {str(exc).splitlines()[0]}") from None
    if "DSID" in layers:
        return read_enc(gdal_path, label, spec, digest, bbox)
    out = SourceFeatures(label, "vector", int(spec.scale or 10_000_000), f"{label}: vector data"
                         + (f" 1:{spec.scale}" if spec.scale else ""), digest, None, default_depth_m=default_depth_m)
    n_used = 0
    for layer in layers:
        try:
            info = read_info(gdal_path, layer=layer)
        except Exception as exc:   # noqa: BLE001
            raise ChartError(f"{label}: layer {layer}: cannot read: {str(exc).splitlines()[0]}") from None
        crs = info.get("crs")
        tb = info.get("total_bounds")
        if crs is None and tb is not None and np.all(np.isfinite(tb)) and (
                max(abs(tb[0]), abs(tb[2])) > 180.0 or max(abs(tb[1]), abs(tb[3])) > 90.0):
            raise ChartError(f"{label}: no coordinate reference system, and the coordinates are not longitude / "
                             f"latitude degrees: add a .prj (shapefile) or save it with its CRS")
        lbbox = None
        if bbox is not None and crs is not None:
            lbbox = _bbox_in(crs, bbox, label)
        elif bbox is not None:
            lbbox = bbox
        res = _read(gdal_path, label, layer, bbox=lbbox)
        if res is None:
            continue
        meta, _, geom, fields = res
        if geom is None or len(geom) == 0:
            continue
        raw = shapely.from_wkb(geom)
        keep = [i for i, x in enumerate(raw) if x is not None and not x.is_empty]
        geoms = _to_wgs84([raw[i] for i in keep], crs, f"{label} (layer {layer})")
        depth_col = next((c for c in (_column(meta, fields, n) for n in DEPTH_FIELDS) if c is not None), None)
        land_layer = layer.lower() in LAND_LAYERS
        for x, i in zip(geoms, keep):
            d = math.nan if depth_col is None or land_layer else _num(depth_col[i])
            gt = x.geom_type
            if math.isnan(d):
                if gt in ("Polygon", "MultiPolygon"):
                    out.land.append(x)
                elif gt in ("LineString", "MultiLineString", "LinearRing"):
                    out.coastline.append(x)
                else:
                    continue
            elif gt in ("Polygon", "MultiPolygon"):
                out.depth_areas.append((x, d))
            elif gt in ("LineString", "MultiLineString"):
                out.contours.append((x, d))
            elif gt in ("Point", "MultiPoint"):
                xy = shapely.get_coordinates(x)
                object.__setattr__(out, "soundings",
                                   np.concatenate([out.soundings, np.column_stack([xy, np.full(len(xy), d)])]))
            n_used += 1
    if n_used == 0 and bbox is None:
        raise ChartError(f"{label}: no land or depth features in it (polygons of land, or polygons with a depth "
                         f"attribute: {', '.join(DEPTH_FIELDS)})")
    return out


def _bbox_in(crs, bbox, label):
    """The WGS84 bbox in the layer's CRS (for GDAL's spatial filter); None if it cannot be done."""
    from pyproj import CRS, Transformer
    from pyproj.exceptions import CRSError, ProjError

    try:
        src = CRS.from_user_input(crs)
        if src.equals(CRS.from_epsg(4326), ignore_axis_order=True):
            return bbox
        tr = Transformer.from_crs(CRS.from_epsg(4326), src, always_xy=True)
        x0, y0, x1, y1 = tr.transform_bounds(*bbox, densify_pts=21)
    except (CRSError, ProjError) as exc:
        raise ChartError(f"{label}: unsupported coordinate reference system {crs!r}: {exc}") from None
    if not all(np.isfinite([x0, y0, x1, y1])):
        return None
    return (x0, y0, x1, y1)


def read_source(entry, default_depth_m: float, bbox=None) -> SourceFeatures:
    gdal_path, label, spec, digest = entry
    if gdal_path.lower().endswith(".000"):
        return read_enc(gdal_path, label, spec, digest, bbox)
    return read_vector(gdal_path, label, spec, digest, default_depth_m, bbox)
