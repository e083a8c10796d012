"""The colour in the class model's registration: template grey levels from textured meshes,
the view's from the batch, their correlation per pose, and the flips it decides."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir

from symlit.class_prior import TemplateConfig, template_candidates
from symlit.data.collate import point_grey
from symlit.data.meshes import TexturedMesh, surface_grey
from symlit.data.samples import IMAGENET_MEAN, IMAGENET_STD
from symlit.errors import instantiate
from symlit.geometry import TemplateFit, Templates, colour_agreement
from symlit.geometry.alternatives import decided_by_colour
from symlit.network_planes import detect_network
from symlit.paths import CONFIG_DIR
from symlit.testing import can_view
from tests.test_registration import mug_plane_right, uninformative_outputs
from tests.test_verification import inference_config


def template_config() -> TemplateConfig:
    """The default ``inference.verification.templates``."""
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("evaluate")
    return instantiate(cfg.inference.verification).templates


def strip_mesh(texture: np.ndarray) -> TexturedMesh:
    """Eight triangles over x in [0, 1], y in [0, 0.1] (z = 0), texture u = x, v = y."""
    xs = np.linspace(0.0, 1.0, 5)
    vertices = np.array([[x, y, 0.0] for x in xs for y in (0.0, 0.1)])
    faces, uv = [], []
    for k in range(4):
        a, b, c, d = 2 * k, 2 * k + 1, 2 * k + 2, 2 * k + 3
        faces += [[a, c, b], [b, c, d]]
    faces = np.array(faces)
    uv = vertices[faces][..., :2].astype(np.float32)
    return TexturedMesh(vertices=vertices, faces=faces, uv=uv, texture=texture)


def test_surface_grey_is_the_texture_around_each_point_or_the_material_colour():
    texture = np.zeros((2, 2, 3), np.uint8)
    texture[:, 1] = (255, 255, 255)  # u >= 0.5 white
    mesh = strip_mesh(texture)
    points = np.array([[0.1, 0.05, 0.0], [0.9, 0.05, 0.0], [0.4, 0.05, 0.0]])
    grey = surface_grey(mesh, points)
    assert grey.shape == (3,) and grey.dtype == np.float32
    np.testing.assert_allclose(grey[:2], [0.0, 1.0], atol=1e-6)
    # Pure red: the luma weight of red.
    texture[:] = (255, 0, 0)
    np.testing.assert_allclose(surface_grey(strip_mesh(texture), points), 0.299, atol=1e-3)
    plain = replace(mesh, texture=None, uv=None, color=np.array([0.5, 0.5, 0.5]))
    np.testing.assert_allclose(surface_grey(plain, points), 0.5, atol=1e-6)


def test_point_grey_undoes_the_normalisation_and_weighs_the_channels_by_luma():
    rgb = torch.rand(2, 3, 4, 5, generator=torch.Generator().manual_seed(0))
    normalised = (rgb - torch.tensor(IMAGENET_MEAN)[:, None, None]) / torch.tensor(IMAGENET_STD)[
        :, None, None
    ]
    choose = torch.tensor([[0, 7, 19], [3, 3, 12]])
    grey = point_grey(normalised, choose)
    luma = torch.tensor([0.299, 0.587, 0.114])
    for b in range(2):
        for n, pixel in enumerate(choose[b].tolist()):
            row, col = divmod(pixel, 5)
            expected = float((rgb[b, :, row, col] * luma).sum())
            assert abs(float(grey[b, n]) - expected) < 1e-5


def patch_templates(colours: torch.Tensor) -> tuple[Templates, torch.Tensor]:
    """A 20 x 20 cm square of points facing the camera 0.5 m in front of it, as a
    template (model frame = camera frame) with ``colours`` (1, T), and its points."""
    xs = torch.linspace(-0.1, 0.1, 21)
    grid = torch.stack(torch.meshgrid(xs, xs, indexing="ij"), -1).reshape(-1, 2)
    points = torch.cat([grid, torch.full((len(grid), 1), 0.5)], 1)[None]
    normals = torch.tensor([0.0, 0.0, -1.0]).expand_as(points)
    templates = Templates(
        points=points,
        normals=normals,
        plane_normals=torch.tensor([[[1.0, 0.0, 0.0]]]),
        plane_points=torch.zeros(1, 1, 3),
        plane_mask=torch.ones(1, 1, dtype=torch.bool),
        colours=colours,
    )
    return templates, points


def test_colour_agreement_is_the_grey_level_correlation_on_the_matched_points():
    config = template_config().registration
    identity = torch.eye(3)[None, None]
    still = torch.zeros(1, 1, 3)
    x = torch.linspace(-0.1, 0.1, 21).repeat_interleave(21)[None]
    templates, points = patch_templates(0.5 + 2.0 * x)

    def agreement(observed_colours: torch.Tensor, min_contrast: float = 0.05) -> float:
        value = colour_agreement(
            points, observed_colours, templates, identity, still, config, min_contrast
        )
        assert value.shape == (1, 1)
        return float(value)

    assert agreement(0.1 + 3.0 * x) == pytest.approx(1.0, abs=1e-4)  # blind to gain, offset
    assert agreement(0.9 - 3.0 * x) == pytest.approx(-1.0, abs=1e-4)
    assert agreement(torch.full_like(x, 0.4)) == 0.0  # a plain view decides nothing
    assert agreement(0.5 + 0.1 * x) == 0.0  # spread 0.006 < 0.05
    assert agreement(0.5 + 0.1 * x, min_contrast=0.001) == pytest.approx(1.0, abs=1e-4)
    # Moved 1 m aside, the model explains no point.
    away = colour_agreement(
        points, 0.5 + x, templates, identity, torch.tensor([[[1.0, 0.0, 0.0]]]), config, 0.05
    )
    assert float(away) == 0.0
    with pytest.raises(ValueError, match="colours"):
        colour_agreement(points, x, replace(templates, colours=None), identity, still, config, 0.0)


def print_on_one_end(z: torch.Tensor) -> torch.Tensor:
    """Grey levels along a can's axis (``z``, metres from its middle): a label printed on
    one end's half."""
    return 0.3 + 0.5 * (z > 0.01).float() + 2.0 * z


