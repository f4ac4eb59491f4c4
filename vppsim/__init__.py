"""vppsim — DEM simulation of Vacuum Packed Particle dampers."""

__version__ = "0.1.0"
