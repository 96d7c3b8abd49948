"""EquiBot-style baseline (Yang et al. 2024): SIM(3)-equivariant encoder on the scene cloud, paired
dual-arm actions."""
