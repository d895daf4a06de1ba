"""Identifying the measured knee's free parameters from corpus rows (protocols/identification.py):
rows the model cannot simulate are refused with the reason, and a fit to rows the knee itself
produced at known offsets finds those offsets again."""

import dataclasses

import pytest
from acldss.knee.model import load_model
from acldss.knee.schema import DEFAULT_MODEL
from acldss.protocols.corpus import load_corpus
from acldss.protocols.identification import group_parameter, identify, predict, simulable, with_offsets


@pytest.fixture(scope="module")
def knee():
    return load_model(DEFAULT_MODEL.with_name("measured.toml"))


def _row(corpus, **match):
    return next(r for r in corpus if all(getattr(r, k) == v for k, v in match.items()))


def test_rows_the_knee_cannot_simulate_say_why():
    corpus = load_corpus()
    assert "no such structure" in simulable(_row(corpus, state="acl_all_deficient"))
    assert "no load magnitude" in simulable(_row(corpus, file="komzak2013.csv"))
    assert "no flexion angle" in simulable(_row(corpus, file="kiapour2015.csv"))
    assert simulable(_row(corpus, file="lagae2020.csv", state="acl_deficient", flexion_deg=30.0)) is None


def test_offsets_move_only_their_group(knee):
    moved = with_offsets(knee, {"sMCL": 0.02})
    for before, after in zip(knee.spec.ligaments, moved.spec.ligaments, strict=True):
        expected = before.reference_strain + (0.02 if before.group == "sMCL" else 0.0)
        assert after.reference_strain == pytest.approx(expected)


@pytest.mark.slow
def test_a_fit_to_the_knees_own_readings_finds_their_offsets(knee):
    """Rows made by the knee at known offsets, with SDs small against the prior's, are fitted
    back to those offsets (the prior's pull is then below the tolerance)."""
    truth = {"pACL": 0.02, "sMCL": -0.02}
    corpus = load_corpus()
    templates = [_row(corpus, file="lagae2020.csv", state=state, flexion_deg=angle)
                 for state, angle in (("intact", 0.0), ("intact", 30.0), ("acl_deficient", 30.0))]
    templates.append(_row(corpus, file="rotation_varus_valgus.csv", state="intact", flexion_deg=30.0))
    target = with_offsets(knee, truth)
    rows = [dataclasses.replace(r, mean=predict(target, r).value, sd=0.02) for r in templates]
    found = identify(knee, rows, [], [group_parameter(g) for g in truth], max_evaluations=20)
    for group, value in truth.items():
        assert found.values[group] == pytest.approx(value, abs=0.004)
    assert max(abs(r.error) for r in found.fitted) < 0.1
