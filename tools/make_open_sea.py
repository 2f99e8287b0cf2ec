"""Author cases/open_sea.geojson: open water with no structures, for encounter benchmarks.

10 km square (x = east, y = north, metres, origin at its centre, 34.90 N 129.20 E, off the
harbour chart's coast): room for two ships meeting from 2 nm apart at harbour speeds, with
their routes on before and after. One ``region`` covers it, so random traffic can be drawn
in it by name (``area = "open_sea"``).
"""

import json
from pathlib import Path

HALF = 5000.0


def rect(e0, n0, e1, n1):
    return [[[e0, n0], [e1, n0], [e1, n1], [e0, n1], [e0, n0]]]


def feature(kind, geometry_type, coords, **props):
    return {"type": "Feature", "properties": {"kind": kind, **props},
            "geometry": {"type": geometry_type, "coordinates": coords}}


collection = {
    "type": "FeatureCollection",
    "name": "open_sea",
    "properties": {"frame": "local metres, x east, y north", "origin_lat": 34.90,
                   "origin_lon": 129.20, "note": "no land, no structures, no lanes"},
    "features": [
        feature("bounds", "Polygon", rect(-HALF, -HALF, HALF, HALF), name="map"),
        feature("region", "Polygon", rect(-HALF + 200, -HALF + 200, HALF - 200, HALF - 200),
                name="open_sea"),
        *[feature("destination", "Point", [e, n], name=name)
          for name, (e, n) in {"north": (0.0, 4000.0), "south": (0.0, -4000.0),
                               "east": (4000.0, 0.0), "west": (-4000.0, 0.0)}.items()],
    ],
}

if __name__ == "__main__":
    out = Path(__file__).resolve().parent.parent / "cases" / "open_sea.geojson"
    out.write_text(json.dumps(collection, indent=1) + "\n")
    print(out)
