"""grasp-train / grasp-predict on the mini preset: data consistency, exact resume, signals, DDP, CLIs."""

import dataclasses
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from estimator.config import ConfigError, to_dict
from estimator.data.layout import split_scenes
from estimator.data.reader import DatasetFileError
from estimator.evaluate import dump_path
from estimator.geometry import transform_points
from estimator.model.config import load_estimator_config
from estimator.train import cli, predict
from estimator.train.data import PairDataset, augmentation, collate_pairs
from estimator.train.trainer import Trainer
from tests.estimator.mini_data import mini_root

REPO = Path(__file__).resolve().parents[2]
TINY = REPO / "configs" / "estimator" / "tiny.yaml"
MINI_SPLITS = REPO / "configs" / "data" / "mini.yaml"


def _config(**train):
    cfg = load_estimator_config(TINY)
    base = {"batch_size": 2, "log_every_steps": 1, "checkpoint_every_steps": 1000, "val_frames": 0}
    return dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, **(base | train)))


def _train_scenes():
    return split_scenes("train", {"train": (0, 0), "test_novel": (1, 1)})


def test_augmentation_keeps_matches_and_object_poses_consistent():
    aug = PairDataset(str(mini_root()), _train_scenes(), _config(mirror=True, rotation_deg=30.0))
    plain = PairDataset(str(mini_root()), _train_scenes(), _config(mirror=False, rotation_deg=0.0))
    for epoch in range(4):
        aug.set_epoch(epoch)
        plain.set_epoch(epoch)
        item, ref_item = aug[1], plain[1]
        assert len(item.matches) >= 5
        # matched points still coincide after the change of coordinates of both cameras
        moved = transform_points(item.T_ref_aux, item.aux[item.matches[:, 1]])
        gap = np.linalg.norm(moved - item.ref[item.matches[:, 0]], axis=1)
        assert np.max(gap) <= 0.005 + 1e-5
        R = item.T_ref_aux[:3, :3]
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)
        assert np.linalg.det(R) == pytest.approx(1.0)
        # each object's posed grasp points keep their place relative to its observed points
        assert len(item.grasps) == len(ref_item.grasps) > 0
        for g, g0 in zip(item.grasps, ref_item.grasps):
            seg = item.ref_objectness
            assert np.array_equal(seg, ref_item.ref_objectness)
            offsets = []
            for cloud, grasp in ((item.ref, g), (ref_item.ref, g0)):
                centre = transform_points(grasp.pose, grasp.points).mean(axis=0)
                offsets.append(np.sort(np.linalg.norm(cloud[seg] - centre, axis=1)))
            np.testing.assert_allclose(offsets[0], offsets[1], atol=1e-5)


def test_augmentation_mirrors_half_the_time_and_rotates_about_x_within_the_range():
    rng = np.random.default_rng(3)
    maps = [augmentation(rng, mirror=True, rotation_deg=30.0) for _ in range(400)]
    dets = np.array([np.linalg.det(A) for A in maps])
    np.testing.assert_allclose(np.abs(dets), 1.0)
    assert 0.4 < np.mean(dets < 0) < 0.6
    angles = np.rad2deg([np.arctan2(A[2, 1], A[1, 1]) for A in maps])
    assert np.all(np.abs(angles) <= 30.0) and np.max(np.abs(angles)) > 25.0
    np.testing.assert_allclose([A[1:, 0] for A in maps], 0.0, atol=1e-12)  # the x axis stays put
    assert np.all(augmentation(rng, mirror=False, rotation_deg=0.0) == np.eye(3))


def test_items_depend_on_seed_epoch_and_index_only():
    cfg = _config()
    a = PairDataset(str(mini_root()), _train_scenes(), cfg)
    b = PairDataset(str(mini_root()), _train_scenes(), cfg)
    b.set_epoch(1)
    b.set_epoch(0)
    x, y = a[2], b[2]
    np.testing.assert_array_equal(x.ref, y.ref)
    assert x.aux_ann == y.aux_ann
    a.set_epoch(1)
    assert not np.array_equal(a[2].ref, x.ref)


def test_collate_stacks_and_pre_fusion_concatenates_point_labels():
    ds = PairDataset(str(mini_root()), _train_scenes(), _config())
    items = [ds[0], ds[1]]
    post = collate_pairs(items)
    N = len(items[0].ref)
    assert post.ref.shape == (2, N, 3) and post.aux.shape == (2, N, 3) and post.objectness.shape == (2, N)
    assert post.pairs.matches[:, 0].tolist().count(1) == len(items[1].matches)
    pre = collate_pairs(items, pre_fusion=True)
    assert pre.objectness.shape == (2, 2 * N)
    assert torch.equal(pre.objectness[1, N:], torch.as_tensor(items[1].aux_objectness.astype(np.int64)))


