"""Every episode to MCAP: the lean writer, topic schemas and encodings, the recorder (an
observer of the simulation) and the reader used by replay and offline training."""
