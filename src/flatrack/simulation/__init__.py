"""flatrack.simulation."""
