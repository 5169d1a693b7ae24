"""Shipped weights: registry sha256 checked, strict load on CPU, local paths override."""

import pytest
import torch

from calib.errors import WeightsError
from calib.model import api, registry
from calib.model.config import get_config
from calib.model.network import build_network
from calib.pipeline import RunConfig
from calib.runner import method_record


def test_shipped_weights_match_registry_and_load_strict():
    entry = registry.REGISTRY[registry.DEFAULT_WEIGHTS]
    path = registry.WEIGHTS_DIR / entry["file"]
    assert path.stat().st_size < 30e6
    assert registry.sha256_of(path) == entry["sha256"]
    est = api.load_estimator()
    assert est.sha256 == entry["sha256"] and est.cfg.name == entry["config"]
    method = method_record(est, None, RunConfig())  # what calibration.yaml records of them
    assert method["weights"] == registry.DEFAULT_WEIGHTS and method["sha256"] == entry["sha256"]
    state = torch.load(path, map_location="cpu", weights_only=True)
    for k, v in est.net.state_dict().items():  # every tensor came from the file
        assert torch.equal(v, state["model"][k])


def _save(tmp_path, cfg_name="tiny", drop=None):
    net = build_network(get_config(cfg_name))
    sd = net.state_dict()
    if drop:
        sd.pop(drop)
    p = tmp_path / "w.pt"
    torch.save({"config": net.cfg.to_dict(), "model": sd}, p)
    return p, net


def test_sha256_mismatch_is_refused(tmp_path, monkeypatch):
    p, _ = _save(tmp_path)
    monkeypatch.setattr(registry, "WEIGHTS_DIR", tmp_path)
    monkeypatch.setattr(api, "WEIGHTS_DIR", tmp_path)
    monkeypatch.setitem(api.REGISTRY, "test-w", {"file": p.name, "version": 1, "config": "tiny",
                                                 "sha256": registry.sha256_of(p)})
    assert api.load_estimator("test-w").cfg.name == "tiny"
    data = bytearray(p.read_bytes())
    data[-100] ^= 0xFF  # one flipped byte
    p.write_bytes(bytes(data))
    with pytest.raises(WeightsError, match="sha256"):
        api.load_estimator("test-w")


def test_local_path_overrides_and_loads_strict(tmp_path):
    p, net = _save(tmp_path)
    est = api.load_estimator(str(p))
    assert torch.equal(est.net.state_dict()["prior_gain"], net.state_dict()["prior_gain"])
    q, _ = _save(tmp_path, drop="inview.0.weight")
    with pytest.raises(WeightsError, match="do not fit"):
        api.load_estimator(str(q))
    with pytest.raises(WeightsError, match="trained with config 'tiny'"):
        api.load_estimator(str(p), config="cpu")
    with pytest.raises(WeightsError, match="not found"):
        api.load_estimator(str(tmp_path / "missing.pt"))
