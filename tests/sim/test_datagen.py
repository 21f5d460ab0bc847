"""grasp-datagen: the mini preset in the GraspNet layout, labels, resumability, shards."""

import dataclasses
import filecmp
import os
import shutil

import numpy as np
import pytest
import scipy.io
import trimesh
import yaml

from estimator.config import ConfigError
from estimator.data.layout import GraspNetLayout
from estimator.evaluate import GRASPNET_GRIPPER_PATH
from estimator.geometry import generate_views, viewpoint_to_rotation
from estimator.gripper import gripper_path, load_gripper
from sim.datagen import (
    LabelConfig,
    ViewsConfig,
    camera_views,
    generate,
    label_points,
    load_preset,
    main,
)
from sim.datagen.labels import ANGLES_RAD, DEPTHS_M
from sim.datagen.pipeline import _object_job
from sim.datagen.presets import PRESET_DIR
from tests.estimator.mini_data import mini_root


def test_box_grasp_across_parallel_faces_has_the_smallest_mu():
    box = trimesh.creation.box(extents=(0.04, 0.06, 0.08))
    top = np.array([[0.0, 0.0, 0.04]])  # centre of the top face
    label = label_points(box, 100, top, LabelConfig(grasp_points=1), load_gripper(str(GRASPNET_GRIPPER_PATH)),
                         spacing_m=0.004)
    views = generate_views()
    down = int(np.argmax(views[:, 2]))  # approach -view: straight down onto the top face
    R = viewpoint_to_rotation(np.repeat(-views[down][None], 12, 0), ANGLES_RAD)
    closing = R[:, :, 1]
    scores = label["scores"][0, down]
    widths = label["offsets"][0, down, :, :, 2]
    across_x = np.abs(closing[:, 0]) > 0.99  # closing axis along the 4 cm side
    across_y = np.abs(closing[:, 1]) > 0.99  # along the 6 cm side
    assert across_x.any() and across_y.any()
    np.testing.assert_allclose(scores[across_x], 0.1)
    np.testing.assert_allclose(scores[across_y], 0.1)
    # the opening clears the farther face, seen from the finger-tip point t + depth * approach
    # (the top view is tilted by a few degrees), plus the 5 mm margin on each side
    tips = top[0] + DEPTHS_M[None, :, None] * R[:, None, :, 0]  # (12, 4, 3)
    for mask, axis, half in ((across_x, 0, 0.02), (across_y, 1, 0.03)):
        reach = (half + np.abs(tips[mask][..., axis])) / np.abs(closing[mask][:, None, axis])
        np.testing.assert_allclose(widths[mask], 2 * reach + 2 * 0.005, atol=2e-4)
    valid = label["scores"] > 0
    assert label["scores"][valid].min() == pytest.approx(0.1)
    # approaching from below goes through the box: the fingers start inside, never a grasp
    up = int(np.argmin(views[:, 2]))
    assert (label["scores"][0, up] == -1).all()
    assert label["offsets"].shape == (1, 300, 12, 4, 3)
    np.testing.assert_allclose(label["offsets"][0, 5, 3, :, 1], DEPTHS_M)


def test_the_label_gripper_bounds_the_widths_and_must_exist():
    # Closing across the 8.6 cm side of the top face needs about 9.6-9.8 cm with the 5 mm margins:
    # within GraspNet's 10 cm gripper, beyond the AG-95's 9.5 cm stroke.
    box = trimesh.creation.box(extents=(0.086, 0.03, 0.05))
    top = np.array([[0.0, 0.0, 0.025]])
    labels = {name: label_points(box, 100, top, LabelConfig(grasp_points=1, gripper=name), load_gripper(name),
                                 spacing_m=0.004)
              for name in ("graspnet_eval", "ag95")}
    views = generate_views()
    down = int(np.argmax(views[:, 2]))
    closing = viewpoint_to_rotation(np.repeat(-views[down][None], 12, 0), ANGLES_RAD)[:, :, 1]
    across = np.abs(closing[:, 0]) > 0.99
    wide = labels["graspnet_eval"]["offsets"][0, down][across][..., 2]
    assert ((wide > 0.095) & (wide <= 0.1)).all()
    assert (labels["graspnet_eval"]["scores"][0, down][across] > 0).all()
    assert (labels["ag95"]["scores"][0, down][across] == -1).all()
    narrow = np.abs(closing[:, 1]) > 0.99  # across the 3 cm side both grippers hold it
    assert (labels["ag95"]["scores"][0, down][narrow] > 0).all()
    with pytest.raises(ConfigError, match="gripper: no gripper model 'nope'"):
        LabelConfig(gripper="nope")


