"""seasnake replay."""
