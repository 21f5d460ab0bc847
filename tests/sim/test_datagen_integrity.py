"""A dataset knows what it is: manifest.yaml (preset, parameters, seed, format) and splits.yaml at its root.
Another preset or seed is refused, --force starts over, a dataset without a manifest is adopted only if it
matches, empty or corrupt files are regenerated, and grasp-eval takes the dataset's own split."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

import estimator.eval_cli as eval_cli
from estimator.data.layout import GraspNetLayout
from estimator.data.reader import GraspNetReader
from estimator.evaluate import dump_path
from estimator.grasp import GraspSet
from sim.datagen import DatasetMismatchError, generate, load_preset, main
from tests.estimator.mini_data import mini_root

PRESETS = Path(__file__).resolve().parents[2] / "configs" / "data"


@pytest.fixture()
def mini(tmp_path) -> Path:
    copy = tmp_path / "mini"
    shutil.copytree(mini_root(), copy)
    return copy


def _tiny_preset(tmp_path: Path, seed: int) -> Path:
    """One scene of two views of the mini preset: quick to generate."""
    data = yaml.safe_load((PRESETS / "mini.yaml").read_text())
    data.update(name="tiny", seed=seed, num_scenes=1, splits={"train": [0, 0]}, novel_splits=[])
    data["views"]["count"] = 2
    path = tmp_path / f"tiny{seed}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_the_dataset_carries_its_manifest_and_splits(mini):
    layout = GraspNetLayout(mini)
    manifest = yaml.safe_load(layout.manifest_path.read_text())
    assert manifest["format"] == "crossgrasp-datagen-1" and manifest["preset"] == "mini" and manifest["seed"] == 0
    assert manifest["config"]["views"]["count"] == 4 and manifest["config"]["labels"]["view_stride"] == 10
    assert GraspNetReader(mini).splits() == {"train": (0, 0), "test_novel": (1, 1)}


def test_another_preset_or_seed_is_refused_and_nothing_is_touched(mini, tmp_path, capsys):
    before = {p: p.read_bytes() for p in mini.rglob("*") if p.is_file()}
    assert main(["--out", str(mini), "--preset", "cpu"]) == 2
    err = capsys.readouterr().err
    assert "holds the dataset of preset 'mini' (seed 0" in err and "this run is 'cpu' (seed 1)" in err
    assert "--force" in err
    with pytest.raises(DatasetMismatchError, match=r"differ in config\.seed, seed"):
        generate(mini, dataclasses.replace(load_preset("mini"), seed=7))
    assert {p: p.read_bytes() for p in mini.rglob("*") if p.is_file()} == before


def test_a_resume_with_another_label_gripper_is_refused(mini, capsys):
    before = {p: p.read_bytes() for p in mini.rglob("*") if p.is_file()}
    assert yaml.safe_load(GraspNetLayout(mini).manifest_path.read_text())["config"]["labels"]["gripper"] == \
        "graspnet_eval"
    assert main(["--out", str(mini), "--preset", "mini", "--label-gripper", "ag95"]) == 2
    assert "differ in config.labels.gripper" in capsys.readouterr().err
    assert main(["--out", str(mini), "--preset", "mini", "--label-gripper", "nope"]) == 2
    assert "gripper: no gripper model 'nope'" in capsys.readouterr().err
    assert {p: p.read_bytes() for p in mini.rglob("*") if p.is_file()} == before


def test_force_deletes_the_old_dataset_files_and_keeps_the_rest(tmp_path):
    out = tmp_path / "data"
    assert main(["--out", str(out), "--preset", str(_tiny_preset(tmp_path, seed=0))]) == 0
    (out / "notes.txt").write_text("mine")
    first = (out / "scenes" / "scene_0000" / "object_id_list.txt").read_text()
    assert main(["--out", str(out), "--preset", str(_tiny_preset(tmp_path, seed=1))]) == 2
    assert main(["--out", str(out), "--preset", str(_tiny_preset(tmp_path, seed=1)), "--force"]) == 0
    assert yaml.safe_load(GraspNetLayout(out).manifest_path.read_text())["seed"] == 1
    assert (out / "notes.txt").read_text() == "mine"
    ids = (out / "scenes" / "scene_0000" / "object_id_list.txt").read_text()
    assert ids != first  # a new scene, and only its objects' files remain
    objects = {int(t) for t in ids.split()}
    assert {int(p.name[:3]) for p in (out / "grasp_label").iterdir()} == objects


def test_a_matching_dataset_without_manifest_is_adopted_untouched(mini):
    layout = GraspNetLayout(mini)
    layout.manifest_path.unlink()
    layout.splits_path.unlink()
    before = {p: p.stat().st_mtime_ns for p in mini.rglob("*") if p.is_file()}
    generate(mini, load_preset("mini"))
    assert yaml.safe_load(layout.manifest_path.read_text())["preset"] == "mini"
    assert layout.splits_path.is_file()
    assert {p: p.stat().st_mtime_ns for p in before} == before  # no file rewritten


def test_a_different_dataset_without_manifest_is_refused(mini):
    layout = GraspNetLayout(mini)
    layout.manifest_path.unlink()
    path = layout.path("object_id_list", scene=0)
    path.write_text("1\n2\n3\n")
    with pytest.raises(DatasetMismatchError, match=r"without manifest\.yaml .*scene_0000 lists objects \[1, 2, 3\]"):
        generate(mini, load_preset("mini"))
    assert not layout.manifest_path.exists() and path.read_text() == "1\n2\n3\n"


def test_empty_and_corrupt_files_are_regenerated_on_resume(mini):
    layout = GraspNetLayout(mini)
    obj = int(layout.path("object_id_list", scene=1).read_text().split()[0])
    damaged = {
        layout.path("rgb", scene=1, ann=2): b"",
        layout.path("depth", scene=0, ann=1): b"\x89PNG\r\n\x1a\n truncated",
        layout.path("grasp_label", obj=obj): b"PK\x03\x04 not a zip",
        layout.path("graspness", scene=0, ann=3): layout.path("graspness", scene=0, ann=3).read_bytes()[:200],
        layout.path("meta", scene=1, ann=0): b"",
    }
    for path, content in damaged.items():
        path.write_bytes(content)
    generate(mini, load_preset("mini"))
    for path in damaged:
        original = mini_root() / path.relative_to(mini)
        if path.suffix == ".npz":
            with np.load(path) as a, np.load(original) as b:
                for k in b.files:
                    np.testing.assert_array_equal(a[k], b[k])
        elif path.suffix == ".mat":
            assert path.stat().st_size > 0 and GraspNetReader(mini).meta(1, 0).object_ids.tolist() == \
                GraspNetReader(mini_root()).meta(1, 0).object_ids.tolist()
        elif path.suffix == ".npy":
            np.testing.assert_array_equal(np.load(path), np.load(original))
        else:
            assert path.read_bytes() == original.read_bytes(), path


def _dump(root: Path, data: Path) -> None:
    """Grasps at the objects of every frame of the test split (scene 1): an input, not an expected output."""
    reader = GraspNetReader(data)
    rng = np.random.default_rng(0)
    for ann in reader.ann_ids(1):
        meta = reader.meta(1, ann)
        t = np.repeat(meta.poses[:, :3, 3], 10, axis=0) + rng.normal(0.0, 0.005, (10 * len(meta.poses), 3))
        g = GraspSet.create(score=rng.random(len(t)), width=np.full(len(t), 0.06), depth=np.full(len(t), 0.02),
                            rotation=np.tile(np.eye(3), (len(t), 1, 1)), translation=t)
        path = dump_path(root, 1, "realsense", ann)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.save(path, g.to_array())


def test_grasp_eval_uses_the_datasets_own_split(mini, tmp_path, capsys):
    _dump(tmp_path / "dump", mini)
    assert main_eval(["--dump", str(tmp_path / "dump"), "--data", str(mini)]) == 0
    results = json.loads((tmp_path / "dump" / "eval" / "results.json").read_text())
    assert set(results["splits"]) == {"test_novel"} and results["splits"]["test_novel"]["frames"] == 4
    GraspNetLayout(mini).splits_path.unlink()  # as a dataset generated before splits.yaml existed
    assert main_eval(["--dump", str(tmp_path / "dump"), "--data", str(mini), "--out", str(tmp_path / "e2")]) == 2
    err = capsys.readouterr().err
    assert "needs scenes 100-129" in err and "it has scenes 0-1" in err and "pass --splits" in err
    assert not (tmp_path / "e2" / "results.json").exists()


def test_grasp_eval_checks_out_and_dump_before_evaluating(mini, tmp_path, capsys, monkeypatch):
    def no_evaluation(*args, **kwargs):
        raise AssertionError("evaluated although the output cannot be written")

    _dump(tmp_path / "dump", mini)
    monkeypatch.setattr(eval_cli, "evaluate_scenes", no_evaluation)
    taken = tmp_path / "taken"
    taken.write_text("a file")
    assert main_eval(["--dump", str(tmp_path / "dump"), "--data", str(mini), "--out", str(taken)]) == 2
    assert f"--out {taken}: exists and is not a folder" in capsys.readouterr().err
    assert main_eval(["--dump", str(tmp_path / "dump"), "--data", str(mini), "--out", "/proc/crossgrasp"]) == 2
    assert "--out /proc/crossgrasp: cannot write there" in capsys.readouterr().err
    monkeypatch.undo()
    path = dump_path(tmp_path / "dump", 1, "realsense", 2)
    rows = np.load(path)
    rows[3, 5] = np.nan
    np.save(path, rows)
    assert main_eval(["--dump", str(tmp_path / "dump"), "--data", str(mini), "--out", str(tmp_path / "e")]) == 2
    assert f"{path}: 1 of {len(rows)} rows hold NaN or inf (first: row 3)" in capsys.readouterr().err


def main_eval(argv: list[str]) -> int:
    return eval_cli.main(argv)
