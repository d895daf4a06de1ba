"""The 3D viewer: its scene as a client receives it over the websocket, a slider moved as a
client moves it, and what a headless Chromium draws."""

from pathlib import Path

import numpy as np
import pytest
from acldss.knee.model import load_model
from acldss.planning import knees_for, plan
from acldss.planning.candidates import PlanOptions, Pretension
from acldss.protocols.lachman import anterior_translation_mm
from acldss.viewer.app import VIEWS, PlanViewer
from acldss.viewer.export import export_html
from acldss.viewer.scene import _engine_q, _q, strain_rgb
from chromium import CHROMIUM_ARGS, drawn_share, settled_picture
from paths import ARTIFACTS
from viser_client import ViserClient


@pytest.fixture(scope="module")
def plan_result():
    options = PlanOptions(bundles=["single", "double"], tensions=[Pretension(pretension_n=40)])
    return plan(*knees_for(load_model()), options)


@pytest.fixture(scope="module")
def viewer(plan_result):
    v = PlanViewer(plan_result, port=0)
    yield v
    v.stop()


def latest(messages, kind, name):
    found = [m for m in messages if m["type"] == kind and m.get("name") == name]
    return found[-1] if found else None


def merged_updates(messages, name) -> dict:
    """A scene node's property updates, later ones over earlier ones."""
    out = {}
    for m in messages:
        if m["type"] == "SceneNodeUpdateMessage" and m["name"] == name:
            out.update(m["updates"])
    return out


def colors_of(message) -> np.ndarray:
    colors = message["props"]["colors"] if "props" in message else message["updates"]["colors"]
    return np.asarray(colors).reshape(-1, 3)


def test_the_scene_holds_meshes_bundles_coloured_by_strain_and_sites(viewer, plan_result):
    client = ViserClient(viewer.port)
    try:
        messages = client.receive()
    finally:
        client.close()
    meshes = {m["name"] for m in messages if m["type"] == "MeshMessage"}
    assert {"/femur", "/tibia/bone", "/tibia/cartilage_medial", "/tibia/cartilage_lateral"} <= meshes
    best = plan_result.candidates[0]
    assert best.rank == 1 and viewer.candidate_id == best.id
    for name in best.curves.strain:
        line = latest(messages, "LineSegmentsMessage", f"/ligaments/{name}")
        assert line is not None, name
        expected = strain_rgb(float(best.curves.strain_at(name, 30.0)))
        assert np.all(colors_of(line) == expected), name
    sites = [m for m in messages if m["type"] == "IcosphereMessage" and m["name"].startswith("/tibia/sites/")]
    assert len(sites) == len(plan_result.options.tibial_offsets_mm) == 9
    assert not any(m["type"] == "IcosphereMessage" and m["name"].startswith("/femur_sites/") for m in messages)


def test_femoral_sites_are_shown_where_the_plan_varies_them(knee):
    options = PlanOptions(bundles=["single"], tibial_offsets_mm=[[0, 0]], tensions=[Pretension(pretension_n=20)],
                          femoral_offsets_mm=[[0, 0, 0], [0, 4, 0], [-4, 0, 0]])
    v = PlanViewer(plan(*knees_for(knee), options), port=0)
    try:
        sites = v.scene.femoral_sites()
        assert len(sites) == 3
        native = np.array(knee.spec.ligaments[knee.bundles.names.index("aACL")].femur_mm) * 1e-3
        assert sorted(round(float(np.linalg.norm(p - native)) * 1e3, 6) for _, _, p in sites) == [0.0, 4.0, 4.0]
    finally:
        v.stop()


def test_a_slider_update_moves_and_recolours_the_bundles(viewer, plan_result):
    client = ViserClient(viewer.port)
    try:
        messages = client.receive()
        slider = next(m for m in messages if m["type"] == "GuiSliderMessage" and m["props"]["label"] == "Flexion (deg)")
        client.send({"type": "GuiUpdateMessage", "uuid": slider["uuid"], "updates": {"value": 60.0}})
        after = client.receive(quiet_s=1.5)
    finally:
        client.close()
    best = plan_result.candidates[0]
    expected = viewer.scene.segments(best.id, 60.0)
    moved = 0
    for name, (pairs, _rgb) in expected.items():
        update = merged_updates(after, f"/ligaments/{name}")
        before = latest(messages, "LineSegmentsMessage", f"/ligaments/{name}")
        assert "points" in update, name
        assert np.allclose(np.asarray(update["points"]).reshape(pairs.shape), pairs, atol=1e-6)
        # viser sends a colour only when it changed
        colors = update.get("colors", before["props"]["colors"])
        assert np.all(np.asarray(colors).reshape(-1, 3) == strain_rgb(float(best.curves.strain_at(name, 60.0)))), name
        moved += not np.allclose(np.asarray(before["props"]["points"]).reshape(pairs.shape), pairs)
    assert moved == len(expected)  # every bundle's tibial end moved with the knee
    assert latest(after, "SetOrientationMessage", "/tibia") is not None


