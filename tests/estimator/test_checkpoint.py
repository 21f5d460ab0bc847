"""Checkpoints (round trip, atomic write, clear errors) and the GSNet weight importer."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F

import estimator
from estimator.config import to_dict
from estimator.geometry import make_transform, rot_x
from estimator.inference import GraspEstimator
from estimator.model.checkpoint import CHECKPOINT_FORMAT, CheckpointError, load_checkpoint, save_checkpoint
from estimator.model.config import load_estimator_config
from estimator.model.gsnet_import import GSNetImportError, convert_gsnet_checkpoint, import_gsnet
from estimator.model.network import CrossViewGraspNet

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "configs/estimator/tiny.yaml"


def _scene(seed=0, n=1200):
    rng = np.random.default_rng(seed)
    ref = np.column_stack([rng.uniform(-0.1, 0.1, n), rng.uniform(-0.1, 0.1, n), rng.uniform(0.55, 0.6, n)])
    T = make_transform(rot_x(0.3), [0.0, -0.1, 0.02])
    return ref, (ref - T[:3, 3]) @ T[:3, :3], T


@pytest.fixture()
def tiny() -> GraspEstimator:
    est = GraspEstimator.from_config(load_estimator_config(TINY), seed=1)
    with torch.no_grad():
        est.model.graspable.conv.bias.copy_(torch.tensor([-5.0, 5.0, 5.0]))
    return est


def test_round_trip_gives_identical_predictions(tiny, tmp_path):
    ref, aux, T = _scene()
    before = tiny.predict(ref, aux, T)
    path = tiny.save(tmp_path / "ckpt" / "model.pt", {"epoch": 3, "note": "tiny", "ap": [0.1, 0.2]})
    assert sorted(p.name for p in path.parent.iterdir()) == ["model.pt"]  # no temporary file left
    loaded = estimator.load(path)
    assert loaded.config == tiny.config
    after = loaded.predict(ref, aux, T)
    assert len(before) > 0
    np.testing.assert_array_equal(after.to_array(), before.to_array())
    assert load_checkpoint(path).metadata == {"epoch": 3, "note": "tiny", "ap": [0.1, 0.2]}
    raw = torch.load(path, weights_only=True)
    assert raw["format"] == CHECKPOINT_FORMAT and raw["config"] == to_dict(tiny.config)


def test_metadata_must_be_plain(tiny, tmp_path):
    with pytest.raises(CheckpointError, match=r"metadata\.arr"):
        tiny.save(tmp_path / "m.pt", {"arr": np.zeros(3)})
    assert not any(tmp_path.iterdir())


def test_weights_that_do_not_fit_are_listed(tiny, tmp_path):
    path = tiny.save(tmp_path / "m.pt")
    payload = torch.load(path, weights_only=True)
    state = payload["state_dict"]
    del state["grasp_head.conv_swad.bias"]
    state["extra.weight"] = torch.zeros(2)
    state["approach.conv2.weight"] = torch.zeros(7, 3)
    torch.save(payload, path)
    with pytest.raises(CheckpointError) as err:
        estimator.load(path)
    message = str(err.value)
    assert "1 missing key(s): grasp_head.conv_swad.bias" in message
    assert "1 unexpected key(s): extra.weight" in message
    assert "approach.conv2.weight: file (7, 3) vs model (300, 32)" in message


def test_bad_config_and_foreign_files_are_rejected(tiny, tmp_path):
    path = tiny.save(tmp_path / "m.pt")
    payload = torch.load(path, weights_only=True)
    payload["config"]["model"]["seeds"]["num_seeds"] = 0
    torch.save(payload, path)
    with pytest.raises(CheckpointError, match=r"model\.seeds\.num_seeds"):
        estimator.load(path)
    foreign = tmp_path / "gsnet.tar"
    torch.save({"epoch": 1, "model_state_dict": {}}, foreign)
    with pytest.raises(CheckpointError, match="gsnet_import"):
        estimator.load(foreign)
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="cannot read"):
        estimator.load(garbage)
    with pytest.raises(FileNotFoundError):
        estimator.load(tmp_path / "missing.pt")


def test_checkpoint_rebuilds_each_mode(tmp_path):
    import dataclasses

    cfg = load_estimator_config(TINY)
    cfg = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, fusion="none"))
    model = CrossViewGraspNet(cfg.model)
    save_checkpoint(tmp_path / "none.pt", model, cfg)
    loaded = load_checkpoint(tmp_path / "none.pt")
    assert loaded.config.model.fusion == "none" and hasattr(loaded.model, "crop") and not loaded.model.training


# -- GSNet --------------------------------------------------------------------------------


def _gsnet_state(seed=0) -> dict[str, torch.Tensor]:
    """A synthetic GSNet model_state_dict with GSNet's key names and shapes (graspnet.md 10.2)."""
    from estimator.model.backbone import ResUNet14

    g = torch.Generator().manual_seed(seed)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        state = {f"backbone.{k}": v for k, v in ResUNet14(3, 512, 1.0).state_dict().items()}

    def r(*shape):
        return torch.randn(*shape, generator=g) * 0.05

    state.update({
        "graspable.conv_graspable.weight": r(3, 512, 1), "graspable.conv_graspable.bias": r(3),
        "rotation.conv1.weight": r(512, 512, 1), "rotation.conv1.bias": r(512),
        "rotation.conv2.weight": r(300, 512, 1), "rotation.conv2.bias": r(300),
        "crop.mlps.layer0.conv.weight": r(256, 515, 1, 1), "crop.mlps.layer1.conv.weight": r(256, 256, 1, 1),
        "swad.conv1.weight": r(256, 256, 1), "swad.conv1.bias": r(256),
        "swad.conv_swad.weight": r(96, 256, 1), "swad.conv_swad.bias": r(96),
    })
    for i in (0, 1):
        state.update({
            f"crop.mlps.layer{i}.bn.bn.weight": 1 + r(256), f"crop.mlps.layer{i}.bn.bn.bias": r(256),
            f"crop.mlps.layer{i}.bn.bn.running_mean": r(256), f"crop.mlps.layer{i}.bn.bn.running_var": 1 + r(256).abs(),
            f"crop.mlps.layer{i}.bn.bn.num_batches_tracked": torch.tensor(1000),
        })
    return state


