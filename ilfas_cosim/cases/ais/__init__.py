"""Traffic from AIS: position reports decoded, cleaned into tracks and written as a case.

Input is what maritime researchers have on disk:

- **NMEA 0183** ``!AIVDM`` / ``!AIVDO`` sentences, decoded with ``pyais`` (multi-sentence
  messages assembled). A sentence's time is its tag block's ``c:`` (Unix seconds, as
  receivers and AIS services write it: ``\\c:1700000000*5C\\!AIVDM,...``), or a Unix or ISO
  8601 time before the sentence on its line. Position reports are types 1-3 (class A), 18
  and 19 (class B); ship type and length come from types 5, 19 and 24.
- **CSV** as national AIS services export it, one report per row, with a header naming
  ``MMSI``, a time (``time``, ``BaseDateTime``, ``timestamp``: ISO 8601 or Unix seconds),
  ``lat``/``LAT``, ``lon``/``LON``, ``SOG`` [kn], ``COG`` [deg], optional ``heading``,
  ``ship type`` / ``VesselType`` and ``length``.

Each ship's reports become a track (:func:`tracks`): sorted by time, duplicates dropped,
a report that would need more than ``MAX_JUMP_SPEED`` to reach from the one before dropped
as an outlier, and the track cut at the first gap longer than ``gap``. Positions go into the
map's local frame (the inverse of :meth:`.Harbour.to_wgs84`). :func:`write_case` makes one
case ship per track that follows it: waypoints every ``resample`` seconds with the speed
sailed between them, starting when the ship first reported.

Whatever is skipped is counted by reason (:class:`Skipped`), never silently.

The package: ``reports`` (reading NMEA and CSV), ``tracks`` (cleaning, the map's frame),
``case`` (the case file written, ``import_ais``), ``nmea`` (simulated traffic as AIS,
for the round trip's test and benchmark).
"""


from .case import Imported, import_ais, write_case
from .nmea import encode_nmea
from .reports import Report, Skipped, Static, read_ais, time_of
from .tracks import Track, from_local, to_local, tracks

__all__ = ["Imported", "Report", "Skipped", "Static", "Track", "encode_nmea", "from_local",
           "import_ais", "read_ais", "time_of", "to_local", "tracks", "write_case"]