def _run(out: Path, max_steps: int, resume: bool = False, on_step=None, **train):
    cfg = _config(**train)
    trainer = Trainer(cfg, mini_root(), out, _train_scenes(), [])
    if resume:
        trainer.load_state(out / "last.pt")
    losses = {}

    def record(step, terms):
        losses[step] = terms
        if on_step is not None:
            on_step(step, terms)

    result = trainer.train(max_steps=max_steps, on_step=record)
    return result, losses


def test_resume_continues_exactly_like_an_uninterrupted_run(tmp_path):
    torch.set_num_threads(1)
    full, full_losses = _run(tmp_path / "full", 5)
    part, _ = _run(tmp_path / "part", 3)
    assert part.step == 3 and part.stopped_by == "max steps"
    resumed, resumed_losses = _run(tmp_path / "part", 5, resume=True)
    assert sorted(resumed_losses) == [4, 5]
    for step in (4, 5):
        assert resumed_losses[step] == full_losses[step]
    assert resumed.weights_sha256 == full.weights_sha256
    steps = [json.loads(line)["step"] for line in (tmp_path / "part" / "metrics.jsonl").read_text().splitlines()]
    assert steps == [1, 2, 3, 4, 5]
    assert (tmp_path / "part" / "loss.png").stat().st_size > 1000


def test_sigterm_checkpoints_and_stops_cleanly(tmp_path):
    def kill_at_two(step, _terms):
        if step == 2:
            os.kill(os.getpid(), signal.SIGTERM)

    result, losses = _run(tmp_path, 50, on_step=kill_at_two)
    assert result.stopped_by == "signal SIGTERM" and result.step == 2
    state = torch.load(tmp_path / "last.pt", weights_only=True)
    assert state["step"] == 2
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["stopped_by"] == "signal SIGTERM"
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


def test_validation_writes_dumps_and_logs_ap(tmp_path):
    cfg = _config(val_frames=2, val_split="test_novel")
    trainer = Trainer(cfg, mini_root(), tmp_path, _train_scenes(), [1])
    trainer.train(max_steps=2)  # one epoch of the mini train split: 4 frames / batch 2
    records = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    val = [r for r in records if r["kind"] == "val"]
    assert len(val) == 1 and val[0]["frames"] == 2 and val[0]["split"] == "test_novel"
    assert 0.0 <= val[0]["AP"] <= 100.0  # percent, as papers report
    assert "AP per split" in (tmp_path / "report.html").read_text()
    dumps = sorted((tmp_path / "val" / "step_0000002").rglob("*.npy"))
    assert len(dumps) == 2 and np.load(dumps[0]).shape[1] == 17


def test_a_validation_set_the_evaluator_cannot_read_fails_before_the_first_step(tmp_path):
    data = tmp_path / "mini"
    shutil.copytree(mini_root(), data)
    obj = int((data / "scenes/scene_0001/object_id_list.txt").read_text().split()[0])
    (data / f"models/{obj:03d}/textured.sdf").unlink()
    trainer = Trainer(_config(val_frames=2, val_split="test_novel"), data, tmp_path / "run", _train_scenes(), [1])
    with pytest.raises(DatasetFileError, match=f"models/{obj:03d}/textured.sdf: missing SDF"):
        trainer.train(max_steps=2)
    assert not (tmp_path / "run" / "last.pt").exists()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_gloo_ranks_end_with_identical_weights(tmp_path):
    cfg = _config(batch_size=1)
    config_path = tmp_path / "tiny.yaml"
    import yaml

    config_path.write_text(yaml.safe_dump(to_dict(cfg)))
    env = dict(os.environ, OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_addr", "127.0.0.1",
           "--master_port", str(_free_port()), "-m", "estimator.train.cli", "--config", str(config_path),
           "--data", str(mini_root()), "--out", str(tmp_path / "ddp"), "--splits", str(MINI_SPLITS),
           "--max-steps", "2", "--device", "cpu", "--threads", "1"]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300, cwd=REPO)
    assert proc.returncode == 0, proc.stderr[-3000:]
    # the ranks leave by os._exit (estimator.train.cli.main), after rank 0's last lines
    assert "grasp-train: 2 steps" in proc.stdout and f"wrote {tmp_path / 'ddp'}/model.pt" in proc.stdout
    summary = json.loads((tmp_path / "ddp" / "summary.json").read_text())
    assert summary["world_size"] == 2 and summary["step"] == 2
    hashes = summary["weights_sha256_per_rank"]
    assert len(hashes) == 2 and hashes[0] == hashes[1]


