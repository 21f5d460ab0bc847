"""Intel RealSense D435 camera backend over pyrealsense2 (imported lazily).

Every frame takes one path, whether it comes from a USB camera or from librealsense's
``software_device`` (the tests): ``rs.pipeline(context)`` -> ``try_wait_for_frames`` -> the
post-processing chain -> ``rs.align`` -> numpy ``RGBDFrame``.  Pass ``context=`` to open devices
of that context instead of the system's.

Example::

    from robot_app.backends.realsense import RealSenseCamera, RealSenseConfig

    with RealSenseCamera(RealSenseConfig(serial=None)) as camera:   # or load_config(yaml, RealSenseConfig)
        frame = camera.read(timeout_s=2.0)   # RGBDFrame: RGB uint8, depth float32 [m]
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from robot_app.backends.base import (
    Camera,
    CameraError,
    CameraIntrinsics,
    CameraTimeout,
    DeviceNotConnectedError,
    RGBDFrame,
)
from robot_app.backends.realsense.config import FilterChainConfig, RealSenseConfig

__all__ = ["RealSenseCamera", "RealSenseDeviceInfo", "find_cameras", "import_pyrealsense2"]

log = logging.getLogger(__name__)

_HOLE_FILLING_MODES = {"fill_from_left": 0, "farthest_from_around": 1, "nearest_from_around": 2}


def import_pyrealsense2() -> Any:
    """Import pyrealsense2, or raise ImportError saying how to install it."""
    try:
        import pyrealsense2 as rs
    except ImportError as exc:
        raise ImportError(
            "the RealSense backend needs pyrealsense2: pip install 'crossgrasp[realsense]' "
            "(Linux also needs the libusb-1.0-0 package)"
        ) from exc
    return rs


@dataclass(frozen=True)
class RealSenseDeviceInfo:
    """What ``list-cameras`` shows of one device; "unknown" where the device does not report it."""

    name: str
    serial: str
    firmware: str
    usb_type: str


def _info(device: Any, key: Any) -> str:
    return device.get_info(key) if device.supports(key) else "unknown"


def find_cameras(context: Any = None) -> list[RealSenseDeviceInfo]:
    """The RealSense devices of ``context`` (default: a fresh ``rs.context()``, i.e. those connected)."""
    rs = import_pyrealsense2()
    ctx = rs.context() if context is None else context
    ci = rs.camera_info
    keys = (ci.name, ci.serial_number, ci.firmware_version, ci.usb_type_descriptor)
    return [RealSenseDeviceInfo(*(_info(d, key) for key in keys)) for d in ctx.query_devices()]


def _build_filters(rs: Any, cfg: FilterChainConfig) -> list[Any]:
    """librealsense processing blocks in the documented order (see FilterChainConfig)."""
    opt = rs.option
    chain = []
    if cfg.decimation.enabled:
        block = rs.decimation_filter()
        block.set_option(opt.filter_magnitude, cfg.decimation.magnitude)
        chain.append(block)
    in_disparity = cfg.spatial.enabled or cfg.temporal.enabled
    if in_disparity:
        chain.append(rs.disparity_transform(True))
    if cfg.spatial.enabled:
        block = rs.spatial_filter()
        block.set_option(opt.filter_magnitude, cfg.spatial.magnitude)
        block.set_option(opt.filter_smooth_alpha, cfg.spatial.smooth_alpha)
        block.set_option(opt.filter_smooth_delta, cfg.spatial.smooth_delta)
        block.set_option(opt.holes_fill, cfg.spatial.holes_fill)
        chain.append(block)
    if cfg.temporal.enabled:
        block = rs.temporal_filter()
        block.set_option(opt.filter_smooth_alpha, cfg.temporal.smooth_alpha)
        block.set_option(opt.filter_smooth_delta, cfg.temporal.smooth_delta)
        block.set_option(opt.holes_fill, cfg.temporal.persistency)
        chain.append(block)
    if in_disparity:
        chain.append(rs.disparity_transform(False))
    if cfg.hole_filling.enabled:
        block = rs.hole_filling_filter()
        block.set_option(opt.holes_fill, _HOLE_FILLING_MODES[cfg.hole_filling.mode])
        chain.append(block)
    return chain


class RealSenseCamera(Camera):
    """A RealSense D435 streaming depth (z16) and colour (rgb8) through one ``rs.pipeline``.

    Args:
        config: streams, filters, timeouts and reconnect policy.
        context: an ``rs.context`` whose devices to use (e.g. one holding a ``software_device``);
            None creates a fresh ``rs.context()`` on every open, so a reconnect re-enumerates USB.

    Raises:
        ImportError: pyrealsense2 is missing (the message names the ``realsense`` extra).
    """

    def __init__(self, config: RealSenseConfig, *, context: Any = None) -> None:
        self._rs = import_pyrealsense2()
        self.config = config
        self._context = context
        self._pipeline: Any = None
        self._filters: list[Any] = []
        self._align: Any = None
        self._serial = ""
        self._depth_scale_m = 0.0
        self._intrinsics: CameraIntrinsics | None = None  # set once an open has fully succeeded

    # --- state ----------------------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return self._intrinsics is not None

    @property
    def serial(self) -> str:
        """Serial number of the open device."""
        self._require_connected()
        return self._serial

    @property
    def depth_scale_m(self) -> float:
        """Metres per raw z16 depth unit of the open device."""
        self._require_connected()
        return self._depth_scale_m

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """Pinhole intrinsics of the frames ``read()`` returns (the colour stream's when aligned to colour).

        librealsense's distortion model and coefficients are dropped (CameraIntrinsics is pinhole only).
        """
        self._require_connected()
        return self._intrinsics

    # --- lifecycle ------------------------------------------------------------------------
    def connect(self) -> None:
        """Open the device and warm up, retrying ``reconnect_attempts`` times with backoff.

        Raises:
            DeviceNotConnectedError: already connected.
            CameraError: no device, the requested serial is absent (the message lists those found),
                or the streams cannot start; CameraTimeout when warm-up frames do not arrive.
        """
        if self.is_connected:
            raise DeviceNotConnectedError("RealSenseCamera is already connected")
        self._open_with_retries()

    def disconnect(self) -> None:
        """Stop streaming; safe to call twice."""
        pipeline, self._pipeline = self._pipeline, None  # a half-open pipeline is stopped too
        self._filters, self._align, self._intrinsics = [], None, None
        if pipeline is not None:
            try:
                pipeline.stop()
            except RuntimeError as exc:  # a device that vanished cannot be stopped; it is released anyway
                log.warning("RealSense %s: pipeline stop failed: %s", self._serial, exc)

    def reconnect(self) -> None:
        """Close and reopen the device (bounded retries with backoff), e.g. after a stalled stream."""
        self.disconnect()
        self._open_with_retries()

    def _open_with_retries(self) -> None:
        retries = self.config.reconnect_attempts
        for retry in range(retries + 1):
            try:
                self._open()
                return
            except CameraError as exc:
                if retry == retries:
                    if retries == 0:
                        raise
                    raise type(exc)(f"{exc} (gave up after {retries + 1} attempts)") from exc
                delay_s = self.config.reconnect_backoff_s * 2**retry
                log.warning("RealSense open failed (%s); retry %d/%d in %.2f s", exc, retry + 1, retries, delay_s)
                time.sleep(delay_s)

    def _open(self) -> None:
        """One attempt: select the device, start both streams, warm up; on failure nothing stays open."""
        rs, cfg = self._rs, self.config
        context = rs.context() if self._context is None else self._context
        serials = [d.get_info(rs.camera_info.serial_number) for d in context.query_devices()]
        if not serials:
            raise CameraError("no RealSense device connected")
        serial = serials[0] if cfg.serial is None else cfg.serial
        if serial not in serials:
            raise CameraError(f"RealSense with serial {serial!r} not found; connected: {', '.join(serials)}")

        request = rs.config()
        request.enable_device(serial)
        request.enable_stream(rs.stream.depth, cfg.depth_width, cfg.depth_height, rs.format.z16, cfg.fps)
        request.enable_stream(rs.stream.color, cfg.width, cfg.height, rs.format.rgb8, cfg.fps)
        pipeline = rs.pipeline(context)
        try:
            profile = pipeline.start(request)
        except RuntimeError as exc:
            raise CameraError(
                f"RealSense {serial}: cannot stream depth {cfg.depth_width}x{cfg.depth_height} z16 and colour "
                f"{cfg.width}x{cfg.height} rgb8 at {cfg.fps} Hz: {exc}"
            ) from exc
        self._pipeline, self._serial = pipeline, serial
        try:
            self._depth_scale_m = float(profile.get_device().first_depth_sensor().get_depth_scale())
            self._filters = _build_filters(rs, cfg.filters)
            self._align = rs.align(rs.stream.color if cfg.align_to_color else rs.stream.depth)
            for _ in range(cfg.warmup_frames - 1):
                self._wait(cfg.frame_timeout_s)
            # The last warm-up frame goes through the whole chain: it proves the chain works and
            # fixes the output intrinsics (decimation changes them when aligning to depth).
            self._intrinsics = self._process(self._wait(cfg.frame_timeout_s)).intrinsics
        except BaseException:
            self.disconnect()
            raise
        log.info("RealSense %s streaming, depth scale %.6f m", serial, self._depth_scale_m)

    # --- frames ---------------------------------------------------------------------------
    def read(self, timeout_s: float | None = None) -> RGBDFrame:
        """Block for the next frame, post-processed and aligned.

        Args:
            timeout_s: wait limit [s]; None uses ``config.frame_timeout_s``.

        Raises:
            CameraTimeout: no frame within ``timeout_s``.
            CameraError: a device error that a bounded reconnect (then one more wait) did not cure.
        """
        self._require_connected()
        timeout_s = self.config.frame_timeout_s if timeout_s is None else timeout_s
        if not timeout_s > 0:
            raise ValueError(f"timeout_s must be > 0, got {timeout_s}")
        try:
            frameset = self._wait(timeout_s)
        except CameraTimeout:
            raise
        except CameraError as exc:
            log.warning("RealSense %s: %s; reconnecting", self._serial, exc)
            self.reconnect()
            frameset = self._wait(timeout_s)
        return self._process(frameset)

    def _wait(self, timeout_s: float) -> Any:
        try:
            ok, frameset = self._pipeline.try_wait_for_frames(max(1, round(timeout_s * 1000)))
        except RuntimeError as exc:
            raise CameraError(f"RealSense {self._serial}: device error while waiting for frames: {exc}") from exc
        if not ok:
            raise CameraTimeout(f"RealSense {self._serial}: no frame within {timeout_s:.3g} s")
        return frameset

    def _process(self, frameset: Any) -> RGBDFrame:
        """librealsense frameset -> filters -> alignment -> RGBDFrame (copied out of librealsense's buffers)."""
        try:
            frames = frameset
            for block in self._filters:
                frames = block.process(frames)
            frames = self._align.process(frames.as_frameset())
            depth, color = frames.get_depth_frame(), frames.get_color_frame()
            if not depth or not color:
                raise CameraError(f"RealSense {self._serial}: frameset lacks depth or colour")
            depth_m = np.asanyarray(depth.get_data()).astype(np.float32) * np.float32(self._depth_scale_m)
            rgb = np.array(np.asanyarray(color.get_data()), dtype=np.uint8, copy=True)
            k = depth.profile.as_video_stream_profile().get_intrinsics()
        except RuntimeError as exc:
            raise CameraError(f"RealSense {self._serial}: frame processing failed: {exc}") from exc
        intrinsics = CameraIntrinsics(k.width, k.height, k.fx, k.fy, k.ppx, k.ppy)
        return RGBDFrame(rgb, depth_m, intrinsics, self._stamp_s(color))

    def _stamp_s(self, frame: Any) -> float:
        """Capture time on ``time.monotonic()``'s clock [s]; arrival time if the device clock is not host-synced."""
        domains = self._rs.timestamp_domain
        if frame.get_frame_timestamp_domain() in (domains.global_time, domains.system_time):
            # Host wall-clock milliseconds: shift onto the monotonic clock the rest of the app uses.
            return frame.get_timestamp() / 1000.0 - time.time() + time.monotonic()
        return time.monotonic()
