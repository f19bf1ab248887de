"""Motion: the conditional VQ-VAE + prior that turns a 3-D gaze target into eye and head increments."""
