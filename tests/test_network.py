"""SymmetryNet's shapes, its principal-frame option and its building blocks."""

from __future__ import annotations

from itertools import pairwise

import torch
from scipy.spatial.transform import Rotation

from symlit.geometry import normal_angle_deg, principal_frame
from symlit.model.cnn import PSPEmbedding
from symlit.model.network import PointBatchNorm, PointHead, SymmetryNet, joint_point_heads


def small_net(
    principal_axes: bool,
    plane_proposals: int = 0,
    class_embedding: int = 4,
    batch_norm: bool = False,
    axes: bool = False,
) -> SymmetryNet:
    torch.manual_seed(0)
    cnn = PSPEmbedding(8, [8, 16], 1, 16, [1, 2], 16)
    net = SymmetryNet(
        4,
        cnn,
        point_widths=(16, 16, 32, 64),
        head_widths=(32,),
        per_class_heads=True,
        class_embedding=class_embedding,
        neighbours=8,
        use_color=True,
        principal_axes=principal_axes,
        length_unit=0.003,
        plane_proposals=plane_proposals,
        global_pool="mean",
        batch_norm=batch_norm,
        axes=axes,
    )
    return net.eval()


def inputs(seed: int = 0):
    generator = torch.Generator().manual_seed(seed)
    # An elongated, skewed blob: distinct principal axes with well-defined signs.
    points = torch.randn(2, 200, 3, generator=generator) * torch.tensor([0.06, 0.03, 0.01])
    points = points + 0.3 * points.pow(2) + torch.tensor([0.1, 0.0, 0.8])
    rgb = torch.randn(2, 3, 32, 32, generator=generator)
    choose = torch.randint(32 * 32, (2, 200), generator=generator)
    return points, rgb, choose, torch.tensor([1, 3])


def test_principal_frame_is_orthogonal_and_follows_rotations():
    points = inputs()[0]
    centred = points - points.mean(1, keepdim=True)
    frame = principal_frame(centred)
    assert torch.allclose(frame.transpose(1, 2) @ frame, torch.eye(3).expand(2, 3, 3), atol=1e-5)
    rotation = torch.tensor(Rotation.random(random_state=1).as_matrix(), dtype=torch.float32)
    rotated_frame = principal_frame(centred @ rotation.T)
    assert torch.allclose(centred @ frame, (centred @ rotation.T) @ rotated_frame, atol=1e-5)


def run_rotated(net: SymmetryNet, seed: int):
    """The network's outputs on :func:`inputs` and on the cloud rotated about its centroid."""
    points, rgb, choose, class_id = inputs()
    rotation = torch.tensor(Rotation.random(random_state=seed).as_matrix(), dtype=torch.float32)
    centre = points.mean(1, keepdim=True)
    rotated = (points - centre) @ rotation.T + centre
    with torch.no_grad():
        plain = net(points, rgb, choose, class_id)
        turned = net(rotated, rgb, choose, class_id)
    return plain, turned, rotation, centre


def test_principal_axes_make_the_network_rotation_equivariant():
    plain, turned, rotation, _ = run_rotated(small_net(principal_axes=True), seed=2)
    assert torch.allclose(plain["onplane_logits"], turned["onplane_logits"], atol=1e-4)
    assert torch.allclose(plain["normals"] @ rotation.T, turned["normals"], atol=1e-4)
    # Without the option the network sees a different cloud.
    plain, turned, _, _ = run_rotated(small_net(principal_axes=False), seed=2)
    assert not torch.allclose(plain["onplane_logits"], turned["onplane_logits"], atol=1e-4)
    assert plain["normals"].shape == (2, 200, 3) and plain["onplane_logits"].shape == (2, 200)


def test_plane_proposals_are_unit_planes_that_follow_rotations():
    net = small_net(principal_axes=True, plane_proposals=3)
    plain, turned, rotation, centre = run_rotated(net, seed=3)
    normals, on_plane = plain["proposal_normals"], plain["proposal_points"]
    assert normals.shape == (2, 3, 3) and on_plane.shape == (2, 3, 3)
    assert torch.allclose(normals.norm(dim=-1), torch.ones(2, 3), atol=1e-5)
    assert torch.allclose(normals @ rotation.T, turned["proposal_normals"], atol=1e-4)
    assert torch.allclose(
        (on_plane - centre) @ rotation.T + centre, turned["proposal_points"], atol=1e-5
    )
    assert torch.allclose(plain["onplane_logits"], turned["onplane_logits"], atol=1e-4)


