"""Flight layer: JSBSim aircraft, the autopilot holding the Fig. 1 setpoints, vehicles, weather and mismatch."""
