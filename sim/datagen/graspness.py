"""GSNet graspness files of a dataset in the GraspNet layout: ours and the real GraspNet-1Billion."""

from __future__ import annotations

from collections.abc import Iterable

from numpy.typing import NDArray

from estimator.data.graspness import point_graspness, scene_graspness
from estimator.data.reader import DatasetFileError, GraspNetReader, WorkspaceConfig
from sim.datagen.files import write_npy


def write_graspness(reader: GraspNetReader, scene: int, anns: Iterable[int] | None = None) -> int:
    """Write GSNet graspness files of ``anns`` (default all) of a scene that do not exist yet.

    Works on any dataset in the layout (GraspNet-1Billion too); returns the number written.
    """
    layout = reader.layout
    todo = [a for a in (reader.ann_ids(scene) if anns is None else anns)
            if not layout.path("graspness", scene=scene, ann=a).exists()]
    if not todo:
        return 0
    scene_objects = list(reader.object_ids(scene))
    collisions = reader.collision_labels(scene)
    per_object: dict[int, tuple[NDArray, NDArray]] = {}
    for obj, coll in zip(scene_objects, collisions):
        label = reader.grasp_label(int(obj))
        per_object[int(obj)] = (label.points, point_graspness(label.scores, coll))
    for ann in todo:
        frame = reader.frame(scene, ann)
        cloud = frame.cloud()[frame.mask(WorkspaceConfig())]
        ids = [int(o) for o in frame.meta.object_ids]
        missing = [o for o in ids if o not in per_object]
        if missing:
            raise DatasetFileError(layout.path("object_id_list", scene=scene),
                                   f"objects {missing} of frame {ann} are not listed")
        g = scene_graspness(cloud, [per_object[o][0] for o in ids], list(frame.meta.poses),
                            [per_object[o][1] for o in ids])
        write_npy(layout.path("graspness", scene=scene, ann=ann), g)
    return len(todo)
