"""``list-cameras``: print the connected Intel RealSense devices.

Example::

    $ list-cameras
    name                     serial        firmware   usb
    Intel RealSense D435     123622270321  5.16.0.1   3.2
"""

from __future__ import annotations

import argparse
import sys

from robot_app.backends.realsense.camera import find_cameras

__all__ = ["list_cameras_main"]

_COLUMNS = ("name", "serial", "firmware", "usb_type")


def list_cameras_main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code (0 also when no camera is connected, 1 without pyrealsense2)."""
    parser = argparse.ArgumentParser(
        prog="list-cameras",
        description="List the connected Intel RealSense cameras: name, serial number (the `serial` key of a "
        "camera config), firmware version and USB type.",
    )
    parser.parse_args(argv)
    try:
        cameras = find_cameras()
    except ImportError as exc:
        print(f"list-cameras: {exc}", file=sys.stderr)
        return 1
    if not cameras:
        print("no RealSense camera found")
        return 0
    rows = [("name", "serial", "firmware", "usb")] + [tuple(getattr(c, k) for k in _COLUMNS) for c in cameras]
    widths = [max(len(row[i]) for row in rows) for i in range(len(_COLUMNS))]
    for row in rows:
        print("  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip())
    return 0


if __name__ == "__main__":
    sys.exit(list_cameras_main())
