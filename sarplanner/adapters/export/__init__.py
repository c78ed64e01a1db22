"""Outputs for the GIS and GCS tools people use, from a simulated (or flown) search.

- ``tracks``: the flown tracks and the planned next segment as KML (simplekml) and GeoJSON;
- ``rasters``: the final PDF and the probability-of-detection map as GeoTIFF in the datum's UTM
  zone (rasterio), which QGIS opens;
- ``qgc_plan``: per vehicle, a QGroundControl ``.plan`` with the mission's geofence (else the mission
  area) as an inclusion polygon and its no-fly zones as exclusion polygons, the rally points and the
  planned next segment as waypoints.

``export_all`` writes them all into one folder and returns the paths by name.
"""

from __future__ import annotations

from pathlib import Path

from sarplanner.adapters.export.qgc_plan import write_plans
from sarplanner.adapters.export.rasters import write_pdf_tiff, write_pod_tiff
from sarplanner.adapters.export.segments import planned_next_segment
from sarplanner.adapters.export.tracks import write_geojson, write_kml


def export_all(mission, result, out_dir: str | Path, *, next_steps: int = 20) -> dict[str, str]:
    """Every export of a search result into ``out_dir`` (created); returns {name: path}."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    planned = planned_next_segment(mission, result, steps=next_steps)
    paths = {
        "kml": write_kml(out / f"{mission.name}-tracks.kml", mission, result.trajectories, planned),
        "geojson": write_geojson(out / f"{mission.name}-tracks.geojson", mission, result.trajectories, planned),
        "pdf_tiff": write_pdf_tiff(out / f"{mission.name}-pdf.tif", mission, result.final_belief),
        "pod_tiff": write_pod_tiff(out / f"{mission.name}-pod.tif", mission, result.trajectories),
    }
    for name, path in write_plans(out, mission, planned).items():
        paths[f"plan:{name}"] = path
    return {k: str(v) for k, v in paths.items()}
