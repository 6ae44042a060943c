"""sapgo — simultaneous adjustment of photogrammetric and geodetic observations
with honest accuracy analysis (after K. W. Wong, 1974–75)."""

__version__ = "0.1.0"
