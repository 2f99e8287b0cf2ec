"""Traffic from AIS: NMEA and CSV decode into cleaned tracks on the map, a case file whose
ships follow them, and every kind of bad input counted by reason or refused in one line."""

import math

import numpy as np
import pytest
from pyais import encode_dict

from ilfas_cosim.cases.ais import from_local, read_ais, tracks
from ilfas_cosim.cases.files import load_case_file
from ilfas_cosim.cli import main
from ilfas_cosim.cosim.world import load_harbour
from ilfas_cosim.paths import project_root

SAMPLE = project_root() / "cases" / "ais" / "inward_2.nmea"
MAP = project_root() / "cases" / "harbour.geojson"


@pytest.fixture(scope="module")
def harbour():
    return load_harbour(MAP)


def test_the_shipped_sample_becomes_a_case_of_its_ships(harbour, tmp_path, capsys):
    reports, static, skipped = read_ais([SAMPLE])
    found = tracks(reports, harbour, skipped)
    assert [t.mmsi for t in found] == [200000001, 200000002, 200000003]
    assert not skipped.lines()  # a clean file: nothing skipped
    assert static[200000002].ship_type == 60 and static[200000003].ship_type == 30
    out = tmp_path / "imported.toml"
    assert main(["cases", "from-ais", str(SAMPLE), "--map", str(MAP), "--own", "200000001",
                 "--out", str(out)]) == 0
    cf = load_case_file(out, harbour)
    assert [c.vessel_name for c in cf.cases] == ["ferry", "fishing_boat"]  # by ship type
    first = found[1]
    start = cf.cases[0].start
    assert math.hypot(start[0] - first.pos[0, 0], start[1] - first.pos[0, 1]) < 1.0
    assert "sail it with 'ilfas-cosim run --case" in capsys.readouterr().out


def test_a_round_trip_keeps_the_ships_their_vessels_and_their_way():
    """Sailed, encoded, decoded, sailed again: the same ships retrace the tracks (the RMS
    itself, against its 10 m target, is `ilfas-cosim bench ais`)."""
    from ilfas_cosim.bench.ais import round_trip

    r = round_trip(max_time=300.0)
    first, again = r["presets"]
    assert again[1:] == first[1:]
    assert len(r["rms"]) == 2 and r["decisions"] > 40
    assert all(np.isfinite(v) and v < 50.0 for v in r["rms"].values())  # not lost at sea


def _line(d, time=1.7e9):
    body = f"c:{int(time)}"
    cs = 0
    for ch in body:
        cs ^= ord(ch)
    return [f"\\{body}*{cs:02X}\\{s}" for s in encode_dict(d, talker_id="AI",
                                                              sentence_type="VDM")]


def _report(mmsi, n, e, t, harbour, sog=5.0, cog=0.0):
    lat, lon = from_local(harbour, np.array([n, e]))
    return _line({"type": 1, "mmsi": mmsi, "lat": float(lat), "lon": float(lon),
                  "speed": sog, "course": cog}, 1.7e9 + t)


def test_bad_ais_is_counted_by_reason_and_the_rest_is_used(harbour, tmp_path, capsys):
    lines = []
    for k in range(6):  # the own ship and one neighbour, heading north in the roads
        lines += _report(200000001, -1500.0 + 30 * k, -600.0, 10 * k, harbour)
        lines += _report(200000002, -1500.0 + 30 * k, 600.0, 10 * k, harbour)
    good = lines[0]
    lines += [good[:30]]  # truncated
    lines += [good[:-2] + ("00" if not good.endswith("00") else "11")]  # wrong checksum
    lines += _line({"type": 4, "mmsi": 3}, 1.7e9)  # a base station: no ship at all
    lines += _report(200000003, 90000.0, 0.0, 0.0, harbour)  # far off the map
    lines += _report(200000003, 90030.0, 0.0, 10.0, harbour)
    lines += _report(200000004, -1400.0, 0.0, 0.0, harbour)  # one report only
    lines += _report(200000002, 500.0, 600.0, 55.0, harbour)  # a 2 km jump in 5 s
    lines += ["!AIVDM,1,1,,A,1000000000000000000000000000,0*00"]  # no time at all
    f = tmp_path / "bad.nmea"
    f.write_text("\n".join(lines) + "\n")
    out = tmp_path / "case.toml"
    assert main(["cases", "from-ais", str(f), "--map", str(MAP), "--own", "200000001",
                 "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    for words in ("truncated or malformed sentences", "wrong checksum",
                  "messages of type 4", "reports off the map or on land",
                  "ships with fewer than two reports on the map", "outlier reports"):
        assert words in printed, words
    assert printed.count("skipped") >= 6
    assert len(load_case_file(out, harbour).cases) == 1


@pytest.mark.parametrize("content, args, words", [
    ("", ["--own", "1"], "is empty"),
    (None, ["--own", "1"], "--own 1: no track of that MMSI"),
    ("not ais at all\n", ["--own-start", "0,0,0", "--own-goal", "100,0"],
     "the CSV has no column for"),
    (None, ["--own", "200000001"], "no neighbour track is left"),  # one ship only
    (None, [], "name the autonomous ship"),
    (None, ["--own", "200000001", "--window", "tomorrow"], "--window tomorrow"),
])
def test_unusable_ais_is_one_line(harbour, tmp_path, capsys, content, args, words):
    f = tmp_path / "in.nmea"
    if content is None:
        content = "\n".join(sum((_report(200000001, -1500.0 + 30 * k, -600.0, 10 * k,
                                         harbour) for k in range(4)), [])) + "\n"
    f.write_text(content)
    assert main(["cases", "from-ais", str(f), "--map", str(MAP), "--out",
                 str(tmp_path / "c.toml"), *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err
    assert not (tmp_path / "c.toml").exists()


def test_a_csv_export_reads_as_its_nmea_does(harbour, tmp_path):
    reports, static, skipped = read_ais([SAMPLE])
    rows = ["MMSI,BaseDateTime,LAT,LON,SOG,COG,Heading,VesselType,Length"]
    from datetime import datetime, timezone

    for r in reports:
        t = datetime.fromtimestamp(r.time, timezone.utc).isoformat()
        s = static.get(r.mmsi)
        rows.append(f"{r.mmsi},{t},{r.lat:.7f},{r.lon:.7f},{r.sog / 0.514444:.1f},"
                    f"{math.degrees(r.cog):.1f},0,{s.ship_type},{s.length}")
    f = tmp_path / "export.csv"
    f.write_text("\n".join(rows) + "\n")
    again, static2, skipped2 = read_ais([f])
    a, b = tracks(reports, harbour, skipped), tracks(again, harbour, skipped2)
    assert [t.mmsi for t in a] == [t.mmsi for t in b]
    for x, y in zip(a, b):
        assert np.abs(x.pos - y.pos).max() < 0.5 and np.abs(x.sog - y.sog).max() < 0.1
    assert static2[200000002].ship_type == 60


def test_replay_draws_an_ais_cases_recorded_tracks_beneath_the_sailed_ones():
    from types import SimpleNamespace

    from ilfas_cosim.replay import recorded_tracks

    text = (project_root() / "cases" / "ais" / "inward_2_ais.toml").read_bytes()
    tracks_ = recorded_tracks(SimpleNamespace(attachments={"case.toml": text}))
    assert list(tracks_) == ["ais_200000002_1", "ais_200000003_1"]
    assert all(t.shape[1] == 2 and len(t) > 10 for t in tracks_.values())
    other = (project_root() / "cases" / "inward_2.toml").read_bytes()
    assert recorded_tracks(SimpleNamespace(attachments={"case.toml": other})) == {}