def _screenshot(url: str, path: Path) -> np.ndarray:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1024, "height": 700})
        page.goto(url)
        page.wait_for_selector("canvas", timeout=30000)
        picture = settled_picture(page, path)
        browser.close()
    return picture


@pytest.mark.slow
@pytest.mark.browser
def test_chromium_draws_the_viewer(viewer):
    ARTIFACTS.mkdir(exist_ok=True)
    scene = _screenshot(f"http://127.0.0.1:{viewer.port}/", ARTIFACTS / "viewer.png")  # the 3D view
    assert scene.std() > 10.0  # not blank
    assert drawn_share(scene) > 0.05  # the knee fills a good part of the view


@pytest.mark.slow
def test_the_exported_scene_opens_offline(plan_result, tmp_path):
    out = export_html(plan_result, tmp_path / "scene.html")
    assert out.stat().st_size > 100_000 and "__VISER_EMBED_DATA__" in out.read_text()[:2000]
    pixels = _screenshot(out.as_uri(), ARTIFACTS / "exported_scene.png")
    assert pixels.std() > 10.0


def test_an_augmentation_shows_the_kept_native_bundle(knee):
    from acldss.planning.candidates import RestingLength
    from acldss.viewer.scene import PlanScene

    options = PlanOptions(bundles=["am_augmentation"], tibial_offsets_mm=[[0.0, 0.0], [-5.0, 0.0]], grafts=["native"],
                          tensions=[RestingLength(resting_length_change_pct=0.0)])
    scene = PlanScene(plan(*knees_for(knee), options, workers=1))
    moved = next(c for c in scene.candidates if c.tibial_offset_mm == [-5.0, 0.0])
    segments = scene.segments(moved.id, 0.0)
    assert {"pACL", "graft_AM"} <= set(segments) and "aACL" not in segments
    # the kept bundle runs where the native one does, coloured by its own strain in this knee
    native = scene.segments(None, 0.0)["pACL"][0]
    assert np.allclose(segments["pACL"][0][0, 0], native[0, 0])
    assert segments["pACL"][1] == strain_rgb(float(moved.curves.strain_at("pACL", 0.0)))


def test_the_lachman_poses_shown_are_the_tests_own(viewer, plan_result):
    """The tibia the Lachman slider shows, read as an arthrometer reads it, gives the plan's
    stored translation at every force: the poses are the test's, not a drawing."""
    best = plan_result.candidates[0]
    test, side = best.curves.lachman, viewer.scene.injured.spec.side
    q0 = _engine_q(lambda key: test.coordinates[key][0], side)
    for force, reading in zip(test.force_n[1:], test.anterior_translation_mm[1:], strict=True):
        q = _q(best.curves, 0.0, side, force)
        assert anterior_translation_mm(viewer.scene.injured, q0, q) == pytest.approx(reading, abs=1e-3)


def test_the_lachman_slider_moves_the_tibia_and_the_views_move_the_camera(viewer, plan_result):
    client = ViserClient(viewer.port)
    try:
        messages = client.receive()
        force = next(m for m in messages if m["type"] == "GuiSliderMessage"
                     and m["props"]["label"] == "Lachman force (N)")
        client.send({"type": "GuiUpdateMessage", "uuid": force["uuid"], "updates": {"value": 134.0}})
        after = client.receive(quiet_s=1.5)
        views = next(m for m in messages if m["type"] == "GuiButtonGroupMessage")
        client.send({"type": "GuiUpdateMessage", "uuid": views["uuid"], "updates": {"value": "Plateau from above"}})
        camera = client.receive(quiet_s=1.5)
    finally:
        client.close()
    best = plan_result.candidates[0]
    position, _ = viewer.scene.tibia_pose(best.id, viewer.flexion_deg, 134.0)
    moved = latest(after, "SetPositionMessage", "/tibia")
    assert moved is not None and np.allclose(moved["position"], position, atol=1e-9)
    unloaded, _ = viewer.scene.tibia_pose(best.id, viewer.flexion_deg)
    assert not np.allclose(position, unloaded)
    sent = [m for m in camera if m["type"] == "SetCameraPositionMessage"]
    assert sent and np.allclose(sent[-1]["position"], VIEWS["Plateau from above"][0])


