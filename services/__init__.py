"""The three roles of a training session (learner, actors, replay) and the local launcher."""
