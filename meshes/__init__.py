"""Mesh builders driven by the scene: surfaces in micrometres for OpenFOAM's meshers."""
