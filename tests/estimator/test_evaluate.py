"""GraspNet AP maths and the evaluator on the generated mini dataset."""

import csv
import json
import shutil

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from estimator.config import ConfigError
from estimator.data.reader import DatasetFileError, GraspNetReader
from estimator.eval_cli import main
from estimator.evaluate import EvalConfig, FrameResult, SplitResult, dump_path, evaluate_scenes, frame_precision
from estimator.geometry import transform_points
from estimator.grasp import GraspSet
from tests.estimator.mini_data import mini_root


def test_precision_at_k_uses_denominator_k():
    mu = np.array([0.2, -1.0, 0.6, 1.2])  # sorted by predicted score
    acc = frame_precision(mu, top_k=5, frictions=(0.2, 0.6, 1.2))
    expected = np.array([
        [1 / 1, 1 / 1, 1 / 1],
        [1 / 2, 1 / 2, 1 / 2],
        [1 / 3, 2 / 3, 2 / 3],
        [1 / 4, 2 / 4, 3 / 4],
        [1 / 5, 2 / 5, 3 / 5],
    ])
    np.testing.assert_allclose(acc, expected)


def test_empty_frame_scores_zero():
    assert not frame_precision(np.zeros(0), 50, (0.2, 0.4)).any()


def test_ap_columns():
    acc = np.zeros((50, 6))
    acc[:, 3] = 1.0  # only mu = 0.8 succeeds
    split = SplitResult("s", [FrameResult(0, 0, acc, np.zeros(0), 0, 0, 0, 0)])
    assert split.ap == pytest.approx(1 / 6)
    assert split.ap_at(0.8) == 1.0
    assert split.ap_at(0.4) == 0.0


def test_scene_ap_averages_each_scenes_frames():
    def frame(scene, ann, value):
        return FrameResult(scene, ann, np.full((50, 6), value), np.zeros(0), 0, 0, 0, 0)

    split = SplitResult("s", [frame(4, 0, 0.2), frame(2, 0, 1.0), frame(4, 8, 0.6)])
    assert split.scene_ap() == pytest.approx({2: 1.0, 4: 0.4})
    assert list(split.scene_ap()) == [2, 4]


# --- on generated frames -------------------------------------------------------------------
def _ground_truth(reader, scene, ann):
    return reader.labelled_grasps(scene, ann)


def _random(reader, scene, ann, rng, n=200):
    meta = reader.meta(scene, ann)
    pts = np.concatenate([transform_points(T, reader.model_points(int(o)))
                          for o, T in zip(meta.object_ids, meta.poses)])
    return GraspSet.create(
        score=rng.random(n), width=rng.uniform(0.02, 0.1, n), depth=rng.choice([0.01, 0.02, 0.03, 0.04], n),
        rotation=Rotation.random(n, random_state=rng.integers(1 << 31)).as_matrix(),
        translation=pts[rng.integers(len(pts), size=n)] + rng.normal(0.0, 0.01, (n, 3)),
    )


def _write_dump(root, make):
    reader = GraspNetReader(mini_root())
    for scene in reader.scene_ids():
        for ann in reader.ann_ids(scene):
            path = dump_path(root, scene, "realsense", ann)
            path.parent.mkdir(parents=True, exist_ok=True)
            np.save(path, make(reader, scene, ann).to_array())


def test_ground_truth_scores_far_above_random_and_empty_is_zero(tmp_path):
    rng = np.random.default_rng(0)
    _write_dump(tmp_path / "gt", _ground_truth)
    _write_dump(tmp_path / "rand", lambda r, s, a: _random(r, s, a, rng))
    _write_dump(tmp_path / "empty", lambda r, s, a: GraspSet.empty())
    ap = {}
    for name in ("gt", "rand", "empty"):
        frames = evaluate_scenes(tmp_path / name, mini_root(), [0, 1])
        assert len(frames) == 8
        ap[name] = SplitResult(name, frames).ap
    assert ap["gt"] > 0.6
    assert ap["gt"] > 5 * ap["rand"] + 0.3
    assert ap["empty"] == 0.0


def test_cli_writes_json_markdown_plot_and_per_frame_csv(tmp_path):
    _write_dump(tmp_path / "gt", _ground_truth)
    out = tmp_path / "eval"
    assert main(["--dump", str(tmp_path / "gt"), "--data", str(mini_root()), "--splits", "configs/data/mini.yaml",
                 "--split", "train", "test_novel", "--out", str(out)]) == 0
    result = json.loads((out / "results.json").read_text())
    assert set(result["splits"]) == {"train", "test_novel", "overall"}
    assert result["splits"]["train"]["frames"] == 4
    assert 0.0 < result["splits"]["overall"]["ap"] <= 1.0
    assert "| test_novel | 4 |" in (out / "results.md").read_text()
    assert (out / "ap_vs_mu.png").read_bytes()[:4] == b"\x89PNG"
    rows = list(csv.DictReader((out / "frames.csv").open()))
    assert len(rows) == 8 and {r["split"] for r in rows} == {"train", "test_novel"}


def test_cli_refuses_a_dataset_without_the_models_sdf_before_evaluating(tmp_path, capsys):
    data = tmp_path / "mini"
    shutil.copytree(mini_root(), data)
    obj = int((data / "scenes/scene_0001/object_id_list.txt").read_text().split()[0])
    (data / f"models/{obj:03d}/textured.sdf").unlink()
    _write_dump(tmp_path / "gt", _ground_truth)
    capsys.readouterr()
    assert main(["--dump", str(tmp_path / "gt"), "--data", str(data), "--splits", "configs/data/mini.yaml",
                 "--split", "train", "test_novel", "--out", str(tmp_path / "eval")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"models/{obj:03d}/textured.sdf: missing SDF" in err[0]
    assert "contact_model='mesh'" in err[0] and not (tmp_path / "eval" / "results.json").exists()


def test_missing_dump_file_is_named(tmp_path):
    with pytest.raises(DatasetFileError, match=r"scene_0000/realsense/0000\.npy: missing dump"):
        evaluate_scenes(tmp_path, mini_root(), [0])


def test_force_closure_models_sdf_by_default_and_mesh_on_request(tmp_path):
    _write_dump(tmp_path / "gt", _ground_truth)
    sdf = evaluate_scenes(tmp_path / "gt", mini_root(), [1])
    mesh = evaluate_scenes(tmp_path / "gt", mini_root(), [1], cfg=EvalConfig(contact_model="mesh"))
    assert [f.n_evaluated for f in sdf] == [f.n_evaluated for f in mesh]  # the stages before closure are shared
    assert all(np.array_equal(a.grasps, b.grasps) for a, b in zip(sdf, mesh))
    assert SplitResult("sdf", sdf).ap > 0.5 and SplitResult("mesh", mesh).ap > 0.5
    assert any(not np.array_equal(a.mu, b.mu) for a, b in zip(sdf, mesh))  # different contact models
    with pytest.raises(ConfigError, match="contact_model"):
        EvalConfig(contact_model="ray")


def test_missing_sdf_is_named(tmp_path):
    root = tmp_path / "mini"
    shutil.copytree(mini_root(), root)
    _write_dump(tmp_path / "gt", _ground_truth)
    reader = GraspNetReader(root)
    for obj in reader.object_ids(0):
        reader.layout.path("model_sdf", obj=int(obj)).unlink()
    with pytest.raises(DatasetFileError, match=r"textured\.sdf: missing SDF"):
        evaluate_scenes(tmp_path / "gt", root, [0])
