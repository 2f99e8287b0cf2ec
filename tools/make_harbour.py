"""Author cases/harbour.geojson: a harbour modelled on Busan North Port (regenerate with this).

Local frame: x = east, y = north, metres, origin at the harbour entrance (35.0890 N, 129.0450 E).
Feature properties: kind (land, breakwater, quay, pier, buoy, channel_lane, anchorage,
recreation_zone, region, destination, berth, bounds), height [m] for obstacles, name, and for
lanes the direction of travel (inbound: towards the harbour, heading north).
"""

import json
from pathlib import Path


def rect(e0, n0, e1, n1):
    return [[[e0, n0], [e1, n0], [e1, n1], [e0, n1], [e0, n0]]]


def circle(e, n, r, k=8):
    import math
    pts = [[round(e + r * math.sin(2 * math.pi * i / k), 2),
            round(n + r * math.cos(2 * math.pi * i / k), 2)] for i in range(k)]
    return [pts + [pts[0]]]


def feature(kind, geometry_type, coords, **props):
    return {"type": "Feature", "properties": {"kind": kind, **props},
            "geometry": {"type": geometry_type, "coordinates": coords}}


features = [
    feature("bounds", "Polygon", rect(-2000, -2000, 2000, 2500), name="map"),
    # city and the two sides of the basin (height: buildings and quay cranes)
    feature("land", "Polygon", rect(-2000, 1200, 2000, 2500), name="city", height=30.0),
    feature("land", "Polygon", rect(-2000, 400, -700, 1200), name="west_pier_land", height=20.0),
    feature("land", "Polygon", rect(700, 400, 2000, 1200), name="east_pier_land", height=20.0),
    feature("land", "Polygon", [[[-2000, 0], [-1900, 0], [-1900, 400], [-2000, 400],
                                 [-2000, 0]]], name="west_beach", height=3.0),
    # breakwaters leave a 300 m entrance
    feature("breakwater", "Polygon", rect(-700, 380, -150, 400), name="west_breakwater",
            height=8.0),
    feature("breakwater", "Polygon", rect(150, 380, 700, 400), name="east_breakwater",
            height=8.0),
    # quays and piers inside the basin
    feature("pier", "Polygon", rect(-450, 900, -400, 1200), name="pier_1", height=4.0),
    feature("pier", "Polygon", rect(200, 900, 250, 1200), name="pier_2", height=4.0),
    feature("quay", "Polygon", rect(-700, 1190, 700, 1200), name="north_quay", height=4.0),
    # channel marker buoys: low, below a ship's LiDAR
    *[feature("buoy", "Polygon", circle(e, n, 2.0), name=f"buoy_{i}", height=1.5)
      for i, (e, n) in enumerate([(-160, 0), (160, 0), (-160, -600), (160, -600),
                                  (-160, -1200), (160, -1200)])],
    # two-way entrance channel: keep to starboard
    feature("channel_lane", "Polygon", rect(0, -1500, 150, 380), name="inbound_lane",
            direction="inbound", heading_deg=0.0),
    feature("channel_lane", "Polygon", rect(-150, -1500, 0, 380), name="outbound_lane",
            direction="outbound", heading_deg=180.0),
    feature("anchorage", "Polygon", rect(-1500, -1300, -800, -700), name="anchorage"),
    # the open water outside the breakwaters (where random traffic is drawn)
    feature("region", "Polygon", rect(-1800, -1700, 1800, 350), name="outer_harbour"),
    # open water on either side of the channel, clear of buoys, lanes and the recreation zone:
    # where encounters of ships crossing the roads are placed (cases/encounters/roads_*.toml)
    feature("region", "Polygon", rect(-1750, -1650, -250, -150), name="west_roads"),
    feature("region", "Polygon", rect(250, -1650, 1750, 300), name="east_roads"),
    feature("recreation_zone", "Polygon", rect(-1850, 0, -1000, 360), name="recreation_zone"),
    # where ships go
    feature("destination", "Point", [0.0, -1800.0], name="offshore_south"),
    feature("destination", "Point", [-1200.0, -1800.0], name="offshore_southwest"),
    feature("destination", "Point", [1200.0, -1800.0], name="offshore_southeast"),
    feature("berth", "Point", [-300.0, 1050.0], name="berth_1"),
    feature("berth", "Point", [350.0, 1050.0], name="berth_2"),
    feature("berth", "Point", [-550.0, 1050.0], name="berth_3"),
    feature("berth", "Point", [550.0, 1050.0], name="berth_4"),
    feature("berth", "Point", [50.0, 1050.0], name="berth_5"),
]

collection = {
    "type": "FeatureCollection",
    "name": "busan_north_port_like",
    "properties": {"frame": "local metres, x east, y north", "origin_lat": 35.0890,
                   "origin_lon": 129.0450,
                   "note": "modelled on Busan North Port; geometry simplified"},
    "features": features,
}

if __name__ == "__main__":
    out = Path(__file__).resolve().parent.parent / "cases" / "harbour.geojson"
    out.write_text(json.dumps(collection, indent=1) + "\n")
    print(out)
