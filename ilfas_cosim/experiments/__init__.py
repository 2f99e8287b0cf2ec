"""Experiments: the paper's section 4, end to end on this platform (``experiment``)."""
