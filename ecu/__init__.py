"""The controller: classifier, estimator, control law (pure, integer), float reference, ECU node."""