@pytest.fixture(scope="module")
def gsnet_file(tmp_path_factory) -> Path:
    state = _gsnet_state()
    # the documented MinkowskiEngine shapes, so this stand-in really has GSNet's layout
    expected = {"backbone.conv0p1s1.kernel": (125, 3, 32), "backbone.conv1p1s2.kernel": (8, 32, 32),
                "backbone.block1.0.conv1.kernel": (27, 32, 32), "backbone.block2.0.downsample.0.kernel": (32, 64),
                "backbone.convtr4p16s2.kernel": (8, 256, 192), "backbone.block5.0.conv1.kernel": (27, 320, 192),
                "backbone.final.kernel": (192, 512), "backbone.final.bias": (1, 512),
                "backbone.bn0.bn.running_var": (32,)}
    assert {k: tuple(state[k].shape) for k in expected} == expected
    path = tmp_path_factory.mktemp("gsnet") / "minkuresunet_realsense.tar"
    torch.save({"epoch": 10, "model_state_dict": state,
                "optimizer_state_dict": {"state": {}, "param_groups": [{"lr": 0.001, "params": [0, 1]}]}}, path)
    return path


def test_gsnet_importer_maps_every_tensor_with_gsnet_semantics(gsnet_file):
    model, cfg = import_gsnet(gsnet_file)
    assert cfg.model.fusion == "none" and not model.training
    gs = _gsnet_state()
    ours = model.state_dict()
    torch.testing.assert_close(ours["backbone.block5.0.conv1.kernel"], gs["backbone.block5.0.conv1.kernel"])
    torch.testing.assert_close(ours["crop.mlp.layers.1.bn.running_var"], gs["crop.mlps.layer1.bn.bn.running_var"])
    # the heads compute what GSNet's 1x1 convolutions compute, on (B, C, N) inputs
    x = torch.randn(2, 512, 7)
    obj, graspness = model.graspable(x.transpose(1, 2))
    ref = F.conv1d(x, gs["graspable.conv_graspable.weight"], gs["graspable.conv_graspable.bias"])
    torch.testing.assert_close(obj, ref[:, :2].transpose(1, 2))
    torch.testing.assert_close(graspness, ref[:, 2])
    h = torch.randn(2, 256, 5)
    score, width = model.grasp_head(h.transpose(1, 2))
    vp = F.conv1d(F.relu(F.conv1d(h, gs["swad.conv1.weight"], gs["swad.conv1.bias"])), gs["swad.conv_swad.weight"],
                  gs["swad.conv_swad.bias"]).view(2, 2, 12, 4, 5).permute(0, 1, 4, 2, 3)
    torch.testing.assert_close(score, vp[:, 0])
    torch.testing.assert_close(width, vp[:, 1])
    g = torch.randn(1, 515, 3, 16)  # CloudCrop's first layer: Conv2d 1x1 + BN2d (eval) + ReLU
    bn = {k: gs[f"crop.mlps.layer0.bn.bn.{k}"] for k in ("running_mean", "running_var", "weight", "bias")}
    want = F.relu(F.batch_norm(F.conv2d(g, gs["crop.mlps.layer0.conv.weight"]), bn["running_mean"], bn["running_var"],
                               bn["weight"], bn["bias"], training=False))
    layer = model.crop.mlp.layers[0]
    got = F.relu(layer["bn"](layer["linear"](g.permute(0, 2, 3, 1).reshape(-1, 515)))).view(1, 3, 16, 256)
    torch.testing.assert_close(got.permute(0, 3, 1, 2), want, rtol=1e-4, atol=1e-5)


