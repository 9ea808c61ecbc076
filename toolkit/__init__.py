"""The rover toolkit: evolve NEAT controllers in simulation, compile them to firmware, prove equivalence."""

__version__ = "0.1.0"
