import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from gaafdex_core.cli import main
from gaafdex_core.data.synth.dataset import generate_dataset
from gaafdex_core.errors import InputError
from gaafdex_core.model.checkpoint import load_checkpoint, save_checkpoint
from gaafdex_core.model.heads import GAAFDexHeads, HeadsConfig
from gaafdex_core.model.prototypes import (
    fine_prototype,
    kmeans,
    locate_saliency,
    part_select,
    roi_weights,
)
from gaafdex_core.taxonomy import TASKS
from gaafdex_core.train import TrainConfig, train

REPO = Path(__file__).resolve().parents[2]
PAIRS = [("press", "drill"), ("hold", "drill"), ("click", "mouse"), ("open", "bottle")]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A tiny synthetic dataset and a feature cache of its own."""
    root = tmp_path_factory.mktemp("tiny")
    generate_dataset(root / "data", per_pair=2, seed=1, pairs=PAIRS, workers=1, progress=False)
    return root


def config(tiny, out, **kw):
    base = dict(data=str(tiny / "data"), out=str(out), epochs=2, batch_size=4, views=2,
                cache=str(tiny / "cache"), progress=False, image_size=112, resize=140,
                width=32, val_every=2)  # small: a 10×10 cached grid, 8×8 crops
    base.update(kw)
    return TrainConfig(**base)


def test_kmeans_and_part_select():
    g = torch.Generator().manual_seed(0)
    centres = torch.eye(8)[:3] * 5
    x = torch.cat([c + 0.05 * torch.randn(30, 8, generator=g) for c in centres])
    for cosine in (True, False):
        _, labels = kmeans(x, 3, cosine=cosine, generator=g)  # k-means++ (ours)
        assert sorted(torch.bincount(labels).tolist()) == [30, 30, 30]
    # LOCATE's seeding, k random points: reproducible from the generator; two seeds in one
    # cluster can leave a true cluster split and two merged (why ours seeds k-means++)
    found = []
    for seed in range(20):
        a = kmeans(x, 3, cosine=False, init="random", iters=300,
                   generator=torch.Generator().manual_seed(seed))[1]
        b = kmeans(x, 3, cosine=False, init="random", iters=300,
                   generator=torch.Generator().manual_seed(seed))[1]
        assert torch.equal(a, b)
        found.append(sorted(torch.bincount(a, minlength=3).tolist()) == [30, 30, 30])
    assert any(found) and not all(found)
    # PartSelect: the cluster whose similarity map matches the egocentric saliency wins
    C, h, w = 8, 4, 4
    exo = torch.zeros(1, C, h, w)
    exo[0, :, :2, :] = centres[0].view(C, 1, 1)  # "hand"
    exo[0, :, 2:, :2] = centres[1].view(C, 1, 1)  # "object part"
    exo[0, :, 2:, 2:] = centres[2].view(C, 1, 1)  # "background"
    ego = torch.zeros(C, h, w)
    ego[:, :, :2] = centres[1].view(C, 1, 1)
    ego[:, :, 2:] = centres[2].view(C, 1, 1)
    sal = torch.zeros(h, w)
    sal[:, :2] = 1.0  # the object is salient
    cam = torch.rand(1, h, w, generator=g) * 0.1 + 1.0  # every exocentric cell is active
    for mode in ("locate", "soft"):
        proto = part_select(exo, cam, ego, sal, k=3, mode=mode, generator=g)
        assert proto is not None
        assert torch.nn.functional.cosine_similarity(proto, centres[1], dim=0) > 0.99
    # w/o PartSelect: the CAM-weighted mean of the exocentric features
    cam_proto = part_select(exo, cam, ego, sal, mode="cam")
    want = (exo[0] * (cam[0] - cam.min()) / (cam.max() - cam.min())).sum((1, 2))
    assert torch.allclose(cam_proto, want / ((cam[0] - cam.min()) / (cam.max() - cam.min())).sum(),
                          atol=1e-5)
    # LOCATE's saliency: each head binarised at its mean; DINO ViT-S/16 uses heads 0, 1, 3
    att = torch.zeros(1, 6, 2, 2)
    att[0, :, 0, 0] = 1.0
    att[0, 2, 1, 1] = 5.0  # head 2 alone also sees (1, 1)
    assert torch.equal(locate_saliency(att, "dino_vits16")[0], torch.tensor([[1.0, 0], [0, 0]]))
    assert locate_saliency(att, "dinov2_vits14")[0, 1, 1] == pytest.approx((1 / 6) / (5 / 6))
    # LOCATE's rejection: no centroid's map agrees with the saliency well enough
    flat = torch.zeros(h, w)
    flat[0, 0] = 1.0
    assert part_select(exo, cam, ego, flat, k=3, mode="locate", generator=g) is None
    # the fine prototype: the mean feature around the fingertip
    weights = torch.zeros(1, h, w)
    weights[0, 3, 0] = 1.0
    assert torch.allclose(fine_prototype(exo, weights), centres[1])
    assert fine_prototype(exo, torch.zeros(1, h, w)) is None


def test_roi_weights_are_the_mean_of_the_upsampled_features_in_the_disc():
    g = torch.Generator().manual_seed(1)
    feats = torch.randn(6, 5, 7, generator=g, dtype=torch.float64)  # C×h×w
    W, H = 70, 50
    up = torch.nn.functional.interpolate(feats[None], size=(H, W), mode="bilinear",
                                         align_corners=False)[0]
    for tip, r in (((20.3, 31.0), 9.0), ((2.0, 1.0), 6.0), ((69.0, 49.0), 15.0)):
        yy, xx = np.mgrid[0:H, 0:W]
        disc = torch.from_numpy((xx - tip[0]) ** 2 + (yy - tip[1]) ** 2 <= r ** 2)
        want = up[:, disc].mean(1)
        wts = torch.from_numpy(roi_weights(tip, r, (5, 7), (W, H)))
        assert float(wts.sum()) == pytest.approx(1.0)
        assert torch.allclose(torch.einsum("chw,hw->c", feats, wts), want, atol=1e-10)
    assert not roi_weights((-50.0, -50.0), 5.0, (5, 7), (W, H)).any()  # off the image


@pytest.fixture
def one_thread():
    """One intra-op thread: parallel CPU reductions (oneDNN's weight gradients) may split
    work by timing, which would make two identical runs differ in the last bit."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def test_training_writes_checkpoints_and_resumes_identically(tiny, tmp_path, one_thread,
                                                             backbone_weights):
    full = train(config(tiny, tmp_path / "full"))
    for name in ("epoch_000", "epoch_001", "best"):
        assert (tmp_path / "full" / f"{name}.safetensors").exists()
        assert (tmp_path / "full" / f"{name}.json").exists()
    log = [json.loads(x) for x in (tmp_path / "full" / "log.jsonl").read_text().splitlines()]
    assert [e["epoch"] for e in log] == [0, 1]
    assert "proto_coarse" in log[1]["losses"] and "proto_coarse" not in log[0]["losses"]
    # stop after one epoch, then resume to two
    train(config(tiny, tmp_path / "part", epochs=1))
    resumed = train(config(tiny, tmp_path / "part"), resume=True)
    a = load_file(str(tmp_path / "full" / "epoch_001.safetensors"))
    b = load_file(str(tmp_path / "part" / "epoch_001.safetensors"))
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert resumed["test"] == full["test"]


