"""sarplanner: coordinated decentralised Bayesian search (Bourgault, Furukawa, Durrant-Whyte)."""

__version__ = "0.1.0"