@pytest.mark.parametrize("elevation", [20.0, 30.0, 45.0])
def test_the_print_decides_a_cans_end_over_end_turn_that_the_shape_leaves_open(elevation):
    """A can's annotated mid-plane 12 mm beside its middle: turned end over end the can
    fits the view as well and poses the plane 24 mm away (consensus at most 0.5 by the
    shape alone, ``test_registration``). With a label on one end in both the template and
    the view, the colour rules the turned poses out: the best pose's plane is the true
    one and nothing else holds the view. A plain can stays undecided."""
    config = template_config()
    view = can_view(0.012, elevation)
    chosen = torch.randperm(len(view.points), generator=torch.Generator().manual_seed(0))
    points = view.points[chosen[:1000]][None]
    # can_view lays the can's axis (model z) along the camera's x, its middle at x = 0.
    template = replace(view.template, colours=print_on_one_end(view.template.points[..., 2]))
    scene = (view.depth_window[None], view.intrinsics[None])

    def found(colours: torch.Tensor):
        return template_candidates(
            points, template, *scene, config, torch.Generator().manual_seed(0), colours
        )

    printed = found(print_on_one_end(points[..., 0]))
    normal, offset = view.plane[:3], view.plane[3]
    best = printed.planes[0, 0]
    centre = points[0].mean(0)
    assert abs(float(best[:3] @ normal)) > 0.99
    sign = torch.sign(best[:3] @ normal)
    assert abs(float((best[:3] @ centre + best[3]) - sign * (normal @ centre + offset))) < 0.005
    assert float(printed.consensus[0, 0]) == pytest.approx(1.0)
    plain = found(torch.full_like(points[..., 0], 0.5))
    assert float(plain.consensus[0, 0]) <= 0.5 + 1e-6
    shape_only = template_candidates(
        points, template, *scene, replace(config, colour_margin=None),
        torch.Generator().manual_seed(0), print_on_one_end(points[..., 0]),
    )  # fmt: skip
    assert float(shape_only.consensus[0, 0]) <= 0.5 + 1e-6