@pytest.mark.slow
@pytest.mark.browser
def test_chromium_shows_the_surgeons_views(viewer):
    """Each view button frames the joint from its side: the knee fills part of every view
    and no two views draw the same picture."""
    from playwright.sync_api import sync_playwright

    ARTIFACTS.mkdir(exist_ok=True)
    pictures = {}
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1024, "height": 700})
        page.goto(f"http://127.0.0.1:{viewer.port}/")
        page.wait_for_selector("canvas", timeout=30000)
        before = settled_picture(page, ARTIFACTS / "viewer-start.png")
        for view in VIEWS:
            page.get_by_role("button", name=view, exact=True).click()
            path = ARTIFACTS / f"viewer-{view.lower().replace(' ', '-')}.png"
            pictures[view] = before = settled_picture(page, path, unlike=before)
        browser.close()
    for view, scene in pictures.items():
        assert drawn_share(scene) > 0.03, view  # the knee is in the picture
    views = list(pictures.values())
    assert all(np.abs(a - b).mean() > 2.0 for i, a in enumerate(views) for b in views[i + 1:])


def test_optimises_region_is_drawn_on_the_plateau(plan_result):
    """With an optimise result the viewer draws its region as a closed line on the tibia
    and the optimum as a sphere, at the tibial points those offsets name."""
    from acldss.planning.explore import optimise

    injured, intact = knees_for(load_model())
    found = optimise(injured, intact, "single", "bptb", Pretension(pretension_n=40.0), workers=1)
    v = PlanViewer(plan_result, port=0, optimum=found)
    client = ViserClient(v.port)
    try:
        messages = client.receive()
    finally:
        client.close()
        v.stop()
    region = latest(messages, "LineSegmentsMessage", "/tibia/optimum_region")
    pairs = np.asarray(region["props"]["points"]).reshape(-1, 2, 3)
    expected = v.scene.region(found.region_tibial_mm)
    assert np.allclose(pairs[:, 0], expected, atol=1e-9) and np.allclose(pairs[-1, 1], expected[0], atol=1e-9)
    aacl = np.array(next(b for b in intact.spec.ligaments if b.name == "aACL").tibia_mm) * 1e-3
    assert np.allclose(expected[:, 1], aacl[1])  # on the plateau, at the native footprint's height
    assert latest(messages, "IcosphereMessage", "/tibia/optimum") is not None
    placed = latest(messages, "SetPositionMessage", "/tibia/optimum")
    assert np.allclose(placed["position"], v.scene.region([found.best.tibial_offset_mm])[0], atol=1e-9)


def test_the_candidate_dropdown_lists_names_in_words_and_selects_by_them(viewer, plan_result):
    client = ViserClient(viewer.port)
    try:
        messages = client.receive()
        dropdown = next(m for m in messages if m["type"] == "GuiDropdownMessage")
        options = list(dropdown["props"]["options"])
        third = plan_result.candidates[2]
        client.send({"type": "GuiUpdateMessage", "uuid": dropdown["uuid"], "updates": {"value": options[2]}})
        client.receive(quiet_s=1.5)
        chosen, panel = viewer.candidate_id, viewer.numbers.content
    finally:
        client.close()
        viewer.select(plan_result.candidates[0].id)  # the module's viewer as the other tests expect it
    # in the ranking's order, each its rank and its name in words, no code a person has to read
    assert options == [f"{c.rank}. {c.name}" for c in plan_result.candidates]
    assert dropdown["value"] == options[0]
    assert not any(c.id in option for c in plan_result.candidates for option in options)
    assert chosen == third.id  # chosen by its words, shown by its id
    assert panel.startswith(f"**{third.name}** ({third.id}) — rank 3 of ")
