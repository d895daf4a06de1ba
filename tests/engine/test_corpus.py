"""The shipped cadaver laxity corpus loads, every row traces to a paper, and a bad row is refused by line."""

import pytest
from acldss.protocols.corpus import load_corpus

FAMILIES = {
    "anterior_drawer": {"anterior_drawer", "lachman"},
    "varus_valgus": {"varus", "valgus"},
    "internal_external": {"internal_rotation", "external_rotation"},
    "pivot_shift": {"pivot_shift"},
}
# No ACL-deficient varus/valgus measurement was found in a stored source (models/knee/reference/README.md,
# "Gaps"); when one is added this set shrinks and the test still holds.
KNOWN_GAPS = {("varus_valgus", "acl_deficient")}


@pytest.fixture(scope="module")
def corpus():
    return load_corpus()


def test_shipped_corpus_loads(corpus):
    assert len(corpus) >= 60
    assert len({row.file for row in corpus}) >= 6


def test_every_row_has_a_citation_and_a_source(corpus):
    for row in corpus:
        assert row.citation, f"{row.file}:{row.line}"
        assert row.source_location, f"{row.file}:{row.line}"


def test_each_protocol_family_has_intact_and_acl_deficient_rows(corpus):
    missing = set()
    for family, protocols in FAMILIES.items():
        states = {row.state for row in corpus if row.protocol in protocols}
        assert states, f"no rows for {family}"
        missing |= {(family, state) for state in ("intact", "acl_deficient") if state not in states}
    assert missing <= KNOWN_GAPS


GOOD = "anterior_drawer,intact,30,anterior_force,134,N,anterior_translation,5.0,1.0,10,mm,abstract,false,,cadaver\n"


def test_malformed_row_is_refused_naming_its_line(tmp_path):
    (tmp_path / "bad.csv").write_text(
        "# citation: Nobody (2000). A test file.\n"
        "protocol,state,flexion_deg,load,load_value,load_unit,measure,mean,sd,n,unit,source_location,recalled,notes,subjects\n"
        + GOOD
        + "anterior_drawer,intact,30,anterior_force,134,N,anterior_translation,5.0,1.0,10,deg,abstract,false,,cadaver\n")
    with pytest.raises(ValueError, match=r"bad\.csv:4: anterior_translation must be in 'mm'"):
        load_corpus(tmp_path)


def test_file_without_citation_is_refused(tmp_path):
    (tmp_path / "anon.csv").write_text(
        "protocol,state,flexion_deg,load,load_value,load_unit,measure,mean,sd,n,unit,source_location,recalled,notes,subjects\n"
        + GOOD)
    with pytest.raises(ValueError, match=r"anon\.csv:1: no '# citation:'"):
        load_corpus(tmp_path)


def test_a_row_without_its_subjects_is_refused(tmp_path):
    (tmp_path / "who.csv").write_text(
        "# citation: Nobody (2000). A test file.\n"
        "protocol,state,flexion_deg,load,load_value,load_unit,measure,mean,sd,n,unit,source_location,recalled,notes,subjects\n"
        + GOOD.replace(",cadaver", ",robots"))
    with pytest.raises(ValueError, match=r"who\.csv:3: subjects must be one of cadaver, in_vivo"):
        load_corpus(tmp_path)
