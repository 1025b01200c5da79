"""haul: human activity unified learning.

Learn action labels and motion trajectories from 3D human skeleton data with one shared
GMM representation, and perform the motion on a humanoid robot.
"""
__version__ = "0.1.0"