def test_the_axis_head_adds_outputs_that_follow_rotations_and_changes_nothing_else():
    """With axes the network holds the same other parameters (drawn first) and gives the
    same plane outputs; the axis directions and foot offsets turn with the cloud."""
    plain_net = small_net(True, plane_proposals=2, batch_norm=True)
    axis_net = small_net(True, plane_proposals=2, batch_norm=True, axes=True)
    plain_state, axis_state = plain_net.state_dict(), axis_net.state_dict()
    assert set(axis_state) - set(plain_state) and set(plain_state) < set(axis_state)
    assert all(torch.equal(plain_state[key], axis_state[key]) for key in plain_state)
    assert not any(key.startswith("axis_head") for key in plain_state)
    plain, turned, rotation, _ = run_rotated(axis_net, seed=4)
    without = run_rotated(plain_net, seed=4)[0]
    for key in without:
        assert torch.equal(plain[key], without[key]), key
    assert plain["axis_logits"].shape == (2, 200) and plain["axis_feet"].shape == (2, 200, 3)
    assert torch.allclose(plain["axis_directions"].norm(dim=-1), torch.ones(2, 200), atol=1e-5)
    assert torch.allclose(plain["axis_logits"], turned["axis_logits"], atol=1e-4)
    assert torch.allclose(
        plain["axis_directions"] @ rotation.T, turned["axis_directions"], atol=1e-4
    )
    assert torch.allclose(plain["axis_feet"] @ rotation.T, turned["axis_feet"], atol=1e-6)


def test_point_head_equals_an_mlp_on_the_broadcast_concatenation():
    torch.manual_seed(0)
    head = PointHead(5, 7, [6, 4], 2)
    point_features, sample_features = torch.randn(3, 10, 5), torch.randn(3, 7)
    joined = torch.cat([point_features, sample_features[:, None].expand(-1, 10, -1)], dim=-1)
    first = torch.cat([head.point_input.weight, head.sample_input.weight], dim=1)
    hidden = torch.relu(joined @ first.T + head.point_input.bias)
    expected = head.layers(hidden)
    assert torch.allclose(head(point_features, sample_features), expected, atol=1e-6)
    # Initialised like one layer of fan-in 12.
    assert float(first.abs().max()) <= 1 / 12**0.5


def test_joint_heads_equal_the_heads_one_by_one_with_their_gradients():
    import copy

    torch.manual_seed(0)
    heads = [PointHead(9, 7, [6, 4], 2, batch_norm=True), PointHead(9, 7, [5, 3], 6, True)]
    apart = copy.deepcopy(heads)
    point_features = torch.randn(3, 40, 9, requires_grad=True)
    sample_features = torch.randn(3, 7, requires_grad=True)
    joint = joint_point_heads(heads, point_features, sample_features)
    weights = torch.randn(3, 40, 2), torch.randn(3, 40, 6)
    sum((out * w).sum() for out, w in zip(joint, weights, strict=True)).backward()
    joint_grads = [point_features.grad.clone(), sample_features.grad.clone()]
    point_features.grad = sample_features.grad = None
    one_by_one = [head(point_features, sample_features) for head in apart]
    sum((out * w).sum() for out, w in zip(one_by_one, weights, strict=True)).backward()
    for a, b in zip(joint, one_by_one, strict=True):
        torch.testing.assert_close(a, b)
    torch.testing.assert_close(joint_grads, [point_features.grad, sample_features.grad])
    for fused, single in zip(heads, apart, strict=True):
        for (name, a), b in zip(fused.named_parameters(), single.parameters(), strict=True):
            torch.testing.assert_close(a.grad, b.grad, msg=name)
        torch.testing.assert_close(fused.input_norm.running_var, single.input_norm.running_var)


