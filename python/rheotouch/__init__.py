"""rheotouch from Python: scenes, simulations, the paper's experiment, identification.

Units are SI throughout (m, kg, s, N). See docs/python.md.
"""

from ._rheotouch import Scene, Simulation, identify, run, synth

__all__ = ["Scene", "Simulation", "identify", "run", "synth"]
