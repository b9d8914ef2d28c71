"""opnav: optical-navigation geometry, limb extraction, measurements, simulator and MCAP dataset format."""

__version__ = "0.1.0"