def test_training_on_a_middle_blocks_keys(tiny, tmp_path, one_thread, backbone_weights):
    """--key-block 6: the features are that block's keys (cached apart from the last
    block's), the checkpoint says so, a fine-tune from it and a predictor read them too."""
    from gaafdex_core.predict import Predictor

    last = train(config(tiny, tmp_path / "last", epochs=1))
    mid = train(config(tiny, tmp_path / "mid", epochs=1, key_block=6))
    assert mid["test"] != last["test"]  # other features, another model
    ck = load_checkpoint(tmp_path / "mid" / "best")
    assert ck.key_block == 6 and ck.meta["train_config"]["key_block"] == 6
    assert load_checkpoint(tmp_path / "last" / "best").key_block == 12
    train(config(tiny, tmp_path / "fine", epochs=1), init=str(tmp_path / "mid" / "best"))
    assert load_checkpoint(tmp_path / "fine" / "best").key_block == 6
    pred = Predictor(tmp_path / "fine" / "best")
    assert pred.backbone.key_block == 6 and pred.backbone_id.endswith(":keys6")


def test_ddp_two_gloo_processes(tiny, tmp_path, backbone_weights):
    train(config(tiny, tmp_path / "warm", epochs=1))  # fill the feature cache
    env = dict(os.environ, GAAFDEX_CACHE=str(tiny / "cache"), OMP_NUM_THREADS="1")
    import socket

    with socket.socket() as sock:  # a free port for the rendezvous
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2",
           "--master_addr", "127.0.0.1", "--master_port", str(port),
           "-m", "gaafdex_core.cli", "train", "--data",
           str(tiny / "data"), "--out", str(tmp_path / "ddp"), "--epochs", "1",
           "--batch-size", "2", "--cache", str(tiny / "cache"), "--quiet", "--image-size", "112",
           "--resize", "140", "--width", "32", "--val-every", "2"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env, cwd=REPO)
    assert proc.returncode == 0, proc.stderr[-3000:]
    ck = load_checkpoint(tmp_path / "ddp" / "epoch_000")
    assert ck.meta["epoch"] == 0 and np.isfinite(ck.meta["metrics"]["KLD"])


