# GIGA's "dex" noise (Dex-Net 2.0): per-frame Gamma(k=1000, theta=0.001) scale, and with probability
# 0.5 smooth noise sigma 5 mm on a 1/4-resolution grid; no per-pixel, edge or range effects.
gamma_shape: 1000.0
gp_sigma_m: 0.005
gp_probability: 0.5
gp_downsample: 4
subpixel_rms: 0.0
edge_dropout_probability: 0.0
min_range_m: 0.0
max_range_m: 100.0
quantization_m: 0.0
