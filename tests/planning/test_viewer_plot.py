"""The 3D viewer's strain plot as a client receives it: flexion on a numeric axis in
degrees (uPlot's default x scale is UNIX time, which drew "12:00am"), both axes titled with
their units, and the strains sent in per cent."""

import numpy as np
import pytest
from acldss.planning import knees_for, plan
from acldss.planning.candidates import PlanOptions, Pretension
from acldss.viewer.app import PlanViewer
from viser_client import ViserClient


@pytest.fixture(scope="module")
def plan_result(knee):
    options = PlanOptions(bundles=["single"], tibial_offsets_mm=[[0, 0]], tensions=[Pretension(pretension_n=40)])
    return plan(*knees_for(knee), options)


def test_the_strain_plot_is_in_degrees_and_per_cent(plan_result):
    viewer = PlanViewer(plan_result, port=0)
    try:
        client = ViserClient(viewer.port)
        try:
            messages = client.receive()
        finally:
            client.close()
    finally:
        viewer.stop()
    plots = [m for m in messages if m["type"] == "GuiUplotMessage"]
    assert len(plots) == 1
    props = plots[0]["props"]
    assert props["scales"]["x"]["time"] is False
    assert [a["label"] for a in props["axes"]] == ["flexion (°)", "strain (%)"]
    updates = {}
    for m in messages:
        if m["type"] == "GuiUpdateMessage" and m["uuid"] == plots[0]["uuid"]:
            updates.update(m["updates"])
    angles, graft, intact = (np.asarray(a) for a in updates["data"])
    best = plan_result.candidates[0]
    assert angles[0] == 0.0 and angles[-1] == 80.0
    assert graft == pytest.approx(100.0 * best.curves.strain_at("graft_AM", angles))
    assert intact == pytest.approx(100.0 * plan_result.reference.curves.strain_at("aACL", angles))
