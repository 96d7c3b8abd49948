"""BiDP: the paper's bimanual diffusion policy (configuration_bidp, modeling_bidp)."""
