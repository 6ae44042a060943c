"""SAPGO-A: simultaneous adjustment of photogrammetric and geodetic observations
(Wong 1974, §2.2, §3.1), with complete error analysis.

:func:`adjust` takes a :class:`BlockInput` (SI units) and returns a
:class:`BundleResult`: adjusted exterior orientation and ground coordinates
with their σ, error ellipsoids, check-point true errors, and Wong's test by
station and point. A block whose normal equations are singular raises
:class:`sapgo.errors.DatumError`, naming the free datum directions; a block
that is nearly singular (hinged strips, a point on a line of sight) is named
by :func:`weak_geometry` and fails the verdict's geometry rung.
"""

from ._adjust import (BundleResult, adjust, compress_ids, error_ellipsoids, intersect, linear_intersection,
                      ray_directions)
from ._datum import GENERATORS, free_similarities, similarity_generators
from ._weak import weak_geometry
from ._input import (ANGLE_KINDS, EO_COMPONENTS, IO_COMPONENTS, SURFACE_KINDS, AttitudePriors, BlockInput, Camera,
                     ImageObservations, Photo, Point, Ranges, StationPriors, SurfaceObservations)

__all__ = ["ANGLE_KINDS", "AttitudePriors", "BlockInput", "BundleResult", "Camera", "EO_COMPONENTS", "GENERATORS",
           "IO_COMPONENTS", "ImageObservations", "Photo", "Point", "Ranges", "SURFACE_KINDS", "StationPriors",
           "SurfaceObservations", "adjust",
           "compress_ids", "error_ellipsoids", "free_similarities", "intersect", "linear_intersection",
           "ray_directions", "similarity_generators", "weak_geometry"]
