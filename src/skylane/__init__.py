"""skylane: joint transport and communication control of cellular-connected UAVs on an aerial highway."""

__version__ = "0.1.0"
