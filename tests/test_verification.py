"""Verification of candidate planes against a depth image, and the paper preset."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from scipy.spatial.transform import Rotation

from symlit.axis_fusion import AxisFusionConfig
from symlit.class_prior import TemplateConfig
from symlit.data.samples import depth_window
from symlit.geometry import backproject, normal_angle_deg, plane_from_normal_point, project
from symlit.inference import RansacConfig, fuse_planes
from symlit.metrics import match_planes
from symlit.network_planes import InferenceConfig, class_plane_limits, detect_network
from symlit.paths import CONFIG_DIR
from symlit.testing import box_predictions
from symlit.verification import (
    ORIGIN_SCORES,
    PROPOSAL,
    TEMPLATE,
    TEMPLATE_CONSENSUS,
    VerificationConfig,
    calibrated_confidence,
    verify_planes,
)

INTRINSICS = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
SIZE = np.array([0.10, 0.06, 0.04])  # box sides, metres: its planes are x = 0, y = 0, z = 0
CENTRE = np.array([0.01, -0.02, 0.7])  # box centre, camera frame, metres (a wall at 1 m)


def inference_config(name: str) -> InferenceConfig:
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("evaluate", overrides=[f"inference={name}"])
    return instantiate(cfg.inference)


def box_view(seed: int, num_points: int = 1000, samples: int = 60):
    """A box in a random pose 0.7 m in front of a wall at 1 m, z-buffered from
    ``samples`` x ``samples`` points per face (at 60, the long sides' samples leave
    holes that show the back faces: an imperfect view).

    Returns:
        points (N, 3) of the box's pixels, its depth window and camera matrix, and the
        box's three camera-frame symmetry planes (3, 4).
    """
    rotation = Rotation.random(random_state=seed).as_matrix()
    centre = CENTRE
    grid = np.stack(np.meshgrid(*[np.linspace(-0.5, 0.5, samples)] * 2, indexing="ij"), -1)
    faces = []
    for axis in range(3):
        for side in (-0.5, 0.5):
            local = np.insert(grid.reshape(-1, 2), axis, side, axis=1) * SIZE
            faces.append(local)
    surface = np.concatenate(faces) @ rotation.T + centre
    depth = np.full((480, 640), 1.0)
    label = np.zeros((480, 640), dtype=bool)
    pixels = np.round(project(torch.from_numpy(surface), torch.from_numpy(INTRINSICS)).numpy())
    cols, rows = pixels[:, 0].astype(int), pixels[:, 1].astype(int)
    for col, row, z in sorted(zip(cols, rows, surface[:, 2], strict=True), key=lambda t: -t[2]):
        depth[row, col] = z
        label[row, col] = True
    rows, cols = np.nonzero(label)
    points = backproject(
        torch.from_numpy(cols.astype(np.float32)),
        torch.from_numpy(rows.astype(np.float32)),
        torch.from_numpy(depth[rows, cols].astype(np.float32)),
        torch.from_numpy(INTRINSICS.astype(np.float32)),
    )
    choice = torch.randperm(len(points), generator=torch.Generator().manual_seed(seed))
    window, camera = depth_window(depth, label, INTRINSICS, 64, 2.5)
    planes = plane_from_normal_point(
        torch.from_numpy(rotation.T.astype(np.float32)),
        torch.from_numpy(centre.astype(np.float32)).expand(3, 3),
    )
    return points[choice[:num_points]], torch.from_numpy(window), torch.from_numpy(camera), planes


def tilted(plane: torch.Tensor, degrees: float, shift: float) -> torch.Tensor:
    """The plane rotated about an in-plane axis through the box centre's projection onto
    it, then moved along its normal."""
    normal, offset = plane[:3], plane[3]
    centre = torch.tensor(CENTRE, dtype=plane.dtype)
    point = centre - (normal @ centre + offset) * normal
    helper = torch.tensor([0.0, 0.0, 1.0]) if normal[2].abs() < 0.9 else torch.tensor([1.0, 0, 0])
    axis = torch.nn.functional.normalize(torch.linalg.cross(normal, helper), dim=0)
    angle = math.radians(degrees)
    turned = normal * math.cos(angle) + torch.linalg.cross(axis, normal) * math.sin(angle)
    return plane_from_normal_point(turned, point + shift * normal)


def verify(
    points,
    window,
    camera,
    candidates,
    config: VerificationConfig,
    sources=None,
    scores=None,
    limits=None,
):
    """verify_planes on one object with uninformative network votes; the candidates
    (H, 4) are proposals without origin scores unless ``sources`` (H,) and ``scores``
    (:data:`ORIGIN_SCORES` names to (H,)) say otherwise; a model plane's consensus is 1
    unless ``scores`` gives :data:`TEMPLATE_CONSENSUS`."""
    count = candidates.shape[0]
    sources = torch.full((count,), PROPOSAL) if sources is None else sources
    scores = scores or {}
    return verify_planes(
        points[None],
        torch.full((1, points.shape[0]), 0.5),
        torch.nn.functional.normalize(torch.ones(1, points.shape[0], 3), dim=-1),
        candidates[None],
        torch.ones(1, count, dtype=torch.bool),
        sources[None],
        {
            name: scores.get(name, torch.full((count,), float(name == TEMPLATE_CONSENSUS)))[None]
            for name in (*ORIGIN_SCORES, TEMPLATE_CONSENSUS)
        },
        window[None],
        camera[None],
        config,
        torch.Generator().manual_seed(0),
        None if limits is None else torch.tensor([limits]),
    )


def test_the_depth_window_projects_points_onto_their_own_depth():
    points, window, camera, _ = box_view(0)
    pixels = project(points, camera).round().long()
    inside = (pixels >= 0).all(-1) & (pixels < 64).all(-1)
    assert bool(inside.all())  # the box lies well inside a window 2.5 times its size
    measured = window[pixels[:, 1], pixels[:, 0]]
    # Nearest-neighbour resampling: within the box's depth extent of the point's own depth.
    assert float((measured - points[:, 2]).abs().median()) < 0.01


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_verification_ranks_the_true_plane_above_wrong_ones(seed):
    config = inference_config("default").verification
    points, window, camera, planes = box_view(seed)
    true = planes[0]  # the plane across the longest side: its halves are 5 cm deep
    wrong = torch.stack([tilted(true, 35.0, 0.0), tilted(true, 0.0, 0.025)])
    candidates = torch.cat([true[None], wrong])
    unrefined = VerificationConfig(**{**config.__dict__, "fit_radii": []})
    _, _, features = verify(points, window, camera, candidates, unrefined)
    # The frame's evidence: the true plane mirrors more points onto the surface than either
    # wrong one (scored first, before the mirror-pair modes, which may be the box's other
    # planes), and hardly any into space the camera saw as empty; the tilted plane does.
    assert float(features.fit[0, 0]) > float(features.fit[0, 1:3].max())
    assert float(features.violation[0, 0]) < 0.05 < float(features.violation[0, 1])
    for settings in (unrefined, config):
        detected, _, _ = verify(points, window, camera, candidates, settings)
        # The best detection is the true plane, more confident than any other kept one.
        assert float(normal_angle_deg(detected.normals[0, 0], true[:3])) < 3.0
        assert float(detected.confidence[0, 0]) > float(detected.confidence[0, 1:].max())


def test_calibrated_confidence_is_higher_for_matching_candidates():
    """A fixed set: the true planes and wrong ones of five box views, refined and scored
    by the default config; matched by Table 1's rule (1 cm, 20 degrees)."""
    config = inference_config("default").verification
    confidences, labels = [], []
    for seed in range(5):
        points, window, camera, planes = box_view(seed)
        candidates = [planes]
        for plane in planes:
            candidates.append(torch.stack([tilted(plane, 30.0, 0.0), tilted(plane, 0.0, 0.03)]))
        candidates = torch.cat(candidates)
        _, scored, features = verify(points, window, camera, candidates, config)
        real = scored.mask[0]  # the padded slots (modes and turns not found) score nothing
        # No class model poses a plane of the box: its candidates take the other calibration.
        confidence = calibrated_confidence(features, config.calibration_without_model)[0]
        assert torch.allclose(confidence[real], scored.confidence[0, real])
        assert not scored.confidence[0, ~real].any()
        _, matched = match_planes(
            scored.normals,
            scored.points,
            scored.mask,
            planes[None, :, :3],
            (-planes[:, 3:] * planes[:, :3])[None],
            torch.ones(1, 3, dtype=torch.bool),
            20.0,
            torch.tensor([0.01]),
        )
        confidences.append(confidence[real])
        labels.append(matched[0, real, 0])
    confidence, label = torch.cat(confidences), torch.cat(labels)
    assert label.any() and (~label).any()
    # Ranking: the share of (matched, unmatched) pairs ordered right (the AUROC).
    ordered = (confidence[label][:, None] > confidence[~label][None]).double().mean()
    assert float(ordered) > 0.75
    # Without a class model no candidate has its agreement: confidences are low, but the
    # matching ones clearly higher.
    assert float(confidence[label].mean()) > 1.5 * float(confidence[~label].mean())


