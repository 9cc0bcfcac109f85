"""vecomp core: machine model, volumetric error, relevance and optimized compensation."""

__version__ = "0.1.0"
