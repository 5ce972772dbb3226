"""flatrack.apps."""