def detect_on_boxes(batch: int, num_points: int, seed: int, inference: str, limits=None):
    """detect_network's planes on network-style predictions for complete boxes
    (:func:`symlit.testing.box_predictions`), without depth readings (no free-space
    evidence). Returns the planes and the boxes' GT normals (B, 3, 3)."""
    points, confidence, normals, gt_normals, _ = box_predictions(batch, num_points, 5.0, seed)
    planes, _ = detect_network(
        points,
        {"onplane_logits": torch.logit(confidence), "normals": normals},
        torch.zeros(batch, 8, 8),
        torch.eye(3).expand(batch, 3, 3),
        inference_config(inference),
        torch.Generator().manual_seed(0),
        plane_limits=limits,
    )
    return planes, gt_normals


def test_paper_preset_is_the_ransac_fusion_unchanged():
    """inference=paper gives the three-step RANSAC's planes and confidences as they are: no
    verification, no class prior (the same draws as fuse_planes called alone)."""
    planes, _ = detect_on_boxes(2, 600, 3, "paper")
    points, confidence, normals, _, _ = box_predictions(2, 600, 5.0, 3)
    config = inference_config("paper")
    alone = fuse_planes(
        points, torch.sigmoid(torch.logit(confidence)), normals, config.ransac,
        generator=torch.Generator().manual_seed(0),
    )  # fmt: skip
    assert planes.mask.tolist() == alone.mask.tolist()
    assert bool(planes.mask[:, :2].all())
    torch.testing.assert_close(planes.normals, alone.normals)
    torch.testing.assert_close(planes.points, alone.points)
    torch.testing.assert_close(planes.confidence, alone.confidence)