def test_gsnet_import_predicts_and_converts(gsnet_file, tmp_path):
    dst = convert_gsnet_checkpoint(gsnet_file, tmp_path / "gsnet.pt")
    est = estimator.load(dst).with_inference(num_points=600)
    assert est.config.model.fusion == "none"
    assert load_checkpoint(dst).metadata["source_format"] == "gsnet"
    with torch.no_grad():
        est.model.graspable.conv.bias.copy_(torch.tensor([-50.0, 50.0, 50.0]))  # every point graspable
    ref, aux, T = _scene(2)
    grasps = est.predict(ref, aux, T)
    assert 0 < len(grasps) <= est.config.inference.top_k and np.all(np.isfinite(grasps.to_array()))


def test_gsnet_importer_rejects_wrong_checkpoints(tmp_path):
    good = _gsnet_state()
    with pytest.raises(GSNetImportError, match="model_state_dict"):
        import_gsnet({"state_dict": good})
    missing = dict(good)
    del missing["swad.conv_swad.bias"]
    with pytest.raises(GSNetImportError, match=r"missing key\(s\): grasp_head\.conv_swad\.bias"):
        import_gsnet({"model_state_dict": missing})
    narrow = dict(good, **{"graspable.conv_graspable.weight": torch.zeros(3, 256, 1)})
    with pytest.raises(GSNetImportError, match=r"graspable\.conv\.weight: file \(3, 256\) vs model \(3, 512\)"):
        import_gsnet({"model_state_dict": narrow})
    baseline = dict(good, **{"view_estimator.backbone.sa1.mlp_module.layer0.conv.weight": torch.zeros(64, 3, 1, 1)})
    with pytest.raises(GSNetImportError, match="not GSNet's"):
        import_gsnet({"model_state_dict": baseline})
    with pytest.raises(FileNotFoundError):
        import_gsnet(tmp_path / "nothing.tar")
