"""The plant: parameters, dynamics (8), friction, end stops and the trigonometry it uses."""
