"""THREED: weighted 3D conformal transformation with complete error analysis
(Wong 1974, §4): absolute orientation, simulation, surface orientation."""

from ._simulate import ThreedSimulation, simulate
from ._surface import SurfaceOrientation, surface_orientation
from ._transform import PARAMETERS, ParameterSpec, ThreedResult, inverse_transformation, threed, transformation_model

__all__ = ["PARAMETERS", "ParameterSpec", "SurfaceOrientation", "ThreedResult", "ThreedSimulation",
           "inverse_transformation", "simulate", "surface_orientation", "threed", "transformation_model"]
