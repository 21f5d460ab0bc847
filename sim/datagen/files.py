"""GraspNet-1Billion's file formats, written atomically (``estimator.io.atomic_write``: temp file,
fsync, rename, folder fsync), and a cheap check that a written file is complete."""

from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
import scipy.io
import trimesh
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from estimator.io import atomic_write

FACTOR_DEPTH = 1000.0


def write_png(path: Path, image: NDArray) -> None:
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise OSError(f"{path}: PNG encoding failed")
    atomic_write(path, buf.tobytes())


def write_npy(path: Path, array: NDArray) -> None:
    atomic_write(path, lambda fh: np.save(fh, array))


def write_npz(path: Path, **arrays: NDArray) -> None:
    atomic_write(path, lambda fh: np.savez_compressed(fh, **arrays))


def write_text(path: Path, text: str) -> None:
    atomic_write(path, text)


def write_meta(path: Path, object_ids: Sequence[int], T_camera_objects: NDArray, K: NDArray) -> None:
    poses = np.moveaxis(np.asarray(T_camera_objects, dtype=np.float64)[:, :3, :], 0, 2)  # (3, 4, N)
    mat = {
        "poses": poses,
        "cls_indexes": np.asarray(object_ids, dtype=np.float64).reshape(1, -1) + 1,
        "intrinsic_matrix": np.asarray(K, dtype=np.float64),
        "factor_depth": np.array([[FACTOR_DEPTH]]),
    }
    atomic_write(path, lambda fh: scipy.io.savemat(fh, mat))


def annotation_xml(object_ids: Sequence[int], T_camera_objects: NDArray) -> str:
    """graspnetAPI's annotation XML: per object id, name, path, position and quaternion (w x y z)."""
    top = ET.Element("scene")
    for obj, T in zip(object_ids, T_camera_objects):
        entry = ET.SubElement(top, "obj")
        ET.SubElement(entry, "obj_id").text = str(int(obj))
        ET.SubElement(entry, "obj_name").text = f"{int(obj):03d}.ply"
        ET.SubElement(entry, "obj_path").text = f"models/{int(obj):03d}/nontextured.ply"
        ET.SubElement(entry, "pos_in_world").text = "{:.4f} {:.4f} {:.4f}".format(*T[:3, 3])
        x, y, z, w = Rotation.from_matrix(T[:3, :3]).as_quat()
        ET.SubElement(entry, "ori_in_world").text = f"{w:.4f} {x:.4f} {y:.4f} {z:.4f}"
    ET.indent(top, space="    ")
    return ET.tostring(top, encoding="unicode") + "\n"


def read_npz(path: Path) -> dict[str, NDArray]:
    with np.load(path) as data:
        return {k: data[k] for k in data.files}


def file_ok(path: Path) -> bool:
    """A cheap check that a dataset file is complete: non-empty and decodable for its type."""
    try:
        suffix = path.suffix
        if path.stat().st_size == 0:
            return suffix == ".txt"  # an object id list of a scene without objects is empty
        if suffix == ".png":
            return cv2.imread(str(path), cv2.IMREAD_UNCHANGED) is not None
        if suffix == ".npy":
            np.load(path, mmap_mode="r")
        elif suffix == ".npz":
            with zipfile.ZipFile(path) as z:
                return z.testzip() is None
        elif suffix == ".mat":
            scipy.io.loadmat(path)
        elif suffix == ".xml":
            ET.parse(path)
        elif suffix == ".txt":
            return all(t.isdigit() for t in path.read_text().split())
        elif suffix in (".ply", ".obj"):
            return len(getattr(trimesh.load(path, process=False), "vertices", ())) > 0
    except Exception:  # noqa: BLE001 - any decoder failure means the same: regenerate the file
        return False
    return True
