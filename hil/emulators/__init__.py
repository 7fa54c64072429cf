"""Emulators of the vehicles' hardware at the far end of each link."""
