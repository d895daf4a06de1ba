"""The example files (examples/), each read by the command that uses it and its result
checked; and ``acldss demo`` on a folder of its own: run twice, it makes nothing twice."""

import csv
import json
import subprocess
import sys

import pytest
from acldss.calibration.fit import MAX_RMS_MM
from acldss.calibration.inputs import DEVICE_NOISE, PatientIn, read_exam
from acldss.planning.candidates import PlanOptions
from acldss.protocols.stress import TESTS
from acldss.reports.batch import read_patients, record_examination
from demo_service import READY_LINE, SEEDED_WITHIN_S, demo_service, start_demo
from paths import ROOT

EXAMPLES = ROOT / "examples"
EXAM = EXAMPLES / "exam-both-knees.json"
OPTIONS = EXAMPLES / "plan-options.json"


def run(*args, timeout=900):
    return subprocess.run([sys.executable, "-m", "acldss.cli", *args], capture_output=True, text=True, timeout=timeout)


def lachman(exam, knee):
    return next(t for t in exam.tests if t.kind == "lachman" and t.knee == knee)


def test_the_examination_has_every_kind_of_test_of_both_knees():
    """Every kind the schema accepts; each knee examined; the 1.78 m patient's Lachman
    7.5 mm laxer at 134 N on the injured side."""
    exam = read_exam(EXAM)
    assert {t.kind for t in exam.tests} == set(TESTS)
    assert {t.knee for t in exam.tests} == {"injured", "contralateral"}
    assert exam.patient.height_m == 1.78 and exam.mri is not None
    difference = lachman(exam, "injured").readings[-1] - lachman(exam, "contralateral").readings[-1]
    assert difference == pytest.approx(7.5)


def test_the_batch_inputs_are_three_patients_each():
    for source in (EXAMPLES / "batch.csv", EXAMPLES / "patients"):
        records = read_patients(source)
        assert len(records) == 3, source
        for record in records:
            patient = PatientIn.model_validate({k: record.get(k) for k in ("code", "birth_year", "sex", "height_m",
                                                                           "mass_kg", "injured_side")})
            exam = record_examination(patient, record)
            assert {t.knee for t in exam.tests} == {"injured", "contralateral"}, patient.code
    assert PlanOptions.model_validate_json(OPTIONS.read_text()).count() == 40


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    """The example examination calibrated by the CLI: its summary and the knee files."""
    knee = tmp_path_factory.mktemp("calibrated") / "knee.toml"
    out = run("calibrate", "--exam", str(EXAM), "--starts", "4", "--out", str(knee), "--json")
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout), knee


@pytest.mark.slow
def test_the_calibrated_knees_reproduce_the_lachman_tests(calibrated):
    """The calibrated injured knee and its intact twin, put through the Lachman again by
    the CLI, read what the examination measured: within the fit's tolerance overall, and
    within twice the arthrometer's noise at each load; so the side-to-side difference too."""
    summary, knee = calibrated
    exam = read_exam(EXAM)
    assert len(summary["tests"]) == len(exam.tests) and summary["rms_mm"] <= MAX_RMS_MM
    simulated = {}
    for label, path in (("injured", knee), ("contralateral", knee.with_name("knee-intact-twin.toml"))):
        test = lachman(exam, label)
        forces = ",".join(f"{f:g}" for f in test.levels)
        out = run("simulate", "lachman", "--model", str(path), "--forces", forces, "--flexion", f"{test.flexion_deg:g}",
                  "--json")
        assert out.returncode == 0, out.stderr
        simulated[label] = [p["anterior_translation_mm"] for p in json.loads(out.stdout)["points"]]
        errors = [s - m for s, m in zip(simulated[label], test.readings, strict=True)]
        assert (sum(e * e for e in errors) / len(errors)) ** 0.5 <= MAX_RMS_MM, (label, errors)
        assert max(map(abs, errors)) <= 2 * DEVICE_NOISE["mm"][test.device], (label, errors)
    difference = simulated["injured"][-1] - simulated["contralateral"][-1]
    assert difference == pytest.approx(7.5, abs=2 * 2 * DEVICE_NOISE["mm"]["KT-2000"])


@pytest.mark.slow
def test_a_plan_with_the_options_file_simulates_exactly_its_candidates(calibrated):
    _, knee = calibrated
    out = run("plan", "--model", str(knee), "--candidates", str(OPTIONS), "--json")
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    options = json.loads(OPTIONS.read_text())
    candidates = result["candidates"] + result["failed"]
    assert len(candidates) == PlanOptions.model_validate(options).count() and not result["failed"]
    placed = {(c["tibial_position_pct"]["anterior_posterior"], c["tibial_position_pct"]["medial_lateral"])
              for c in result["candidates"]}
    assert placed == {tuple(map(float, p)) for p in options["tibial_positions_pct"]}
    assert {c["graft"] for c in result["candidates"]} == set(options["grafts"])
    assert {c["kind"] for c in result["candidates"]} == set(options["bundles"])
    assert {c["pretension_n"] for c in result["candidates"]} == {t["pretension_n"] for t in options["tensions"]}
    assert [c["rank"] for c in result["candidates"]] == list(range(1, 41))


