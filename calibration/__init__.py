"""Eye-in-hand calibration of the wrist camera: ChArUco board, pose set, AX = XB, result file.

Layers: ``board`` (spec, print) -> ``detection`` (corners, PnP) -> ``poses`` (pose set, planning) ->
``solve`` (all OpenCV methods, residuals) -> ``io`` (atomic result YAML, capture folders) ->
``procedure`` (run with devices, offline re-solve) -> ``cli`` (``hand-eye-calibrate``); ``mock`` is a
simulated rig with a known camera mount.

Example:
    >>> from calibration.procedure import solve_capture                   # doctest: +SKIP
    >>> outcome = solve_capture("runs/calibration/20260101-120000")       # doctest: +SKIP
    >>> print(outcome.summary())                                         # doctest: +SKIP
"""