def test_default_inference_keeps_perpendicular_confident_planes():
    """Network-style inputs on complete boxes: the default pipeline returns real planes,
    mutually perpendicular, with confidences in (0, 1]."""
    planes, gt_normals = detect_on_boxes(2, 800, 4, "default")
    assert bool(planes.mask[:, 0].all())
    assert bool(((planes.confidence > 0) & (planes.confidence <= 1))[planes.mask].all())
    for b in range(2):
        kept = planes.normals[b, planes.mask[b]]
        angles = normal_angle_deg(kept[:, None], kept[None])
        off_diagonal = angles[~torch.eye(len(kept), dtype=torch.bool)]
        assert bool((off_diagonal > 80).all())
        best = normal_angle_deg(planes.normals[b, 0], gt_normals[b]).min()
        assert float(best) < 5.0


@pytest.mark.parametrize("block", ["calibration", "calibration_without_model"])
def test_a_calibration_without_every_feature_is_refused(block):
    config = inference_config("default").verification
    broken = {**config.__dict__, block: {"bias": 0.0, "fit": 1.0}}
    with pytest.raises(ValueError, match=rf"verification\.{block} needs exactly the keys"):
        VerificationConfig(**broken)


def test_an_object_with_posed_model_planes_takes_the_model_calibration():
    """The same candidates score by ``calibration`` where one of them is a posed model
    plane and by ``calibration_without_model`` where none is: two calibrations that differ
    in their bias alone move the confidences by it, each on its own kind of object."""
    config = inference_config("default").verification
    points, window, camera, planes = box_view(2)
    candidates = torch.stack([planes[0], tilted(planes[1], 20.0, 0.0)])
    neutral = {name: 0.0 for name in config.calibration} | {"fit": 4.0}
    low, high = neutral | {"bias": -2.0}, neutral | {"bias": 1.0}
    for sources, model_calibrated in (([TEMPLATE, PROPOSAL], True), ([PROPOSAL] * 2, False)):
        confidences = {}
        for name, (with_model, without_model) in {"low": (low, high), "high": (high, low)}.items():
            settings = VerificationConfig(
                **{
                    **config.__dict__,
                    "calibration": with_model,
                    "calibration_without_model": without_model,
                }
            )
            _, scored, features = verify(
                points, window, camera, candidates, settings, torch.tensor(sources)
            )
            real = scored.mask[0]
            expected = calibrated_confidence(
                features, with_model if model_calibrated else without_model
            )
            torch.testing.assert_close(scored.confidence[0, real], expected[0, real])
            confidences[name] = scored.confidence[0, real]
        # The bias each object's calibration gives decides which run scores higher.
        assert bool((confidences["high"] > confidences["low"]).all()) == model_calibrated