def test_a_gripper_path_in_a_preset_is_relative_to_the_preset(tmp_path, monkeypatch):
    (tmp_path / "grippers").mkdir()
    shutil.copy(gripper_path("ag95"), tmp_path / "grippers" / "pads.yaml")
    (tmp_path / "presets").mkdir()
    preset = tmp_path / "presets" / "mine.yaml"
    mini = yaml.safe_load((PRESET_DIR / "mini.yaml").read_text())

    def write(gripper):
        preset.write_text(yaml.safe_dump({**mini, "labels": {**mini.get("labels", {}), "gripper": gripper}}))

    monkeypatch.chdir(tmp_path / "grippers")  # not where the preset is
    write("../grippers/pads.yaml")
    assert load_preset(preset).labels.gripper == str(tmp_path / "grippers" / "pads.yaml")
    write("pads.yaml")  # exists in the working directory, not beside the preset
    with pytest.raises(ConfigError, match=r"mine.yaml: labels.gripper: no gripper model"):
        load_preset(preset)
    write("ag95")  # names stay names
    assert load_preset(preset).labels.gripper == "ag95"


def test_the_pipeline_labels_objects_with_the_presets_label_gripper(tmp_path):
    mini = load_preset("mini")
    widths, free = {}, {}
    for name in ("graspnet_eval", "ag95"):
        cfg = dataclasses.replace(mini, labels=dataclasses.replace(mini.labels, grasp_points=8, gripper=name))
        _object_job((tmp_path / name, cfg, 101))  # box_flat_120x80x30: wide grasps across its 8 cm side
        label = np.load(GraspNetLayout(tmp_path / name).path("grasp_label", obj=101))
        valid = label["scores"] > 0
        widths[name], free[name] = label["offsets"][..., 2][valid].max(), valid & ~label["collision"]
    assert widths["ag95"] <= 0.095 < widths["graspnet_eval"] <= 0.1
    assert free["ag95"].sum() < free["graspnet_eval"].sum()  # longer fingers, a palm and a corridor


def test_views_lie_on_the_cap_and_look_at_the_table():
    cfg = ViewsConfig(count=64, elevation_deg=(30.0, 70.0), distance_m=(0.5, 0.5), target_jitter_m=0.0)
    T = camera_views(cfg, np.random.default_rng(0))
    eye = T[:, :3, 3]
    np.testing.assert_allclose(np.linalg.norm(eye, axis=1), 0.5)
    elevation = np.rad2deg(np.arcsin(eye[:, 2] / 0.5))
    assert elevation.min() >= 30.0 - 1e-9 and elevation.max() <= 70.0 + 1e-9
    np.testing.assert_allclose(np.einsum("ni,ni->n", T[:, :3, 2], -eye / 0.5), 1.0)  # optical axis at origin
    np.testing.assert_allclose(T[:, 2, 0], 0.0, atol=1e-12)  # camera x horizontal


def test_mini_writes_only_graspnet_layout_files():
    root = mini_root()
    files = [p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file()]
    unknown = [f for f in files if GraspNetLayout.match(f) is None]
    assert sorted(unknown) == ["manifest.yaml", "splits.yaml"]  # grasp-datagen's own two files at the root
    keys = {GraspNetLayout.match(f) for f in files} - {None}
    assert keys == {"object_id_list", "rgb", "depth", "label", "meta", "annotation", "camK", "camera_poses",
                    "cam0_wrt_table", "model_points", "model_mesh", "model_sdf", "grasp_label", "collision_label",
                    "graspness"}
    layout = GraspNetLayout(root)
    assert layout.scene_ids() == [0, 1]
    assert all(layout.ann_ids(s) == [0, 1, 2, 3] for s in (0, 1))


def test_novel_split_scenes_use_novel_objects():
    from sim.objects import load_object_split

    split = load_object_split()
    layout = GraspNetLayout(mini_root())
    ids = [[int(t) for t in layout.path("object_id_list", scene=s).read_text().split()] for s in (0, 1)]
    assert set(ids[0]) <= set(split.seen)  # train
    assert set(ids[1]) <= set(split.novel)  # test_novel


