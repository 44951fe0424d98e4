"""Studies built on simulation: the sweep, the tuner, pretraining, the reproduction, its
claims and the readings study."""