def test_grasp_predict_writes_dumps_for_every_frame_of_the_split(tmp_path, capsys):
    train_out = tmp_path / "train"
    _run(train_out, 1)
    out = tmp_path / "dump"
    code = predict.main(["--checkpoint", str(train_out / "model.pt"), "--data", str(mini_root()),
                         "--split", "test_novel", "--splits", str(MINI_SPLITS), "--out", str(out), "--seed", "4"])
    assert code == 0
    for ann in range(4):
        rows = np.load(dump_path(out, 1, "realsense", ann))
        assert rows.ndim == 2 and rows.shape[1] == 17
    pairs = (out / "pairs.csv").read_text().splitlines()
    assert pairs[0] == "scene,ref,aux,grasps,seconds" and len(pairs) == 5
    auxes = [int(line.split(",")[2]) for line in pairs[1:]]
    assert all(a != r for r, a in enumerate(auxes))
    assert "grasp-eval --dump" in capsys.readouterr().out


def test_set_overrides_any_key_and_bad_overrides_name_the_key(tmp_path):
    cfg = cli.load_config_with_overrides(TINY, ["model.fusion=none", "loss.spacon=false", "train.lr=0.0005"])
    assert cfg.model.fusion == "none" and not cfg.loss.spacon and cfg.train.lr == 0.0005
    assert cfg.model.backbone == load_estimator_config(TINY).model.backbone
    with pytest.raises(ConfigError, match="model.fusoin"):
        cli.load_config_with_overrides(TINY, ["model.fusoin=none"])
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        cli.load_config_with_overrides(TINY, ["model.fusion"])
    with pytest.raises(ConfigError, match="train.lr"):
        cli.load_config_with_overrides(TINY, ["train.lr=-1"])


@pytest.mark.parametrize("case", ["exists", "no_state", "corrupt", "bad_steps"])
def test_grasp_train_bad_input_is_one_line_and_exit_2(tmp_path, capsys, case):
    out = tmp_path / "run"
    out.mkdir()
    data = mini_root()
    capsys.readouterr()  # the first mini_root() call prints the generation's progress
    args = ["--config", str(TINY), "--data", str(data), "--out", str(out), "--splits", str(MINI_SPLITS)]
    if case == "exists":
        (out / "last.pt").write_bytes(b"x")
    elif case == "no_state":
        args.append("--resume")
    elif case == "corrupt":
        (out / "last.pt").write_bytes(b"not a checkpoint")
        args.append("--resume")
    if case == "bad_steps":
        with pytest.raises(SystemExit) as exc:
            cli.main([*args, "--max-steps", "0"])
        assert exc.value.code == 2
        assert "argument --max-steps: must be >= 1, got 0" in capsys.readouterr().err
        return
    assert cli.main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("grasp-train: error:")
    assert {"exists": "--resume", "no_state": "no ", "corrupt": "cannot read"}[case] in err[0]


def test_init_fine_tunes_from_a_checkpoints_weights_and_records_it(tmp_path, capsys):
    from estimator.model.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
    from estimator.model.network import CrossViewGraspNet

    cfg = _config()
    torch.manual_seed(123)  # other weights than the trainer's own seeded initialisation
    source = CrossViewGraspNet(cfg.model)
    path = save_checkpoint(tmp_path / "start.pt", source, cfg)
    trainer = Trainer(cfg, mini_root(), tmp_path / "run", _train_scenes(), [])
    assert not all(torch.equal(trainer.net.state_dict()[k], v) for k, v in source.state_dict().items())
    trainer.init_weights(path)
    for name, tensor in source.state_dict().items():
        assert torch.equal(trainer.net.state_dict()[name], tensor), name
    assert trainer.step == 0
    trainer.train(max_steps=1)
    assert load_checkpoint(tmp_path / "run" / "model.pt").metadata["init_from"] == str(path)

    other = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, fusion="none"))
    with pytest.raises(CheckpointError, match=r"model\.fusion \('post' there, 'none' here\)"):
        Trainer(other, mini_root(), tmp_path / "other", _train_scenes(), []).init_weights(path)

    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        cli.main(["--config", str(TINY), "--data", str(mini_root()), "--out", str(tmp_path / "run"),
                  "--init", str(path), "--resume"])
    assert exc.value.code == 2 and "--init starts a new run" in capsys.readouterr().err
