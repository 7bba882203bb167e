"""Simulated active stereo: the IR pair matched into sensor depth."""