def test_checkpoint_errors(tmp_path):
    heads = GAAFDexHeads(HeadsConfig(width=32))
    stem = save_checkpoint(tmp_path / "ok", heads, backbone="dinov2_vits14", image_size=224,
                           meta={"epoch": 0}, half=True)
    back = load_checkpoint(stem)
    assert back.heads.config.width == 32 and back.key_block == 12
    assert "key_block" not in json.loads(stem.with_suffix(".json").read_text())
    mid = save_checkpoint(tmp_path / "mid", heads, backbone="dinov2_vits14", image_size=224,
                          meta={"epoch": 0}, key_block=8)
    assert load_checkpoint(mid).key_block == 8
    (tmp_path / "ok.safetensors").write_bytes(b"\x00" * 40)  # corrupt
    with pytest.raises(InputError, match=r"ok.safetensors: expected a safetensors file"):
        load_checkpoint(stem)
    save_checkpoint(tmp_path / "other", heads, backbone="dinov2_vits14", image_size=224,
                    meta={"epoch": 0})
    meta = json.loads((tmp_path / "other.json").read_text())
    meta["architecture"] = "some-other-net"
    (tmp_path / "other.json").write_text(json.dumps(meta))
    with pytest.raises(InputError, match="field 'architecture'"):
        load_checkpoint(tmp_path / "other")
    meta["architecture"] = "gaafdex-heads-v1"
    meta["key_block"] = 0
    (tmp_path / "other.json").write_text(json.dumps(meta))
    with pytest.raises(InputError, match=r"other.json: field 'key_block': expected a backbone "
                                         r"block 1 … 12, got 0"):
        load_checkpoint(tmp_path / "other")
    del meta["key_block"]
    meta["heads"]["width"] = 64  # tensors of another size
    (tmp_path / "other.json").write_text(json.dumps(meta))
    with pytest.raises(InputError, match=r"other.safetensors: field 'exo_branch.0.weight'"):
        load_checkpoint(tmp_path / "other")


