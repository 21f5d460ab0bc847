"""Network modules of the grasp estimator (sparse convolution, backbone, heads, ...)."""