def test_the_network_on_a_fixed_batch_equals_its_heads_run_one_by_one(monkeypatch):
    import copy

    import symlit.model.network as network

    net = small_net(True, plane_proposals=2, class_embedding=4, batch_norm=True).train()
    reference = copy.deepcopy(net)
    points, rgb, choose, class_id = inputs()

    def loss(outputs):
        return outputs["onplane_logits"].sum() + (outputs["normals"] * 0.3).sum()

    out = net(points, rgb, choose, class_id)
    loss(out).backward()
    monkeypatch.setattr(
        network, "joint_point_heads", lambda heads, p, s: [head(p, s) for head in heads]
    )
    expected = reference(points, rgb, choose, class_id)
    loss(expected).backward()
    for key in out:
        torch.testing.assert_close(out[key], expected[key], msg=key)
    # Gradients equal up to float32 summation order: relative to the largest one.
    scale = max(float(p.grad.abs().max()) for p in reference.parameters())
    for (name, a), b in zip(net.named_parameters(), reference.parameters(), strict=True):
        error = float((a.grad - b.grad).abs().max())
        assert error <= 2e-6 * scale, (name, error, scale)


def test_point_batch_norm_normalises_over_all_points_of_the_batch():
    features = torch.randn(4, 50, 6) * 3 + 2
    norm = PointBatchNorm(6).train()
    reference = torch.nn.BatchNorm1d(6).train()
    expected = reference(features.transpose(1, 2)).transpose(1, 2)
    assert torch.allclose(norm(features), expected, atol=1e-5)
    assert torch.allclose(norm.running_mean, reference.running_mean)


def test_per_class_heads_select_the_sample_class_and_batch_norm_runs():
    net = small_net(True, plane_proposals=2, class_embedding=0, batch_norm=True)
    points, rgb, choose, _ = inputs()
    with torch.no_grad():
        by_class = [net(points, rgb, choose, torch.tensor([c, c])) for c in (1, 2, 3, 4)]
    # The class only selects a head (no class embedding): the proposals do not change.
    assert torch.equal(by_class[0]["proposal_normals"], by_class[3]["proposal_normals"])
    for first, second in pairwise(by_class):
        assert not torch.allclose(first["onplane_logits"], second["onplane_logits"])
    mixed = net(points, rgb, choose, torch.tensor([2, 4]))
    assert torch.allclose(mixed["onplane_logits"][0], by_class[1]["onplane_logits"][0])
    assert torch.allclose(mixed["normals"][1], by_class[3]["normals"][1])


def test_mixed_precision_outputs_float32_close_to_full_precision():
    net = small_net(principal_axes=True, plane_proposals=3, batch_norm=True)
    points, rgb, choose, class_id = inputs()
    with torch.no_grad():
        full = net(points, rgb, choose, class_id)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            mixed = net(points, rgb, choose, class_id)
    assert {key: value.dtype for key, value in mixed.items()} == dict.fromkeys(full, torch.float32)
    # bfloat16 keeps about 3 significant digits in the learned layers.
    assert torch.allclose(mixed["onplane_logits"], full["onplane_logits"], rtol=0.05, atol=0.05)
    assert float(normal_angle_deg(mixed["normals"], full["normals"]).max()) < 3.0
    assert float(normal_angle_deg(mixed["proposal_normals"], full["proposal_normals"]).max()) < 3.0


def test_default_precision_is_what_the_trainer_config_resolves_to():
    from hydra import compose, initialize_config_dir

    from symlit.paths import CONFIG_DIR
    from symlit.resolvers import default_precision

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("config")
    assert cfg.trainer.precision == default_precision()
    assert default_precision() in ("bf16-mixed", "32-true")


def test_compiling_keeps_the_parameter_names_or_warns_without_a_compiler(monkeypatch, caplog):
    import logging

    from symlit.model import module

    net = small_net(True)
    names = list(net.state_dict())
    monkeypatch.setattr(module.shutil, "which", lambda name: None)
    with caplog.at_level(logging.WARNING):
        assert not module.compile_in_place(net)
    assert "no C++ compiler" in caplog.text and net._compiled_call_impl is None
    monkeypatch.undo()
    if module.shutil.which("c++") or module.shutil.which("g++"):
        assert module.compile_in_place(net)
        assert net._compiled_call_impl is not None  # compiled lazily, at the first call
        assert list(net.state_dict()) == names  # checkpoints load either way