def test_cli_train_errors(tmp_path, capsys):
    assert main(["train", "--data", str(tmp_path / "nope"), "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope" in err[0]


def test_the_config_validates_itself_and_the_flags_come_from_it(tmp_path, capsys):
    import dataclasses

    from gaafdex_core.cli import build_parser

    with pytest.raises(InputError, match="field 'epochs': expected a positive integer, got 0"):
        TrainConfig(data="d", out="o", epochs=0)
    with pytest.raises(InputError, match="field 'lr'"):
        TrainConfig(data="d", out="o", lr=-1.0)
    with pytest.raises(InputError, match="field 'backbone'"):
        TrainConfig(data="d", out="o", backbone="resnet")
    with pytest.raises(InputError, match="field 'key_block': expected a backbone block"):
        TrainConfig(data="d", out="o", key_block=13)
    cfg = TrainConfig(data="d", out="o")
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.width = 3  # type: ignore[misc]
    args = build_parser().parse_args(["train", "--data", "d", "--out", "o"])
    assert TrainConfig(**{f.name: getattr(args, f.name)
                          for f in dataclasses.fields(TrainConfig)}) == cfg
    args = build_parser().parse_args(["train", "--data", "d", "--out", "o", "--fp32",
                                      "--quiet", "--lam", "0.1"])
    assert not args.bf16 and not args.progress and args.lam == 0.1
    assert main(["train", "--data", "d", "--out", str(tmp_path / "r"), "--epochs", "0"]) == 2
    assert "field 'epochs'" in capsys.readouterr().err


def test_the_paper_image_pipeline_in_feature_space_and_the_validation_split():
    from gaafdex_core.data.fah import FAHImage
    from gaafdex_core.losses import class_concentration_loss
    from gaafdex_core.model.features import cached_side, cached_size, crop_cells, crop_grid
    from gaafdex_core.train_data import crop_offsets, validation_split

    assert (cached_side(512, 14), crop_cells(448, 14)) == (518, 32)  # 37 cells, 32 cropped
    assert (cached_side(512, 16), crop_cells(448, 16)) == (512, 28)
    # LOCATE's Resize(512): the shorter side 512, the aspect kept (640 × 480 → 683 × 512)
    assert cached_size(512, 14, 640 / 480) == (686, 518)  # 49 × 37 cells
    assert cached_size(512, 14, 480 / 640) == (518, 686)
    assert cached_size(512, 14, None) == (518, 518)
    offsets = crop_offsets((49 - 32 + 1, 37 - 32 + 1), (500, 3), torch.Generator())
    assert offsets.shape == (500, 3, 2)
    assert offsets[..., 0].max() == 17 and offsets[..., 1].max() == 5 and offsets.min() == 0
    x = torch.arange(2 * 3 * 6 * 6, dtype=torch.float32).view(2, 3, 6, 6)
    out = crop_grid(x, torch.tensor([[1, 2], [0, 0]]), 4)
    assert out.shape == (2, 3, 4, 4)
    assert torch.equal(out[0], x[0, :, 2:6, 1:5]) and torch.equal(out[1], x[1, :, :4, :4])
    ego = ([FAHImage(Path(f"a{i}.jpg"), "press", "drill") for i in range(25)]
           + [FAHImage(Path(f"b{i}.jpg"), "hold", "cup") for i in range(5)])
    train_part, val = validation_split(ego, 10)
    assert [im.path.name for im in val] == ["a9.jpg", "a19.jpg"]
    assert len(train_part) == 28 and not set(val) & set(train_part)
    # the paper's concentration loss: per class, summed over the classes
    yy, xx = torch.meshgrid(torch.arange(16.0), torch.arange(16.0), indexing="ij")
    peak = torch.exp(-((xx - 8) ** 2 + (yy - 5) ** 2) / 4.0)
    spread = torch.exp(-((xx - 8) ** 2 + (yy - 5) ** 2) / 60.0)
    one = class_concentration_loss(peak[None, None])
    assert one < class_concentration_loss(spread[None, None])
    assert class_concentration_loss(torch.stack([peak, peak])[None]) == pytest.approx(2 * one)


@pytest.fixture(scope="module")
def negatives(tmp_path_factory):
    """Six negative crops and their manifest."""
    from gaafdex_core.data.synth.negatives import generate_negatives

    out = tmp_path_factory.mktemp("negatives")
    manifest = generate_negatives(out, count=6, seed=5, progress=False)
    return out, manifest


def test_training_views_keep_the_aspect_unless_squashed(tiny, tmp_path, one_thread,
                                                        backbone_weights):
    from gaafdex_core.train_data import epoch_plan, prepare

    kept, _ = prepare(config(tiny, tmp_path / "a"))  # 640 × 480 at 140: 182 × 140 px
    squashed, _ = prepare(config(tiny, tmp_path / "b", resize_aspect="squash"))
    assert (kept.full, squashed.full, kept.crop) == ((13, 10), (10, 10), 8)
    assert kept.ego_feats.keys.shape[-2:] == (10, 13) and kept.exo_roi.shape[-2:] == (10, 13)
    hands = kept.exo_roi.flatten(2).sum(-1)  # each view's weights sum to 1 (or 0: no hand)
    assert torch.allclose(hands[hands > 0], torch.ones(1)) and (hands > 0).any()
    plan = epoch_plan(kept, config(tiny, tmp_path / "a"), 0)
    assert plan["exo_crop"][..., 0].max() <= 5 and plan["exo_crop"][..., 1].max() <= 2
    with pytest.raises(InputError, match="resize_aspect"):
        config(tiny, tmp_path / "c", resize_aspect="stretch")


def test_negative_crops_hold_no_tool_and_are_deterministic(negatives, tiny, tmp_path, capsys):
    from gaafdex_core.data.synth.negatives import MANIFEST, negative_images

    folder, manifest = negatives
    paths = negative_images(folder)
    assert [p.name for p in paths] == [f"neg_{i:05d}.jpg" for i in range(6)]
    assert all(c["on_tool"] <= 0.01 for c in manifest["crops"])
    assert manifest["scenes"] >= 1 and manifest["look"] == "real"
    for c in manifest["crops"]:  # the crop prediction would take of the candidate's box
        u0, v0, u1, v1 = c["box"]
        cu0, cv0, cu1, cv1 = c["crop"]
        assert cu0 <= u0 < u1 <= cu1 and cv0 <= v0 < v1 <= cv1
        assert cu1 - cu0 == cv1 - cv0  # square
    assert main(["synth", "negatives", "--out", str(tmp_path / "again"), "--count", "6",
                 "--seed", "5", "--quiet"]) == 0
    assert "wrote 6 negative crops" in capsys.readouterr().out
    again = negative_images(tmp_path / "again")
    assert all(a.read_bytes() == b.read_bytes() for a, b in zip(paths, again, strict=True))
    assert main(["synth", "negatives", "--out", str(tmp_path / "none"), "--count", "0"]) == 2
    assert "field 'count'" in capsys.readouterr().err
    (tmp_path / "again" / "neg_00003.jpg").unlink()
    with pytest.raises(InputError, match=r"neg_00003\.jpg"):
        negative_images(tmp_path / "again")
    (tmp_path / "again" / MANIFEST).write_text('{"crops": [{"file": "../x.jpg"}]}')
    with pytest.raises(InputError, match=r"crops\[0\]\.file"):
        negative_images(tmp_path / "again")
    # training checks the folder before it computes any feature
    assert main(["train", "--data", str(tiny / "data"), "--out", str(tmp_path / "run"),
                 "--negatives", str(tmp_path / "nowhere"), "--quiet"]) == 2
    assert f"{tmp_path / 'nowhere' / MANIFEST}: expected an existing JSON file" in \
        capsys.readouterr().err


def test_training_on_negatives_makes_them_favour_no_task(tiny, negatives, tmp_path,
                                                         backbone_weights):
    """The outlier-exposure loss is trained, and the negatives' task probabilities end
    flatter than without it (the same run otherwise)."""
    from gaafdex_core.data.synth.negatives import negative_images
    from gaafdex_core.io import read_color
    from gaafdex_core.model.backbone import load_backbone
    from gaafdex_core.model.inference import images_keys

    folder, _ = negatives
    # a model confident on its tasks; without BatchNorm in P(): a tiny run's running
    # statistics are far from its batches', so in eval mode with them the negatives' excess
    # is noise (0.5 to 3 times the plain run's, by thread count and image pipeline)
    fast = dict(epochs=8, optimizer="adamw", lr=3e-3, norm=False)
    train(config(tiny, tmp_path / "plain", **fast))
    train(config(tiny, tmp_path / "oe", negatives=str(folder), negative_weight=1.0, **fast))
    log = [json.loads(x) for x in (tmp_path / "oe" / "log.jsonl").read_text().splitlines()]
    assert all(e["losses"]["negative_oe"] > 0 for e in log)
    assert "negative_oe" not in json.loads(
        (tmp_path / "plain" / "log.jsonl").read_text().splitlines()[0])["losses"]
    backbone = load_backbone("dinov2_vits14")
    images = [read_color(p) for p in negative_images(folder)]
    keys = images_keys(backbone, images, image_size=112, device="cpu", autocast=False)
    from gaafdex_core.losses import outlier_exposure_loss

    uniform = np.log(len(TASKS))  # the loss of logits that favour no task
    excess = {}
    for run in ("plain", "oe"):
        heads = load_checkpoint(tmp_path / run / "epoch_007").heads.float().eval()
        with torch.no_grad():
            out = heads.ego(keys, torch.zeros(len(keys), dtype=torch.long))
        excess[run] = [float(outlier_exposure_loss(out[k])) - uniform
                       for k in ("coarse_logits", "fine_logits")]
    print(excess)
    assert sum(excess["oe"]) < 0.2 * sum(excess["plain"]), excess


def test_task_score_rules():
    from gaafdex_core.model.inference import SCORE_RULES, task_scores

    torch.manual_seed(0)
    heads = GAAFDexHeads(HeadsConfig(dim=384, width=32)).eval()
    task = torch.tensor([0, 3, 5])
    with torch.no_grad():
        out = heads.ego(torch.randn(3, 384, 8, 8), task)
    c, f = out["coarse_logits"], out["fine_logits"]
    rows = torch.arange(3)
    expect = {"probability": (c.softmax(1)[rows, task] + f.softmax(1)[rows, task]) / 2,
              "logit": (c[rows, task] + f[rows, task]) / 2,
              "peak": (out["coarse_task_cam"].flatten(1).amax(1)
                       + out["fine_task_cam"].flatten(1).amax(1)) / 2}
    assert set(SCORE_RULES) == set(expect)
    for rule, value in expect.items():
        assert torch.allclose(task_scores(out, task, rule), value), rule
    with pytest.raises(ValueError, match="score rule 'energy'"):
        task_scores(out, task, "energy")


def test_locates_optimiser_groups_and_step_schedule(tmp_path):
    from gaafdex_core.train import make_optimizer, set_epoch_lr

    heads = GAAFDexHeads(HeadsConfig(width=32, gesture_head="fc", mlp="locate", norm=True))
    cfg = TrainConfig(data=str(tmp_path), out=str(tmp_path / "run"), lr=1e-3)
    assert cfg.optimizer == "locate" and cfg.epochs == 15 and cfg.mlp == "locate"
    opt = make_optimizer(heads, cfg)
    assert all(g["nesterov"] and g["momentum"] == 0.9 for g in opt.param_groups)
    scale_of = {id(p): g["lr_scale"] for g in opt.param_groups for p in g["params"]}
    want = {"proj.fc1.weight": 10, "proj.fc1.bias": 20, "fine_cls.weight": 10,
            "coarse_cls.bias": 20, "gesture.weight": 10, "proj.norm.weight": 1,
            "proj.norm.bias": 2, "ego_branch.0.weight": 1, "ego_branch.0.bias": 2,
            "ego_branch.1.weight": 1}  # (the BatchNorm after the first conv)
    params = dict(heads.named_parameters())
    assert len(scale_of) == len(params)  # every parameter in one group
    for name, scale in want.items():
        assert scale_of[id(params[name])] == scale, name
    for epoch, decay in ((0, 1.0), (4, 1.0), (5, 0.1), (10, 0.01), (14, 0.01)):
        set_epoch_lr(opt, cfg, epoch)
        for g in opt.param_groups:
            assert g["lr"] == pytest.approx(1e-3 * g["lr_scale"] * decay)


def test_the_shared_mlp_is_locates_and_an_older_checkpoint_keeps_its_own(tmp_path):
    locate = GAAFDexHeads(HeadsConfig(width=32, mlp="locate")).proj
    assert isinstance(locate.norm, torch.nn.LayerNorm) and locate.fc1.out_features == 4 * 384
    ours = GAAFDexHeads(HeadsConfig(width=32, mlp="ours")).proj
    assert isinstance(ours.norm, torch.nn.Identity) and ours.fc1.out_features == 384
    stem = save_checkpoint(tmp_path / "old", GAAFDexHeads(HeadsConfig(width=32)),
                           backbone="dinov2_vits14", image_size=224, meta={})
    meta = json.loads(stem.with_suffix(".json").read_text())
    del meta["heads"]["mlp"]  # written before the option existed
    stem.with_suffix(".json").write_text(json.dumps(meta))
    assert load_checkpoint(stem).heads.config.mlp == "ours"
    meta["heads"]["mlp"] = "transformer"
    stem.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(InputError, match="heads"):
        load_checkpoint(stem)


def test_centred_keys_let_the_prototype_loss_act(tiny, tmp_path, one_thread, backbone_weights):
    """The key projection's bias dominates every key, so in the frozen keys' space the cosine
    margin is met by construction (L_cos = 0); without it the loss acts."""
    losses = {}
    for space in ("frozen", "frozen-centred"):
        # the soft PartSelect never rejects, so every sample has a coarse prototype to measure
        # (LOCATE's may reject all of a tiny run's few samples; the CAM-weighted mean, close
        # to the embedding's own mean, clears the margin even without the bias)
        train(config(tiny, tmp_path / space, proto_space=space, optimizer="sgd",
                     part_select="soft"))
        log = [json.loads(x) for x in (tmp_path / space / "log.jsonl").read_text().splitlines()]
        losses[space] = log[1]["losses"].get("proto_coarse", 0.0)
    assert losses["frozen"] == 0.0
    assert losses["frozen-centred"] > 0.0
