"""A candidate in a surgeon's words (planning.naming): built from its own fields, carried in
the stored result, and read back unchanged."""

from types import SimpleNamespace

import pytest
from acldss.planning import knees_for, plan
from acldss.planning.candidates import PlanOptions, Pretension
from acldss.planning.naming import candidate_name
from acldss.planning.result import CandidateResult


@pytest.fixture(scope="module")
def plan_result(knee):
    options = PlanOptions(bundles=["single"], tibial_offsets_mm=[[-3, 0]], tensions=[Pretension(pretension_n=40)])
    return plan(*knees_for(knee), options)


def candidate(**fields):
    base = {"kind": "single", "tibial_offset_mm": [-3.0, 0.0], "femoral_offset_mm": [0.0, 0.0, 0.0],
            "tibial_position_pct": {"anterior_posterior": 35.2, "medial_lateral": 44.6}, "graft": "bptb",
            "stiffness_n_per_mm": 620.0, "pretension_n": 40.0, "fixation_flexion_deg": 30.0,
            "resting_length_change_pct": None}
    return SimpleNamespace(**{**base, **fields})


def test_the_surgeons_sentence():
    assert candidate_name(candidate()) == (
        "single bundle, patellar tendon, tibial tunnel 3 mm posterior of the native anteromedial footprint at "
        "35 % AP / 45 % ML, femoral tunnel at the native site, 40 N at 30° flexion")


def test_every_direction_graft_and_tension_in_words():
    words = candidate_name(candidate(kind="double", tibial_offset_mm=[9.997, -4.14], femoral_offset_mm=[2, -1.25, 0.5],
                                     graft="custom", stiffness_n_per_mm=500, pretension_n=None,
                                     fixation_flexion_deg=None, resting_length_change_pct=-2))
    assert words == ("double bundle, custom graft of 500 N/mm, tibial tunnels 10 mm anterior and 4.1 mm medial of "
                     "the native footprints, the anteromedial at 35 % AP / 45 % ML, femoral tunnels 2 mm anterior, "
                     "1.2 mm inferior and 0.5 mm lateral of the native sites, resting length 2 % shorter than native")
    assert "hamstring" in candidate_name(candidate(graft="hamstring"))
    assert candidate_name(candidate(kind="am_augmentation", tibial_offset_mm=[0.0, 0.02], tibial_position_pct=None)) \
        .startswith("anteromedial augmentation (native pACL kept), patellar tendon, tibial tunnel at the native "
                    "anteromedial footprint, femoral")


def test_the_name_is_stored_with_a_plan_and_read_back(plan_result):
    best = plan_result.candidates[0]
    dumped = best.model_dump(mode="json")
    assert dumped["name"] == candidate_name(best) and dumped["id"] == best.id
    assert CandidateResult.model_validate(dumped).name == dumped["name"]
    assert dumped["name"].startswith("single bundle, patellar tendon, tibial tunnel 3 mm posterior of the native")
