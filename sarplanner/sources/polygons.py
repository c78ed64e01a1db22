"""Probability areas: polygons, each holding a weight of the probability spread uniformly over
it (IAMSAR's scenario-weighted areas), from a GeoJSON file (RFC 7946: WGS-84 lon/lat) or written
in the mission (east/north metres or lat/lon degrees).

A feature's weight is ``properties.weight`` (default 1); weights are relative. A cell gets each
polygon's weight times the part of the cell inside it (sampled on ``samples`` x ``samples``
points per cell) over the polygon's area; overlapping areas add up.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

from sarplanner.core.belief import Belief
from sarplanner.sources.base import SourceContext, SourceError, belief_from_density

MAX_FEATURES = 10_000
MAX_VERTICES = 1_000_000
CRS84 = {"urn:ogc:def:crs:OGC:1.3:CRS84", "urn:ogc:def:crs:OGC::CRS84", "EPSG:4326", "urn:ogc:def:crs:EPSG::4326"}


def _number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _ring(raw, key: str, counter: list[int]) -> list[tuple[float, float]]:
    if not isinstance(raw, list) or len(raw) < 3:
        raise SourceError("a polygon ring needs at least 3 positions", key=key)
    counter[0] += len(raw)
    if counter[0] > MAX_VERTICES:
        raise SourceError(f"more than {MAX_VERTICES} vertices", key=key)
    out = []
    for i, p in enumerate(raw):
        if not isinstance(p, list) or len(p) < 2 or not all(_number(v) for v in p[:3]):
            raise SourceError(f"position {i} must be a list of finite numbers, got {p!r}"[:200], key=key)
        out.append((float(p[0]), float(p[1])))
    return out


def area_ring(a: dict, key: str, ctx: SourceContext, counter: list[int] | None = None) -> list[tuple[float, float]]:
    """The ring of a polygon table written in the mission: ``vertices_east_north_m`` ([[east, north],
    ...] metres) or ``vertices_lat_lon_deg`` ([[lat, lon], ...]), in the local frame; the prior's areas
    and the geofence read their polygons with it. ``counter`` bounds the vertices over several rings."""
    counter = [0] if counter is None else counter
    if ("vertices_east_north_m" in a) == ("vertices_lat_lon_deg" in a):
        raise SourceError("give either vertices_east_north_m or vertices_lat_lon_deg", key=key)
    if "vertices_east_north_m" in a:
        return _ring(a["vertices_east_north_m"], f"{key}.vertices_east_north_m", counter)
    ll = _ring(a["vertices_lat_lon_deg"], f"{key}.vertices_lat_lon_deg", counter)
    return PolygonsPrior._lonlat_to_local(ctx, [(lo, la) for la, lo in ll], "", f"{key}.vertices_lat_lon_deg")


@dataclass(frozen=True, slots=True, kw_only=True)
class PolygonsPrior:
    """``path`` to a GeoJSON file, or ``areas``: tables of ``weight`` and ``vertices_east_north_m``
    or ``vertices_lat_lon_deg``."""

    path: str | None = None
    areas: list | None = None
    samples: int = 3

    def prior(self, ctx: SourceContext) -> Belief:
        if (self.path is None) == (self.areas is None):
            raise SourceError("give either path (a GeoJSON file) or areas", key="path")
        if not 1 <= self.samples <= 8:
            raise SourceError(f"must be 1 to 8, got {self.samples}", key="samples")
        shapes = self._from_geojson(ctx) if self.path is not None else self._from_areas(ctx)
        return self._rasterise(ctx, shapes)

    # -- reading ----------------------------------------------------------------------------
    def _from_geojson(self, ctx: SourceContext) -> list[tuple[float, object, str]]:
        if self.path is None:
            raise SourceError("no GeoJSON file given", key="path")
        p = ctx.path(self.path)
        try:
            doc = json.loads(p.read_text(encoding="utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
            raise SourceError(f"{p} is not GeoJSON: {type(exc).__name__} {exc}"[:300], key="path") from None
        if not isinstance(doc, dict):
            raise SourceError(f"{p}: a GeoJSON document is an object", key="path")
        crs = doc.get("crs")
        if crs is not None:  # RFC 7946 dropped "crs"; old files may carry one: it must be lon/lat WGS-84
            name = crs.get("properties", {}).get("name") if isinstance(crs, dict) else None
            if name not in CRS84:
                raise SourceError(f"{p}: coordinates must be WGS-84 lon/lat (RFC 7946), the file says "
                                  f"crs {name!r}", key="path")
        if doc.get("type") == "FeatureCollection":
            feats = doc.get("features")
        elif doc.get("type") == "Feature":
            feats = [doc]
        else:
            raise SourceError(f"{p}: expected a FeatureCollection or a Feature, got type {doc.get('type')!r}",
                              key="path")
        if not isinstance(feats, list) or not 1 <= len(feats) <= MAX_FEATURES:
            raise SourceError(f"{p}: expected 1 to {MAX_FEATURES} features", key="path")
        counter = [0]
        shapes = []
        for i, f in enumerate(feats):
            where = f"features[{i}]"
            if not isinstance(f, dict) or not isinstance(f.get("geometry"), dict):
                raise SourceError(f"{p}: {where} has no geometry", key="path")
            props = f.get("properties") or {}
            weight = props.get("weight", 1.0) if isinstance(props, dict) else 1.0
            if not _number(weight) or weight <= 0:
                raise SourceError(f"{p}: {where}.properties.weight must be a number > 0, got {weight!r}",
                                  key="path")
            geom = f["geometry"]
            if geom.get("type") == "Polygon":
                polys = [geom.get("coordinates")]
            elif geom.get("type") == "MultiPolygon":
                polys = geom.get("coordinates")
                if not isinstance(polys, list):
                    raise SourceError(f"{p}: {where}: MultiPolygon coordinates must be a list", key="path")
            else:
                raise SourceError(f"{p}: {where}: only Polygon and MultiPolygon areas, got {geom.get('type')!r}",
                                  key="path")
            parts = []
            for poly in polys:
                if not isinstance(poly, list) or not poly:
                    raise SourceError(f"{p}: {where}: a polygon is a list of rings", key="path")
                rings = [_ring(r, "path", counter) for r in poly]
                parts.append([self._lonlat_to_local(ctx, r, f"{p}: {where}", "path") for r in rings])
            shapes.append((float(weight), parts, f"{p}: {where}"))
        return [(w, self._shape(parts, where), where) for w, parts, where in shapes]

    def _from_areas(self, ctx: SourceContext) -> list[tuple[float, object, str]]:
        if not isinstance(self.areas, list) or not 1 <= len(self.areas) <= MAX_FEATURES:
            raise SourceError(f"expected 1 to {MAX_FEATURES} tables [[prior.areas]]", key="areas")
        counter = [0]
        out = []
        for i, a in enumerate(self.areas):
            key = f"areas[{i}]"
            if not isinstance(a, dict):
                raise SourceError("expected a table", key=key)
            unknown = set(a) - {"weight", "vertices_east_north_m", "vertices_lat_lon_deg"}
            if unknown:
                raise SourceError(f"unknown key {sorted(unknown)[0]!r} (keys: weight, vertices_east_north_m, "
                                  "vertices_lat_lon_deg)", key=key)
            weight = a.get("weight", 1.0)
            if not _number(weight) or weight <= 0:
                raise SourceError(f"must be a number > 0, got {weight!r}", key=f"{key}.weight")
            ring = area_ring(a, key, ctx, counter)
            out.append((float(weight), self._shape([[ring]], key), key))
        return out

    @staticmethod
    def _lonlat_to_local(ctx: SourceContext, ring, where: str, key: str) -> list[tuple[float, float]]:
        a = np.asarray(ring, float)
        for lo, la in a:
            if not (-90 <= la <= 90 and -180 <= lo <= 180):
                raise SourceError(f"{where}: latitude/longitude out of range: ({la}, {lo})".lstrip(": "), key=key)
        e, n, _ = ctx.frame.to_local(a[:, 1], a[:, 0])
        return list(zip(e.tolist(), n.tolist(), strict=True))

    @staticmethod
    def _shape(parts, where: str):
        import shapely
        from shapely.geometry import MultiPolygon, Polygon

        geom = MultiPolygon([Polygon(rings[0], rings[1:]) for rings in parts])
        if not geom.is_valid:
            raise SourceError(f"{where}: invalid polygon ({shapely.is_valid_reason(geom)})", key="path")
        if geom.area <= 0:
            raise SourceError(f"{where}: the polygon has no area", key="path")
        return geom

    # -- the prior --------------------------------------------------------------------------
    def _rasterise(self, ctx: SourceContext, shapes) -> Belief:
        import shapely

        g = ctx.grid
        s = self.samples
        offsets = (np.arange(s) + 0.5) / s * g.cell_m
        d = np.zeros(g.shape)
        for weight, geom, _ in shapes:
            x0, y0, x1, y1 = geom.bounds
            c0, c1 = max(0, int((x0 - g.west_m) // g.cell_m)), min(g.nx, int((x1 - g.west_m) // g.cell_m) + 1)
            r0, r1 = max(0, int((y0 - g.south_m) // g.cell_m)), min(g.ny, int((y1 - g.south_m) // g.cell_m) + 1)
            if c0 >= c1 or r0 >= r1:
                continue
            xs = (g.west_m + np.arange(c0, c1) * g.cell_m)[:, None] + offsets[None, :]
            ys = (g.south_m + np.arange(r0, r1) * g.cell_m)[:, None] + offsets[None, :]
            X, Y = np.meshgrid(xs.ravel(), ys.ravel())
            inside = shapely.contains_xy(geom, X, Y).reshape(r1 - r0, s, c1 - c0, s).mean(axis=(1, 3))
            d[r0:r1, c0:c1] += weight * inside * g.cell_area_m2 / geom.area
        return belief_from_density(g, d, key="path" if self.path else "areas", what="the polygons")
