"""sb3_convection: deep reinforcement learning control of buoyancy-driven convection."""

from sb3_convection.version import __version__

__all__ = ["__version__"]
