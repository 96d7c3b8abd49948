"""Network blocks shared by the policies: vector-neuron layers, point encoders, the FiLM U-Net."""
