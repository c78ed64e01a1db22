"""An operator's report as plain fields (the JSON summary, the journal) and back."""

from __future__ import annotations

from sarplanner.core.reports import ClearedArea, Datum, Report, Sighting


def report_kind(report: Report) -> str:
    return {Sighting: "sighting", ClearedArea: "cleared", Datum: "datum"}[type(report)]


def report_fields(report: Report) -> dict:
    if isinstance(report, ClearedArea):
        return {"vertices_east_north_m": [list(v) for v in report.vertices_east_north_m], "pod": report.pod}
    if isinstance(report, Sighting):
        return {"east_m": report.east_m, "north_m": report.north_m, "sigma_m": report.sigma_m,
                "reliability": report.reliability}
    return {"east_m": report.east_m, "north_m": report.north_m, "sigma_m": report.sigma_m, "weight": report.weight}


def report_from_fields(kind: str, fields: dict) -> Report:
    """The report ``report_kind`` and ``report_fields`` describe (the journal's records); ValueError if none."""
    if kind == "cleared":
        vertices = tuple((float(e), float(n)) for e, n in fields["vertices_east_north_m"])
        return ClearedArea(vertices_east_north_m=vertices, pod=fields["pod"])
    if kind == "sighting":
        return Sighting(east_m=fields["east_m"], north_m=fields["north_m"], sigma_m=fields["sigma_m"],
                        reliability=fields["reliability"])
    if kind == "datum":
        return Datum(east_m=fields["east_m"], north_m=fields["north_m"], sigma_m=fields["sigma_m"],
                     weight=fields["weight"])
    raise ValueError(f"unknown report kind {kind!r}")
