"""seasnake learner."""
