"""Eye-in-hand calibration of the wrist camera: ChArUco board, pose set, AX = XB, result file.

Layers: ``board`` (spec, print) -> ``detection`` (corners, PnP) -> ``poses`` (pose set, planning) ->
``solve`` (all OpenCV methods, residuals) -> ``io`` (atomic result YAML, capture folders) ->
``procedure`` (run with devices, offline re-solve) -> ``cli`` (``hand-eye-calibrate``); ``mock`` puts the
board into the app's mock world, whose true camera mount differs from the configured one.

Example:
    >>> from calibration.procedure import solve_capture                   # doctest: +SKIP
    >>> outcome = solve_capture("runs/calibration/20260101-120000")       # doctest: +SKIP
    >>> print(outcome.summary())                                         # doctest: +SKIP
"""
