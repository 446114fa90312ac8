"""trailnav: autonomous MAV trail navigation with deep networks.

A Python re-implementation of Smolyanskiy et al., "Toward Low-Flying Autonomous MAV Trail Navigation
using Deep Neural Networks for Environmental Awareness" (IROS 2017) and NVIDIA's redtail.
See ../shared/DESIGN.md (in the development checkout) for the module map.
"""

__version__ = "0.1.0"
