"""Behaviour super-layer: blind controllers, trajectory datasets, the trajectory VAE."""
