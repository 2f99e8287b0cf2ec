"""Write cases/ais/inward_2.nmea: the project's own scripted inward_2 traffic as AIS.

The three ships of ``inward_2`` (the own ship on the scripted pilot, a ferry and a trawler
coming in) are sailed once, then written as NMEA 0183 ``!AIVDM`` sentences: a type 5 ship
datum per ship and type 1 position reports every 10 s, each with a tag block holding its
Unix time (from 2023-11-14 22:13:20 UTC). MMSIs are 200000001 (own), 200000002, 200000003.
It is the sample for ``ilfas-cosim cases from-ais`` in the docs and tests:

    ilfas-cosim cases from-ais cases/ais/inward_2.nmea --map cases/harbour.geojson \\
        --own 200000001 --out cases/ais/inward_2_ais.toml
"""

from pathlib import Path

from ilfas_cosim.bench.ais import EPOCH, sail
from ilfas_cosim.cases.ais import encode_nmea
from ilfas_cosim.config import load_config

config = load_config(overrides={"simulation": {"max_time": 900.0}})
run = sail("inward_2", config)
lines = encode_nmea(run["harbour"], run["ids"], run["presets"], run["lengths"], run["time"],
                    run["states"], EPOCH)
out = Path(__file__).resolve().parent.parent / "cases" / "ais" / "inward_2.nmea"
out.parent.mkdir(exist_ok=True)
out.write_text("\n".join(lines) + "\n")
print(f"{out}: {len(lines)} sentences, ships {', '.join(run['ids'])}")
