"""lettuce_harvester: MPC row following for an on-off tracked lettuce harvester."""

__version__ = "0.1.0"
