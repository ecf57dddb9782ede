"""Mission: moving objects, sensors, communication and the coupled fleet loop."""
