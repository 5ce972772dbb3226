"""flatrack.io."""
