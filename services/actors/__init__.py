"""seasnake actors."""
