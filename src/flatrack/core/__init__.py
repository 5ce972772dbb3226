"""flatrack.core."""
