# RealSense D435-like depth noise (sim.noise.DepthNoiseConfig; model in its docstring).
gamma_shape: 10000.0          # per-frame depth scale ~ Gamma(k, 1/k): 1 % std
gp_sigma_m: 0.001             # smooth (1/4-resolution, bicubic) noise, every frame
gp_probability: 1.0
gp_downsample: 4
stereo_baseline_m: 0.050      # D435 baseline
stereo_focal_px: 430.0        # depth imager focal at 848x480 (HFOV ~87 deg)
subpixel_rms: 0.08            # sigma(z) = z^2 * subpixel / (f * B): 0.9 mm at 0.5 m
edge_threshold_m: 0.01
edge_dropout_probability: 0.5
edge_width_px: 2
min_range_m: 0.17             # D435 min-Z at VGA
max_range_m: 4.0
quantization_m: 0.001         # uint16 millimetres
