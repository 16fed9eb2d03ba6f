"""VFI layer: distance functions, environment primitives, first/second-order VFI rows."""

from wbcvfi.vfi.types import DistanceTerms, concatenate

__all__ = ["DistanceTerms", "concatenate"]
