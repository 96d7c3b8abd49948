"""DP3-style baseline (Ze et al. 2024): MLP point encoder on the scene cloud, dense actions."""
