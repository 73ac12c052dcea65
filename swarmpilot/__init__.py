"""swarmpilot: formations of multirotors led by a migrating virtual leader (Saska et al.)."""

__version__ = "0.1.0"
