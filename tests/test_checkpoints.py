"""Loading checkpoints, among them those written before today's model keys existed."""

from __future__ import annotations

import hydra
import torch
from omegaconf import OmegaConf

from symlit.checkpoints import LEGACY_MODEL_DEFAULTS, load_module, with_legacy_defaults

from .conftest import compose_train

#: Keys today's model config has that early checkpoints do not (their network: the paper's).
NEWER_MODULE_KEYS = ("compile_network", "axes", "axis_weight", "axis_offset_scale", "pr_batches")
NEWER_NET_KEYS = ("principal_axes", "length_unit", "plane_proposals", "global_pool", "batch_norm")


def test_a_checkpoint_without_the_newer_keys_loads_with_their_former_meaning(tmp_path):
    today = OmegaConf.to_container(compose_train().model, resolve=True)
    stored = {key: value for key, value in today.items() if key not in NEWER_MODULE_KEYS}
    stored["net"] = {k: v for k, v in today["net"].items() if k not in (*NEWER_NET_KEYS, "axes")}
    torch.manual_seed(0)
    written = hydra.utils.instantiate(with_legacy_defaults(stored))
    path = tmp_path / "early.ckpt"
    torch.save({"state_dict": written.state_dict(), "model_config": stored}, path)
    module, _ = load_module(path)
    # The stored weights fit the network the defaults rebuild (strict loading), which is
    # the paper's: coordinates in metres, no principal frame, no proposals, mean pooling.
    for name, value in module.state_dict().items():
        assert torch.equal(value, written.state_dict()[name]), name
    legacy = LEGACY_MODEL_DEFAULTS["net"]
    assert (module.net.principal_axes, module.net.length_unit) == (False, legacy["length_unit"])
    assert module.net.global_pool == "mean" and module.net.proposal_head is None
    assert not module.axes and module.net.axis_head is None
    # Keys the stored config has are kept, today's values of the others not used.
    assert module.net.neighbours == today["net"]["neighbours"]
    assert today["net"]["principal_axes"] and today["net"]["global_pool"] == "max"


def test_the_legacy_defaults_fill_only_missing_keys():
    config = {"_target_": "x", "axes": True, "net": {"principal_axes": True}}
    filled = with_legacy_defaults(config)
    assert filled["axes"] is True and filled["net"]["principal_axes"] is True
    assert filled["axis_weight"] == LEGACY_MODEL_DEFAULTS["axis_weight"]
    assert filled["net"]["global_pool"] == LEGACY_MODEL_DEFAULTS["net"]["global_pool"]
    assert config == {"_target_": "x", "axes": True, "net": {"principal_axes": True}}