def batch_summary(source, out_dir):
    out = run("report", "batch", "--input", str(source), "--out", str(out_dir), "--starts", "4", "--workers", "2",
              "--plan-options", str(OPTIONS), timeout=1800)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("3 of 3 reports written"), out.stdout
    return list(csv.DictReader((out_dir / "summary.csv").open()))


@pytest.mark.slow
@pytest.mark.parametrize(("source", "codes"), [("batch.csv", ["P-101", "P-102", "P-103"]),
                                               ("patients", ["P-201", "P-202", "P-203"])])
def test_the_batch_writes_three_reports(source, codes, tmp_path):
    """The CSV and the folder each give three reports and a summary of three good rows, each
    recommending one of the options file's candidates."""
    rows = batch_summary(EXAMPLES / source, tmp_path)
    assert [r["code"] for r in rows] == codes
    assert all(r["status"] == "ok" and float(r["fit_rms_mm"]) <= MAX_RMS_MM for r in rows), rows
    assert sorted(p.stem for p in tmp_path.glob("*.pdf")) == codes
    assert sorted(p.stem for p in tmp_path.glob("*.html")) == codes
    grafts = tuple(json.loads(OPTIONS.read_text())["grafts"])
    assert all(r["recommended_candidate"].endswith(grafts) for r in rows)


def demo_counts(folder):
    """The demo database's users, patients (by code), exam tests and jobs (by kind and status)."""
    import sqlite3

    with sqlite3.connect(folder / "acldss.db") as db:
        return {"users": db.execute("SELECT username, role FROM users").fetchall(),
                "patients": sorted(r[0] for r in db.execute("SELECT code FROM patients")),
                "tests": db.execute("SELECT count(*) FROM exam_tests").fetchone()[0],
                "jobs": sorted(db.execute("SELECT kind, status FROM jobs").fetchall())}


@pytest.mark.slow
@pytest.mark.service
def test_the_demo_run_twice_makes_nothing_twice(tmp_path):
    """The first run makes the clinician (its password printed), the two patients and their
    jobs; a second run on the same folder prints how to log in without a password and finds
    everything there; --reset starts afresh with a new password.  The data folder the
    environment names is never written."""
    real, folder = tmp_path / "real", tmp_path / "demo"
    service = demo_service(real)
    try:
        first = start_demo(service, folder)
        password = first.password()
        first.wait_for(READY_LINE, SEEDED_WITHIN_S)
        first.stop()
        made = demo_counts(folder)
        assert made["users"] == [("demo", "clinician")] and made["patients"] == ["P-001", "P-201"]
        assert made["jobs"] == [("calibration", "succeeded")] * 2 + [("plan", "succeeded")] * 2
        assert made["tests"] == len(read_exam(EXAM).tests) + 6  # P-201: Lachman, drawer and valgus of both knees

        second = start_demo(service, folder)
        second.wait_for(READY_LINE, 300)
        second.stop()
        assert demo_counts(folder) == made
        assert not any(password in line for line in second.lines)
        assert any("the password printed when this folder was made" in line for line in second.lines)

        third = start_demo(service, folder, "--reset")
        assert third.password() != password
        third.stop()
        assert demo_counts(folder)["users"] == [("demo", "clinician")]
        assert not real.exists()
    finally:
        service.stop()


@pytest.mark.parametrize(("made", "options"), [("the real folder", ()), ("a folder of other files", ("--reset",))])
def test_the_demo_refuses_a_folder_that_is_not_its_own(made, options, tmp_path):
    """Neither the data folder the environment names nor a folder with files and no demo
    marker is used, or emptied by --reset: an error line, and the files as they were."""
    real = tmp_path / "var"
    folder = real if made == "the real folder" else tmp_path / "elsewhere"
    folder.mkdir()
    (folder / "acldss.db").write_text("a real database")
    out = subprocess.run([sys.executable, "-m", "acldss.cli", "demo", "--data-dir", str(folder), *options],
                         capture_output=True, text=True, env=demo_service(real).env, timeout=120)
    assert out.returncode == 2 and out.stderr.startswith("error: data-dir:"), out.stderr
    assert [p.name for p in folder.iterdir()] == ["acldss.db"]
    assert (folder / "acldss.db").read_text() == "a real database"
