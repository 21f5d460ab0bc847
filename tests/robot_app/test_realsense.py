"""RealSense backend, run through librealsense's own code on synthetic frames.

A ``software_device`` (depth z16 + colour rgb8, known intrinsics, extrinsics and depth scale) is
added to an ``rs.context`` and handed to ``RealSenseCamera``, so the real ``rs.pipeline``, syncer,
post-processing blocks and ``rs.align`` process the frames, exactly as for a USB camera.

librealsense 2.59 keeps only a weak reference to a software device's entry in the context after
``add_to``, so the device vanishes from ``query_devices()`` (and ``pipeline.start`` says "No device
connected") unless someone holds it; the harness holds the devices-changed notification, which does.
"""

from __future__ import annotations

import sys
import threading
import time

import numpy as np
import pytest

from estimator.config import ConfigError, from_dict
from robot_app.backends.base import CameraError, CameraIntrinsics, CameraTimeout, DeviceNotConnectedError
from robot_app.backends.realsense import (
    DecimationFilterConfig,
    FilterChainConfig,
    HoleFillingFilterConfig,
    RealSenseCamera,
    RealSenseConfig,
    SpatialFilterConfig,
    TemporalFilterConfig,
    find_cameras,
)
from robot_app.backends.realsense.camera import _build_filters
from robot_app.backends.realsense.tools import list_cameras_main

rs = pytest.importorskip("pyrealsense2")
RS_CONTEXT = rs.context  # the real class, for tests that patch rs.context

W, H = 424, 240  # a D435 mode for both streams; small to keep the tests fast
SERIAL = "000111222333"
DEPTH_K = CameraIntrinsics(W, H, 212.0, 212.0, 212.0, 120.0)
COLOR_K = CameraIntrinsics(W, H, 300.0, 300.0, 211.5, 119.25)


def empty_context():
    """A context that sees no USB device even where a camera is plugged in (device-mask 0)."""
    return RS_CONTEXT('{"device-mask": 0}')


class SyntheticD435:
    """A software RealSense with a depth and a colour stream, fed from a thread at ~60 Hz.

    ``depth_raw`` is (H, W) uint16 in units of ``depth_scale_m``; ``color`` is (H, W, 3) uint8 RGB.
    ``baseline_m`` is the x offset of the colour camera in the depth frame (p_color = p_depth + t).
    """

    def __init__(self, depth_raw, color, *, depth_k=DEPTH_K, color_k=COLOR_K, depth_scale_m=1e-4, baseline_m=0.0):
        self.depth_raw = np.ascontiguousarray(depth_raw, dtype=np.uint16)
        self.color = np.ascontiguousarray(color, dtype=np.uint8)
        self.depth_scale_m = depth_scale_m
        self.context = empty_context()
        self._events = []  # holds the device's context entry alive (see module docstring)
        self.context.set_devices_changed_callback(self._events.append)

        dev = rs.software_device()
        dev.register_info(rs.camera_info.name, "Synthetic D435")
        dev.register_info(rs.camera_info.serial_number, SERIAL)
        dev.register_info(rs.camera_info.firmware_version, "5.16.0.1")
        dev.register_info(rs.camera_info.usb_type_descriptor, "3.2")
        self._depth_sensor = dev.add_sensor("Stereo Module")
        self._color_sensor = dev.add_sensor("RGB Camera")
        self._depth_profile = self._depth_sensor.add_video_stream(
            _video_stream(rs.stream.depth, 0, rs.format.z16, 2, depth_k)
        ).as_video_stream_profile()
        self._color_profile = self._color_sensor.add_video_stream(
            _video_stream(rs.stream.color, 1, rs.format.rgb8, 3, color_k)
        ).as_video_stream_profile()
        self._depth_sensor.add_read_only_option(rs.option.depth_units, depth_scale_m)
        extrinsics = rs.extrinsics()
        extrinsics.rotation = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        extrinsics.translation = [baseline_m, 0.0, 0.0]
        self._depth_profile.register_extrinsics_to(self._color_profile, extrinsics)
        dev.create_matcher(rs.matchers.default)
        dev.add_to(self.context)
        self._device = dev

        self._feeding = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._feed, daemon=True)
        self._thread.start()

    def resume(self):
        self._feeding.set()

    def pause(self):
        self._feeding.clear()

    def close(self):
        self._stop.set()
        self._feeding.set()
        self._thread.join(timeout=2.0)

    def _feed(self):
        number = 0
        while not self._stop.is_set():
            if not self._feeding.wait(timeout=0.05) or self._stop.is_set():
                continue
            stamp_ms = time.time() * 1000.0
            for sensor, profile, pixels in (
                (self._depth_sensor, self._depth_profile, self.depth_raw),
                (self._color_sensor, self._color_profile, self.color),
            ):
                frame = rs.software_video_frame()
                frame.pixels = pixels
                frame.bpp = pixels.itemsize * (pixels.shape[2] if pixels.ndim == 3 else 1)
                frame.stride = W * frame.bpp
                frame.timestamp = stamp_ms
                frame.domain = rs.timestamp_domain.system_time
                frame.frame_number = number
                frame.profile = profile
                if pixels is self.depth_raw:
                    frame.depth_units = self.depth_scale_m
                sensor.on_video_frame(frame)
            number += 1
            time.sleep(1 / 60)


