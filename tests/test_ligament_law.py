"""The Blankevoort ligament law against OpenSim 4.5's own Blankevoort1991Ligament."""

import csv

import numpy as np
from acldss.knee import ligaments as lig


def test_matches_opensim_on_every_row(shared_testdata):
    rows = list(csv.DictReader(open(shared_testdata / "blankevoort_opensim.csv")))
    assert len(rows) > 1000
    col = {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}
    strain = col["length_m"] / col["slack_length_m"] - 1.0
    rate = col["lengthening_speed_mps"] / col["slack_length_m"]
    eps_l = col["transition_strain"] / 2.0
    spring = lig.spring_force(strain, col["linear_stiffness_n"], eps_l)
    damping = lig.damping_force(strain, rate, col["damping_coefficient_ns"])
    total = lig.total_force(strain, rate, col["linear_stiffness_n"], col["damping_coefficient_ns"], eps_l)
    for ours, theirs in ((spring, col["spring_force_n"]), (damping, col["damping_force_n"]),
                         (total, col["total_force_n"])):
        scale = np.maximum(np.abs(theirs), 1e-12)
        assert np.all(np.abs(ours - theirs) <= 1e-9 * scale + 1e-12)


def test_energy_is_the_integral_of_force():
    k, l0 = 1500.0, 0.03
    strain = np.linspace(-0.05, 0.2, 400)
    h = 1e-7
    force_from_energy = (lig.strain_energy(strain + h, k, l0) - lig.strain_energy(strain - h, k, l0)) / (2 * h * l0)
    assert np.allclose(force_from_energy, lig.spring_force(strain, k, lig.EPS_L), atol=1e-5)


def test_zero_load_length_is_eq_3_3():
    assert lig.zero_load_length(0.0323, 0.02) == 0.0323 / 1.02
