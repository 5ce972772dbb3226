"""flatrack.control."""
