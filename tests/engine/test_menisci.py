"""Menisci on the measured plateau's real rim (knee/menisci.py) built from published MRI
morphometry: the wedge's periphery sits the published extrusion outside the cartilage's
outline and as high as the published peripheral height, its free edge the published width
in, and with the arcs chosen for the measured knee it covers as much of each plateau as MRI
shows (Bloecker et al. 2011: 50 % medial, 58 % lateral; models/knee/reference/menisci)."""

import igl
import numpy as np
import pytest
from acldss.knee.measured_contact import MODELS_DIR, femoral_ceiling, plateau_mesh, read_mesh
from acldss.knee.measured_spec import MENISCI
from acldss.knee.menisci import RADIAL_SAMPLES, plateau_coverage, rim_meniscus
from acldss.knee.schema import load_spec
from scipy.spatial import cKDTree

MEDIAL, LATERAL = MENISCI


@pytest.fixture(scope="module")
def plateaus():
    surfaces = load_spec(MODELS_DIR / "measured.toml").contact.surfaces
    cartilage = read_mesh(surfaces.tibial_cartilage, surfaces.axes)
    centroids = cartilage[0][cartilage[1]].mean(axis=1)
    return {"medial": plateau_mesh(cartilage, centroids[:, 2] < 0), "lateral": plateau_mesh(cartilage, centroids[:, 2] > 0)}


@pytest.mark.parametrize(("meniscus", "covers"), [(MEDIAL, 0.50), (LATERAL, 0.58)])
def test_the_meniscus_covers_as_much_of_its_plateau_as_mri_shows(plateaus, meniscus, covers):
    plateau = plateaus[meniscus.compartment]
    vertices, faces, _ = rim_meniscus(meniscus, *plateau, notch_direction=-1.0 if meniscus.compartment == "lateral" else 1.0)
    assert plateau_coverage(vertices, faces, *plateau) == pytest.approx(covers, abs=0.02)


@pytest.mark.parametrize("meniscus", [MEDIAL, LATERAL])
def test_the_wedge_has_the_published_shape_on_the_real_rim(plateaus, meniscus):
    plateau = plateaus[meniscus.compartment]
    vertices, faces, thickness = rim_meniscus(meniscus, *plateau,
                                              notch_direction=-1.0 if meniscus.compartment == "lateral" else 1.0)
    grid = vertices.reshape(RADIAL_SAMPLES, -1, 3)
    periphery, free_edge = grid[0], grid[-1]
    width = np.linalg.norm((periphery - free_edge)[:, [0, 2]], axis=1)
    arc = len(width)
    for at, k in ((0, 0), (arc // 2, 1), (arc - 1, 2)):  # anterior horn, body, posterior horn
        assert width[at] == pytest.approx(meniscus.width_mm[k], rel=0.05)
    rim = cKDTree(plateau[0][:, [0, 2]])
    outside = rim.query(periphery[:, [0, 2]])[0]  # from the nearest cartilage vertex: the extrusion
    assert np.median(outside) == pytest.approx(meniscus.extrusion_mm, abs=1.0)
    assert thickness.max() == pytest.approx(max(meniscus.height_mm), rel=0.1)
    assert np.all(periphery[:, 1] > free_edge[:, 1])  # the wedge rises to its periphery


@pytest.fixture(scope="module")
def femoral():
    surfaces = load_spec(MODELS_DIR / "measured.toml").contact.surfaces
    return read_mesh(surfaces.femoral_cartilage, surfaces.axes)


def test_the_ceiling_lies_on_the_femoral_cartilage(femoral, plateaus):
    """Each point the ceiling finds over the plateau is on the femur's surface (libigl's distance)."""
    xz = plateaus["medial"][0][:, [0, 2]][::10]
    height = femoral_ceiling(femoral)(xz)
    found = ~np.isnan(height)
    assert found.mean() > 0.5
    points = np.column_stack([xz[found, 0], height[found], xz[found, 1]])
    distance = np.sqrt(igl.point_mesh_squared_distance(points, femoral[0], femoral[1])[0])
    assert distance.max() < 1e-6


@pytest.mark.parametrize("meniscus", MENISCI)
def test_the_wedge_fills_no_more_than_the_gap_under_the_femur(plateaus, femoral, meniscus):
    """At the reference pose the meniscus stays below the femur; the published wedge alone would
    have stood into the condyle (by more than 0.5 mm somewhere)."""
    plateau, notch = plateaus[meniscus.compartment], -1.0 if meniscus.compartment == "lateral" else 1.0
    ceiling = femoral_ceiling(femoral)
    capped, _, _ = rim_meniscus(meniscus, *plateau, notch_direction=notch, ceiling=ceiling)
    free, _, _ = rim_meniscus(meniscus, *plateau, notch_direction=notch)
    over = ceiling(capped[:, [0, 2]])
    assert np.all(np.isnan(over) | (capped[:, 1] <= over + 1e-9))
    assert np.any(free[:, 1] > capped[:, 1] + 0.5)