@pytest.mark.parametrize(("key", "value"), [("surface_directions", -1), ("snap_angle", 120.0)])
def test_surface_direction_settings_out_of_range_are_refused(key, value):
    config = inference_config("default").verification
    with pytest.raises(ValueError, match=key):
        VerificationConfig(**{**config.__dict__, key: value})


def test_the_class_prior_keeps_at_most_the_annotated_planes():
    limits = class_plane_limits([1, 3, 0], torch.tensor([1, 2, 3]))
    assert limits.tolist() == [1, 3, 0]
    planes, _ = detect_on_boxes(3, 800, 4, "default", limits)
    assert planes.mask.sum(1).tolist()[0] == 1 and planes.mask.sum(1).tolist()[2] == 0
    assert int(planes.mask[1].sum()) >= 2
    assert class_plane_limits(None, torch.tensor([1])) is None
    # Unknown (0) and ids beyond the table: no limit, not the last class's.
    unlimited = torch.iinfo(torch.int64).max
    assert class_plane_limits([1, 3], torch.tensor([0, 5])).tolist() == [unlimited] * 2


def test_every_inference_preset_builds_typed_configs_from_its_targets():
    for name in ("default", "paper"):
        config = inference_config(name)
        assert isinstance(config, InferenceConfig) and isinstance(config.ransac, RansacConfig)
        assert isinstance(config.axes, AxisFusionConfig)
    verification = inference_config("default").verification
    assert isinstance(verification.templates, TemplateConfig)
    assert isinstance(verification.fit_radii, list) and isinstance(verification.calibration, dict)
    # The registration ranks poses with the verification's own free-space margin.
    assert verification.templates.registration.free_space_margin == verification.free_space_margin
    assert inference_config("paper").verification is None


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_candidate_turned_onto_the_boxs_faces_recovers_its_tilted_plane(seed):
    """The one candidate is the box's plane across its longest side tilted by 20 degrees:
    turned onto the nearest common direction of the box's surface normals (its end faces
    in view), it becomes the true plane, which the verification keeps first; the light
    symmetric fit alone does not turn it that far."""
    config = inference_config("default").verification
    assert config.surface_directions > 0
    points, window, camera, planes = box_view(seed)
    true = planes[0]
    candidates = tilted(true, 20.0, 0.0)[None]
    settings = VerificationConfig(**{**config.__dict__, "pair_hypotheses": 0})
    detected, _, _ = verify(points, window, camera, candidates, settings)
    assert float(normal_angle_deg(detected.normals[0, 0], true[:3])) < 1.0
    without = VerificationConfig(**{**settings.__dict__, "surface_directions": 0})
    detected, _, _ = verify(points, window, camera, candidates, without)
    assert float(normal_angle_deg(detected.normals[0, 0], true[:3])) > 10.0


def test_an_object_with_posed_model_planes_gets_no_turned_candidates():
    """The turns serve objects without their class model: with a posed model plane among
    the candidates the verification scores as many candidates as without the turns."""
    config = inference_config("default").verification
    points, window, camera, planes = box_view(1)
    candidates = torch.stack([planes[0], tilted(planes[1], 20.0, 0.0)])
    without = VerificationConfig(**{**config.__dict__, "surface_directions": 0})
    counts = {}
    for name, sources in (("posed", [TEMPLATE, PROPOSAL]), ("unposed", [PROPOSAL, PROPOSAL])):
        for settings in (config, without):
            _, scored, _ = verify(
                points, window, camera, candidates, settings, torch.tensor(sources)
            )
            counts[name, settings.surface_directions] = scored.mask.shape[1]
    assert counts["posed", 3] == counts["posed", 0]
    assert counts["unposed", 3] > counts["unposed", 0]
    # Nor for an object whose class keeps no plane under the class prior.
    assert config.class_prior
    for limits, turned in ((0, False), (3, True)):
        _, scored, _ = verify(points, window, camera, candidates, config, limits=limits)
        assert (scored.mask.shape[1] > counts["unposed", 0]) == turned
