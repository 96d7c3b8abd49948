"""Baselines trained on the same stores: DP3-style and EquiBot-style diffusion policies."""
