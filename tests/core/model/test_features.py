import cv2
import numpy as np
import pytest
import torch

from gaafdex_core.model import features
from gaafdex_core.model.backbone import load_dinov2_vits14


@pytest.fixture(scope="module")
def images(tmp_path_factory):
    root = tmp_path_factory.mktemp("imgs")
    rng = np.random.default_rng(3)
    paths = []
    for i in range(5):
        p = root / f"{i}.png"
        cv2.imwrite(str(p), rng.integers(0, 255, (30, 40, 3), dtype=np.uint8))
        paths.append(p)
    return paths


def test_a_stopped_extraction_resumes_at_its_last_whole_block(images, tmp_path, monkeypatch,
                                                              backbone_weights):
    vit = load_dinov2_vits14()
    size = (42, 28)
    want = features.extract_features(vit, images, size=size, views=2)
    assert want.keys.shape == (5, 2, vit.dim, 2, 3)
    real, calls, stop = features.extract_features, [], [True]

    class SessionEndedError(Exception):
        pass

    def stops_at_the_third_block(*args, **kw):
        calls.append(len(args[1]))
        if stop and len(calls) == 3:
            stop.clear()
            raise SessionEndedError  # the session ends mid-block
        return real(*args, **kw)

    monkeypatch.setattr(features, "extract_features", stops_at_the_third_block)
    kw = dict(size=size, views=2, cache_root=tmp_path, block=2)
    with pytest.raises(SessionEndedError):
        features.cached_features(vit, "vits14", images, **kw)
    blocks_dir = next(tmp_path.glob("*.blocks"))
    blocks = sorted(p.name for p in blocks_dir.iterdir())
    assert blocks == ["0000000_2.safetensors", "0000002_2.safetensors"]
    assert not list(tmp_path.glob("*.safetensors"))
    (blocks_dir / blocks[1]).write_bytes(b"cut short")  # a block the stop left unreadable
    calls.clear()
    got = features.cached_features(vit, "vits14", images, **kw)
    assert calls == [2, 1]  # the unreadable block and the last one are computed again
    assert torch.equal(got.keys, want.keys) and torch.equal(got.attention, want.attention)
    assert not list(tmp_path.glob("*.blocks")) and len(list(tmp_path.glob("*.safetensors"))) == 1
    calls.clear()
    again = features.cached_features(vit, "vits14", images, **kw)
    assert calls == [] and torch.equal(again.keys, want.keys)
    next(tmp_path.glob("*.safetensors")).write_bytes(b"\0" * 16)  # a corrupt cache file
    fresh = features.cached_features(vit, "vits14", images, **kw)
    assert calls == [2, 2, 1] and torch.equal(fresh.keys, want.keys)
