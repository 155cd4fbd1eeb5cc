"""The vehicle: model, road, sensors, actuators (pure, float, numpy) and the plant node."""