def _video_stream(kind, uid, fmt, bpp, k: CameraIntrinsics):
    intr = rs.intrinsics()
    intr.width, intr.height = k.width, k.height
    intr.fx, intr.fy, intr.ppx, intr.ppy = k.fx, k.fy, k.cx, k.cy
    intr.model = rs.distortion.none
    intr.coeffs = [0.0] * 5
    stream = rs.video_stream()
    stream.type, stream.index, stream.uid, stream.fmt, stream.bpp = kind, 0, uid, fmt, bpp
    stream.width, stream.height, stream.fps, stream.intrinsics = k.width, k.height, 30, intr
    return stream


def camera_config(**overrides) -> RealSenseConfig:
    base = {"width": W, "height": H, "depth_width": W, "depth_height": H, "fps": 30}
    base.update(filters=FilterChainConfig.disabled(), warmup_frames=2, frame_timeout_s=2.0)
    base.update(reconnect_attempts=0, reconnect_backoff_s=0.01)
    return RealSenseConfig(**{**base, **overrides})


def plane(depth_m: float, scale_m: float = 1e-4) -> np.ndarray:
    return np.full((H, W), round(depth_m / scale_m), np.uint16)


def gradient_rgb() -> np.ndarray:
    """Distinct R, G, B per pixel, so any channel swap or transpose shows."""
    v, u = np.mgrid[0:H, 0:W]
    return np.stack([u % 256, v % 256, np.full_like(u, 77)], axis=-1).astype(np.uint8)


@pytest.fixture
def make_device():
    devices = []

    def make(depth_raw=None, color=None, *, feeding=True, **kwargs):
        dev = SyntheticD435(plane(0.8) if depth_raw is None else depth_raw,
                            gradient_rgb() if color is None else color, **kwargs)
        if feeding:
            dev.resume()
        devices.append(dev)
        return dev

    yield make
    for dev in devices:
        dev.close()


# --- config ------------------------------------------------------------------------------
def test_defaults_follow_the_documented_filter_parameters():
    cfg = RealSenseConfig()
    assert (cfg.width, cfg.height, cfg.fps, cfg.depth_width, cfg.depth_height) == (640, 480, 30, 848, 480)
    assert cfg.align_to_color
    f = cfg.filters
    assert f.decimation.magnitude == 2
    assert (f.spatial.magnitude, f.spatial.smooth_alpha, f.spatial.smooth_delta) == (2, 0.5, 20)
    assert (f.temporal.smooth_alpha, f.temporal.smooth_delta, f.temporal.persistency) == (0.4, 20, 3)
    assert f.hole_filling.mode == "farthest_from_around"  # librealsense mode 1


