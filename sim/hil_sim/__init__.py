"""YOR hardware-in-the-loop simulator: plant models, emulated devices and scenarios."""
