"""Published experiments regenerated through the service, one module each."""
