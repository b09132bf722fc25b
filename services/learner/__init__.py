"""The learner service: applies A3C gradients from the bus to the global network."""