@pytest.mark.parametrize(
    ("data", "key", "reason"),
    [
        ({"width": 800, "height": 600}, "width", "unsupported size 800x600"),
        ({"fps": 90}, "fps", "90 Hz is not offered at 640x480"),
        ({"depth_width": 1280, "depth_height": 720, "fps": 60}, "fps", "60 Hz is not offered at 1280x720"),
        ({"filters": {"spatial": {"magnitude": 6}}}, "filters.spatial.magnitude", "must be in 1..5"),
        ({"filters": {"hole_filling": {"mode": "nearest"}}}, "filters.hole_filling.mode", "must be one of"),
        ({"warmup_frames": 0}, "warmup_frames", "must be in 1..300"),
        ({"reconnect_attempts": -1}, "reconnect_attempts", "must be in 0..10"),
        ({"filters": {"median": {}}}, "filters.median", "unknown key"),
    ],
)
def test_config_errors_name_the_key(data, key, reason):
    with pytest.raises(ConfigError) as info:
        from_dict(RealSenseConfig, data, source="d435.yaml")
    assert info.value.key == key
    assert reason in str(info.value)
    assert str(info.value).startswith("d435.yaml: ")


def test_filter_chain_runs_in_the_documented_order_with_its_parameters():
    cfg = FilterChainConfig(
        DecimationFilterConfig(magnitude=3),
        SpatialFilterConfig(magnitude=4, smooth_alpha=0.6, smooth_delta=30, holes_fill=2),
        TemporalFilterConfig(enabled=True, smooth_alpha=0.3, smooth_delta=40, persistency=5),
        HoleFillingFilterConfig(enabled=True, mode="nearest_from_around"),
    )
    chain = _build_filters(rs, cfg)
    assert [type(b) for b in chain] == [
        rs.decimation_filter, rs.disparity_transform, rs.spatial_filter,
        rs.temporal_filter, rs.disparity_transform, rs.hole_filling_filter,
    ]
    o = rs.option
    assert chain[0].get_option(o.filter_magnitude) == 3
    assert chain[2].get_option(o.filter_magnitude) == 4
    assert chain[2].get_option(o.filter_smooth_alpha) == pytest.approx(0.6)
    assert chain[2].get_option(o.filter_smooth_delta) == 30
    assert chain[2].get_option(o.holes_fill) == 2
    assert chain[3].get_option(o.filter_smooth_alpha) == pytest.approx(0.3)
    assert chain[3].get_option(o.holes_fill) == 5
    assert chain[5].get_option(o.holes_fill) == 2
    # Without spatial/temporal there is nothing to run in the disparity domain.
    only_decimation = FilterChainConfig(spatial=SpatialFilterConfig(enabled=False))
    assert [type(b) for b in _build_filters(rs, only_decimation)] == [rs.decimation_filter]
    assert _build_filters(rs, FilterChainConfig.disabled()) == []


# --- frames through librealsense ---------------------------------------------------------
def test_depth_in_metres_equals_the_synthetic_depth_with_filters_off(make_device):
    rng = np.random.default_rng(0)
    raw = rng.integers(3000, 12000, size=(H, W), dtype=np.uint16)  # 0.3 .. 1.2 m at 0.1 mm units
    raw[rng.random((H, W)) < 0.05] = 0  # invalid pixels must stay 0
    dev = make_device(raw)
    # Aligning colour to depth leaves the depth image as it came from the sensor; the resampling of
    # depth into the colour image is checked by the parallax test below.
    with RealSenseCamera(camera_config(align_to_color=False), context=dev.context) as cam:
        assert cam.serial == SERIAL
        assert cam.depth_scale_m == pytest.approx(1e-4)
        frame = cam.read(timeout_s=2.0)
    assert frame.depth_m.dtype == np.float32 and frame.depth_m.shape == (H, W)
    np.testing.assert_allclose(frame.depth_m, raw * 1e-4, rtol=1e-6)


