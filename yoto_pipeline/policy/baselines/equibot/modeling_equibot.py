"""EquiBot-style network. EquiBot (Yang et al. 2024) makes its noise predictor SIM(3)-equivariant with
a vector-neuron U-Net; here the same guarantee comes from canonicalizing by the encoder's centroid,
scale and learned frame (as BiDP does), which lets the two methods differ only in what the paper
says they differ in: the scene cloud instead of the objects, and continuous paired actions instead
of reorganized keyposes (set by configuration_equibot)."""
from __future__ import annotations

from ...bidp.modeling_bidp import BiDPPolicy


class EquiBotPolicy(BiDPPolicy):
    """The equivariant diffusion policy under EquiBot's observation and action choices."""
