"""Methods that detect planes without the network, measured by the same protocol."""

from symlit.baselines.geometric import GeometricConfig, detect_planes

__all__ = ["GeometricConfig", "detect_planes"]
