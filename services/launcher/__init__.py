"""seasnake launcher."""