def test_alignment_shifts_a_depth_step_by_the_parallax(make_device):
    # Near (0.5 m) left of depth column 200, far (1.0 m) right of it; the colour camera sits 15 mm to
    # the left, so near points shift further left than far ones and a shadow opens between them.
    raw = np.where(np.arange(W)[None, :] < 200, 5000, 10000).astype(np.uint16).repeat(H, axis=0)
    dev = make_device(raw, baseline_m=-0.015)
    with RealSenseCamera(camera_config(), context=dev.context) as cam:
        depth = cam.read().depth_m
    edge_x = (199.5 - DEPTH_K.cx) / DEPTH_K.fx  # right border of the last near pixel, normalised
    near_end = COLOR_K.fx * (edge_x - 0.015 / 0.5) + COLOR_K.cx  # pinhole projection into colour
    far_start = COLOR_K.fx * (edge_x - 0.015 / 1.0) + COLOR_K.cx
    assert 184 < near_end < far_start < 191  # the geometry the test is built on
    np.testing.assert_allclose(depth[:, : int(near_end) - 1], 0.5, atol=1e-4)
    np.testing.assert_allclose(depth[:, int(far_start) + 2 :], 1.0, atol=1e-4)
    assert np.all(depth[:, round((near_end + far_start) / 2)] == 0)  # occlusion shadow: no depth


def test_intrinsics_come_from_the_colour_stream(make_device):
    dev = make_device()
    with RealSenseCamera(camera_config(), context=dev.context) as cam:
        frame = cam.read()
        assert cam.intrinsics == COLOR_K
    assert frame.intrinsics == COLOR_K
    assert frame.color.shape == (H, W, 3) and frame.depth_m.shape == (H, W)


