# Intel RealSense D435 on the CR5 wrist (robot_app.backends.realsense.RealSenseConfig).
serial: null            # null = the first D435 found; `list-cameras` prints the serials
width: 640
height: 480
fps: 30
depth_width: 848        # the D435's best depth resolution; aligned to the colour image
depth_height: 480
align_to_color: true
warmup_frames: 15       # let auto-exposure settle after start
frame_timeout_s: 5.0
reconnect_attempts: 3
reconnect_backoff_s: 0.5
filters:
  decimation: {enabled: false}
  spatial: {enabled: true, magnitude: 2, smooth_alpha: 0.5, smooth_delta: 20}
  temporal: {enabled: false}   # the wrist camera moves between frames: temporal smoothing would smear
  hole_filling: {enabled: false}