def test_resume_restores_missing_files_identically_and_clears_partials(tmp_path):
    copy = tmp_path / "mini"
    shutil.copytree(mini_root(), copy)
    layout = GraspNetLayout(copy)
    gone = [layout.path("depth", scene=1, ann=2), layout.path("meta", scene=0, ann=3),
            layout.path("collision_label", scene=1), layout.path("graspness", scene=0, ann=1)]
    for p in gone:
        p.unlink()
    partial = layout.path("rgb", scene=0, ann=0).with_name(".0000.png.999999999.part")  # a dead writer's
    partial.write_bytes(b"half a file")
    live = layout.path("rgb", scene=0, ann=0).with_name(f".0000.png.{os.getpid()}.part")  # a live one's
    live.write_bytes(b"being written")
    generate(copy, load_preset("mini"))
    assert not partial.exists() and live.exists()
    for p in gone:
        original = mini_root() / p.relative_to(copy)
        if p.suffix == ".npz":  # zip members carry timestamps; compare the arrays
            with np.load(p) as a, np.load(original) as b:
                assert sorted(a.files) == sorted(b.files)
                for k in a.files:
                    np.testing.assert_array_equal(a[k], b[k])
        elif p.suffix == ".mat":  # the MAT header carries a creation time
            a, b = scipy.io.loadmat(p), scipy.io.loadmat(original)
            for k in ("poses", "cls_indexes", "intrinsic_matrix", "factor_depth"):
                np.testing.assert_array_equal(a[k], b[k])
        else:
            assert filecmp.cmp(p, original, shallow=False), p


def test_shards_split_the_scenes(tmp_path):
    assert main(["--out", str(tmp_path / "a"), "--preset", "mini", "--shard", "1/2"]) == 0
    layout = GraspNetLayout(tmp_path / "a")
    assert layout.scene_ids() == [1]
    assert main(["--out", str(tmp_path / "b"), "--preset", "nope"]) == 2


def test_presets_load_and_their_splits_partition_the_scenes():
    for name in ("mini", "cpu", "full"):
        cfg = load_preset(name)
        covered = sorted(s for n, (a, b) in cfg.splits.items() if n != "test" for s in range(a, b + 1))
        assert covered == list(range(cfg.num_scenes)), name


def test_graspness_only_mode_rewrites_missing_graspness(tmp_path):
    copy = tmp_path / "mini"
    shutil.copytree(mini_root(), copy)
    layout = GraspNetLayout(copy)
    target = layout.path("graspness", scene=1, ann=3)
    target.unlink()
    assert main(["--out", str(copy), "--graspness-only"]) == 0
    np.testing.assert_array_equal(np.load(target), np.load(mini_root() / target.relative_to(copy)))


def test_physics_scenes_are_settled_by_the_physics_generator(monkeypatch):
    import dataclasses

    from sim.datagen.pipeline import make_scenes

    # Convex objects only: their hulls are the collision models (no convex decomposition here).
    from sim.objects import ObjectLibrary, ObjectSplit, all_object_ids
    from sim.physics import generate_physics_scene

    seen, novel = (100, 101, 102), (103, 104, 109)
    others = {i: "not convex" for i in all_object_ids() if i not in seen + novel}
    convex = ObjectSplit(max_width_m=0.1, seen=seen, novel=novel, excluded=others)
    monkeypatch.setattr("sim.datagen.pipeline.load_object_split", lambda: convex)
    cfg = dataclasses.replace(load_preset("mini"), physics_scenes=True)
    scenes = make_scenes(cfg, [0, 1])
    assert set(scenes[0].object_ids) <= set(convex.seen) and set(scenes[1].object_ids) <= set(convex.novel)
    # exactly what the physics generator makes of the scene's own config and seed
    scene_cfg = dataclasses.replace(cfg.scene, object_split="novel")
    again = generate_physics_scene(ObjectLibrary(max_faces=cfg.mesh_faces), scene_cfg, cfg.scene_seed(1), split=convex)
    np.testing.assert_array_equal(again.poses, scenes[1].poses)
    assert scenes[1].layout == cfg.scene.layout == "packed"