def test_aligning_to_depth_uses_the_decimated_depth_intrinsics(make_device):
    dev = make_device()
    filters = FilterChainConfig(spatial=SpatialFilterConfig(enabled=False))  # decimation by 2 only
    with RealSenseCamera(camera_config(align_to_color=False, filters=filters), context=dev.context) as cam:
        frame = cam.read()
    k = frame.intrinsics
    assert (k.width, k.height) == (W // 2, H // 2)
    assert k.fx == pytest.approx(DEPTH_K.fx / 2, abs=0.5) and k.fy == pytest.approx(DEPTH_K.fy / 2, abs=0.5)
    assert frame.color.shape == (H // 2, W // 2, 3) and frame.depth_m.shape == (H // 2, W // 2)
    np.testing.assert_allclose(frame.depth_m, 0.8, atol=1e-4)


def test_colour_comes_out_as_rgb_uint8(make_device):
    color = gradient_rgb()
    dev = make_device(color=color, depth_k=COLOR_K)
    with RealSenseCamera(camera_config(), context=dev.context) as cam:
        frame = cam.read()
    assert frame.color.dtype == np.uint8
    np.testing.assert_array_equal(frame.color, color)
    assert tuple(frame.color[10, 20]) == (20, 10, 77)  # (R, G, B) as synthesised


def test_filters_on_give_plausible_depth_at_colour_resolution(make_device):
    rng = np.random.default_rng(1)
    raw = rng.normal(8000, 20, size=(H, W)).astype(np.uint16)  # 0.8 m plane, 2 mm noise
    raw[rng.random((H, W)) < 0.1] = 0  # 10 % holes
    dev = make_device(raw)
    chains = {
        "off": FilterChainConfig.disabled(),
        "on": FilterChainConfig(
            temporal=TemporalFilterConfig(enabled=True), hole_filling=HoleFillingFilterConfig(enabled=True)
        ),
    }
    depth = {}
    for name, filters in chains.items():
        with RealSenseCamera(camera_config(filters=filters), context=dev.context) as cam:
            depth[name] = cam.read().depth_m
    on, off = depth["on"], depth["off"]
    assert on.shape == (H, W) and on.dtype == np.float32  # decimated, then aligned back to colour size
    assert np.all(on > 0) and np.any(off == 0)  # hole filling closes every hole
    assert np.median(on) == pytest.approx(0.8, abs=0.002)
    assert on.min() > 0.78 and on.max() < 0.82
    assert on.std() < 0.6 * off[off > 0].std()  # decimation + spatial smoothing remove noise


def test_stamp_is_the_capture_time_on_the_monotonic_clock(make_device):
    dev = make_device()
    with RealSenseCamera(camera_config(), context=dev.context) as cam:
        frame = cam.read()
        now = time.monotonic()
    assert now - 0.5 < frame.stamp_s <= now + 0.01


# --- faults ------------------------------------------------------------------------------
def test_read_raises_camera_timeout_when_no_frame_arrives(make_device):
    dev = make_device()
    with RealSenseCamera(camera_config(), context=dev.context) as cam:
        dev.pause()
        with pytest.raises(CameraTimeout, match="no frame within 0.2 s"):
            for _ in range(10):  # frames already queued may come out first
                start = time.monotonic()
                cam.read(timeout_s=0.2)
        assert time.monotonic() - start >= 0.19  # the failing read waited its full timeout
        assert cam.is_connected  # a timeout is not a disconnect


def test_missing_serial_error_lists_the_serials_found(make_device):
    dev = make_device()
    cam = RealSenseCamera(camera_config(serial="999"), context=dev.context)
    with pytest.raises(CameraError, match=f"'999' not found; connected: {SERIAL}"):
        cam.connect()
    assert not cam.is_connected


def test_no_device_raises_camera_error_after_bounded_backed_off_retries():
    cam = RealSenseCamera(camera_config(reconnect_attempts=2, reconnect_backoff_s=0.05), context=empty_context())
    start = time.monotonic()
    with pytest.raises(CameraError, match="no RealSense device connected.*gave up after 3 attempts"):
        cam.connect()
    assert time.monotonic() - start >= 0.05 + 0.10  # backoff doubles
    assert not cam.is_connected


def test_unsupported_stream_request_is_a_camera_error(make_device):
    dev = make_device()  # offers 30 Hz only
    cam = RealSenseCamera(camera_config(fps=15), context=dev.context)
    with pytest.raises(CameraError, match="cannot stream depth 424x240 z16 and colour 424x240 rgb8 at 15 Hz"):
        cam.connect()


def test_failed_warmup_stops_the_half_open_pipeline(make_device):
    dev = make_device(feeding=False)
    cam = RealSenseCamera(camera_config(frame_timeout_s=0.2), context=dev.context)
    with pytest.raises(CameraTimeout):
        cam.connect()
    assert not cam.is_connected
    # librealsense refuses to open a software sensor that is still streaming, so this connect only
    # works if the failed one stopped its pipeline.
    dev.resume()
    cam.connect()
    assert cam.read().depth_m.shape == (H, W)
    cam.disconnect()


def test_device_error_during_read_reconnects_once_and_returns_a_frame(make_device, monkeypatch):
    dev = make_device()
    original = rs.pipeline.try_wait_for_frames
    faults = {"left": 0}
    calls = []

    def flaky(self, timeout_ms=5000):
        calls.append(timeout_ms)
        if faults["left"]:
            faults["left"] -= 1
            raise RuntimeError("simulated USB error")
        return original(self, timeout_ms)

    monkeypatch.setattr(rs.pipeline, "try_wait_for_frames", flaky)
    with RealSenseCamera(camera_config(), context=dev.context) as cam:
        n_connect = len(calls)
        faults["left"] = 1
        frame = cam.read(timeout_s=1.0)
        assert cam.is_connected
    np.testing.assert_allclose(frame.depth_m, 0.8, atol=1e-4)
    # failed wait + reconnect warm-up (2 frames) + the retried wait
    assert len(calls) - n_connect == 1 + 2 + 1


def test_persistent_device_error_gives_up_after_the_configured_attempts(make_device, monkeypatch):
    dev = make_device()
    original = rs.pipeline.try_wait_for_frames
    broken = threading.Event()

    def failing(self, timeout_ms=5000):
        if broken.is_set():
            raise RuntimeError("simulated USB error")
        return original(self, timeout_ms)

    monkeypatch.setattr(rs.pipeline, "try_wait_for_frames", failing)
    cam = RealSenseCamera(camera_config(reconnect_attempts=1), context=dev.context)
    cam.connect()
    broken.set()
    with pytest.raises(CameraError, match="simulated USB error.*gave up after 2 attempts"):
        cam.read()
    assert not cam.is_connected
    cam.disconnect()  # idempotent after a failed reconnect


def test_lifecycle_guards(make_device):
    dev = make_device()
    cam = RealSenseCamera(camera_config(), context=dev.context)
    with pytest.raises(DeviceNotConnectedError):
        cam.read()
    with pytest.raises(DeviceNotConnectedError):
        _ = cam.intrinsics
    cam.connect()
    with pytest.raises(DeviceNotConnectedError, match="already connected"):
        cam.connect()
    with pytest.raises(ValueError, match="timeout_s must be > 0"):
        cam.read(timeout_s=0)
    cam.disconnect()
    cam.disconnect()
    assert not cam.is_connected
    with pytest.raises(DeviceNotConnectedError):
        cam.read()


def test_missing_sdk_names_the_realsense_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)  # makes `import pyrealsense2` fail
    with pytest.raises(ImportError, match=r"pip install 'crossgrasp\[realsense\]'"):
        RealSenseCamera(RealSenseConfig())


# --- list-cameras ------------------------------------------------------------------------
def test_find_cameras_reports_name_serial_firmware_and_usb(make_device):
    dev = make_device(feeding=False)
    (info,) = find_cameras(dev.context)
    assert (info.name, info.serial, info.firmware, info.usb_type) == ("Synthetic D435", SERIAL, "5.16.0.1", "3.2")


def test_list_cameras_prints_the_devices(make_device, monkeypatch, capsys):
    dev = make_device(feeding=False)
    monkeypatch.setattr(rs, "context", lambda: dev.context)
    assert list_cameras_main([]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["name", "serial", "firmware", "usb"]
    assert lines[1].split() == ["Synthetic", "D435", SERIAL, "5.16.0.1", "3.2"]


def test_list_cameras_with_no_device_says_so_and_exits_0(monkeypatch, capsys):
    monkeypatch.setattr(rs, "context", empty_context)
    assert list_cameras_main([]) == 0
    assert capsys.readouterr().out.strip() == "no RealSense camera found"


def test_list_cameras_help(capsys):
    with pytest.raises(SystemExit) as info:
        list_cameras_main(["--help"])
    assert info.value.code == 0
    assert "usage: list-cameras" in capsys.readouterr().out


# --- hardware ----------------------------------------------------------------------------
@pytest.mark.hardware
def test_reads_a_frame_from_a_real_d435():
    with RealSenseCamera(RealSenseConfig()) as cam:
        frame = cam.read(timeout_s=5.0)
        assert frame.intrinsics == cam.intrinsics
    assert frame.color.shape == (480, 640, 3) and frame.color.dtype == np.uint8
    assert frame.depth_m.shape == (480, 640) and frame.depth_m.dtype == np.float32
    assert (frame.intrinsics.width, frame.intrinsics.height) == (640, 480)
    valid = frame.depth_m[frame.depth_m > 0]
    assert valid.size > 0.2 * frame.depth_m.size  # an ordinary scene in front of the camera
    assert 0.1 < float(np.median(valid)) < 10.0