def test_the_colour_replaces_the_best_pose_only_with_one_that_holds_other_planes():
    """A patch printed along x, seen with the print reversed: the patch turned half about
    the view axis (ranked a little lower) matches the colours, the best pose
    anticorrelates. Where the two hold other planes, the turned pose takes the best
    pose's place and the best pose stops counting; where they hold the same planes, the
    colour decides nothing and the fit is as it was."""
    config = template_config()
    x = torch.linspace(-0.1, 0.1, 21).repeat_interleave(21)[None]
    templates, points = patch_templates(0.5 + 2.0 * x)
    templates = templates.with_grid(
        config.registration.grid_cells, config.registration.grid_neighbours
    )
    turned = torch.diag(torch.tensor([-1.0, -1.0, 1.0]))
    rotations = torch.stack([torch.eye(3), turned, torch.eye(3)])[None]
    translations = torch.tensor([[[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.3]]])
    fit = TemplateFit(
        rotations=rotations[:, :2],
        translations=translations[:, :2],
        inliers=torch.ones(1, 2),
        violation=torch.zeros(1, 2),
        alternative_rotations=rotations,
        alternative_translations=translations,
        alternative_ranking=torch.tensor([[1.0, 0.99, 0.2]]),  # the third is not open
    )
    scene = (torch.zeros(1, 64, 64), torch.tensor([[[500.0, 0, 32], [0, 500.0, 32], [0, 0, 1]]]))
    reversed_print = 0.5 - 2.0 * x

    def decided(same_planes: torch.Tensor) -> TemplateFit:
        return decided_by_colour(
            points, reversed_print, templates, fit, same_planes, *scene, config.registration,
            config.consensus_margin, 0.1, 0.05, config.alternatives.footprint,
        )  # fmt: skip

    other = decided(torch.eye(3, dtype=torch.bool)[None])
    torch.testing.assert_close(other.rotations[0, 0], turned)
    torch.testing.assert_close(other.alternative_rotations[0, 1], torch.eye(3))
    assert other.alternative_ranking[0, 1] == -torch.inf
    assert torch.isfinite(other.alternative_ranking[0, [0, 2]]).all()
    assert float(other.inliers[0, 0]) == pytest.approx(1.0)
    same = decided(torch.ones(1, 3, 3, dtype=torch.bool))
    for name in ("rotations", "translations", "alternative_rotations", "alternative_ranking"):
        torch.testing.assert_close(getattr(same, name), getattr(fit, name))


def test_the_verified_default_takes_the_points_colours_to_the_registration():
    """Through ``detect_network`` (votes that say nothing, the can's model known): with the
    view's colours the printed can's true plane comes first and confident, above its
    confidence from a plain view."""
    view = can_view(0.012, 30.0)
    chosen = torch.randperm(len(view.points), generator=torch.Generator().manual_seed(0))
    points = view.points[chosen[:1000]][None]
    template = replace(view.template, colours=print_on_one_end(view.template.points[..., 2]))
    config = inference_config("default")

    def first_plane(colours: torch.Tensor) -> tuple[bool, float]:
        planes, _ = detect_network(
            points, uninformative_outputs(1000, 0), view.depth_window[None],
            view.intrinsics[None], config, torch.Generator().manual_seed(0),
            plane_limits=torch.tensor([1]), templates=template, colours=colours,
        )  # fmt: skip
        return bool(mug_plane_right(planes, view)[0]), float(planes.confidence[0, 0])

    right, printed = first_plane(print_on_one_end(points[..., 0]))
    assert right and printed > 0.5
    assert printed > first_plane(torch.full_like(points[..., 0], 0.5))[1]
