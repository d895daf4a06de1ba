"""The viser server: the knee at a flexion angle, ligaments coloured by strain, tunnel sites,
optimise's region where the plan has one, and the controls (candidate, flexion, play, intact
reference, Lachman force, views)."""

from __future__ import annotations

import threading
import time

import numpy as np
import viser

from ..knee.geometry import bone_meshes, plateau_mesh
from ..planning.explore import Optimum
from ..planning.result import PlanResult
from ..protocols.lachman import MAX_MANUAL_FORCE_N
from .scene import SCALE_MAX, SCALE_STOPS, SLACK_RGB, PlanScene, rank_rgb

FLEXION_RANGE_DEG = (0.0, 80.0)
JOINT_CENTRE = (0.0, -0.015, 0.0)  # m, femur frame: between the condyles and the plateau
# the surgeon's views of a right knee (a left one is its mirror): camera position and up
VIEWS = {"Anterior": ((0.16, -0.015, 0.0), (0.0, 1.0, 0.0)),
         "Lateral": ((0.0, -0.015, 0.16), (0.0, 1.0, 0.0)),
         "Plateau from above": ((0.0, 0.16, 0.0), (1.0, 0.0, 0.0))}
BONE_RGB, CARTILAGE_RGB, OPTIMUM_RGB = (230, 220, 200), (120, 170, 230), (47, 143, 91)


def choice_label(candidate) -> str:
    """A candidate as the dropdown lists it: its rank and its name in words (the code is the
    id a person never has to read)."""
    return f"{candidate.rank}. {candidate.name}"


class PlanViewer:
    """One viser server showing one plan.  Bind it to 127.0.0.1: viser has no login."""

    def __init__(self, plan: PlanResult, host: str = "127.0.0.1", port: int = 8080, optimum: Optimum | None = None):
        self.scene = PlanScene(plan)
        self.optimum = optimum  # the plan's newest optimise result, drawn on the plateau where there is one
        self.server = viser.ViserServer(host=host, port=port, label="acldss plan viewer")
        self.candidate_id = self.scene.candidates[0].id  # rank 1
        self.flexion_deg = 30.0
        self.lock = threading.Lock()
        self.playing = False
        self._build()

    @property
    def port(self) -> int:
        return self.server.get_port()

    def _build(self) -> None:
        api = self.server.scene
        api.set_up_direction("+y")
        # the knee is a tenth of a metre: start close, looking at the joint from antero-lateral
        self.server.initial_camera.position = (0.16, 0.02, 0.20)
        self.server.initial_camera.look_at = JOINT_CENTRE
        meshes = bone_meshes(self.scene.intact.spec)
        femur = meshes["femur"]
        api.add_mesh_simple("/femur", femur.vertices, femur.faces, color=BONE_RGB, opacity=0.55)
        self.tibia_frame = api.add_frame("/tibia", show_axes=False)
        tibia = meshes["tibia"]
        api.add_mesh_simple("/tibia/bone", tibia.vertices, tibia.faces, color=BONE_RGB, opacity=0.55)
        for comp in self.scene.intact.spec.contact.compartments:
            plate = plateau_mesh(comp)
            api.add_mesh_simple(f"/tibia/cartilage_{comp.name}", plate.vertices, plate.faces, color=CARTILAGE_RGB,
                                side="double")
        count = len(self.scene.candidates)
        for frame, sites in (("/tibia/sites", self.scene.tibial_sites()), ("/femur_sites", self.scene.femoral_sites())):
            for candidate_id, rank, site in sites:
                api.add_icosphere(f"{frame}/{candidate_id}", radius=0.0015, color=rank_rgb(rank, count),
                                  position=tuple(site))
                api.add_label(f"{frame}/{candidate_id}/label", f"#{rank}", position=(0.0, 0.003, 0.0))
        if self.optimum is not None:
            self._optimum(api)
        self.lines: dict[str, viser.LineSegmentsHandle] = {}
        gui = self.server.gui
        # a viser option is its own value: the words, ranked (so each is unique), mapped back to the id
        self.choices = {choice_label(c): c.id for c in self.scene.candidates}
        self.dropdown = gui.add_dropdown("Candidate", tuple(self.choices), initial_value=next(iter(self.choices)))
        self.slider = gui.add_slider("Flexion (deg)", *FLEXION_RANGE_DEG, step=1.0, initial_value=self.flexion_deg)
        self.play = gui.add_button("Play flexion-extension")
        self.intact = gui.add_checkbox("Show the intact knee", initial_value=False)
        self.force = gui.add_slider("Lachman force (N)", 0.0, MAX_MANUAL_FORCE_N, step=1.0, initial_value=0.0)
        self.lachman_text = gui.add_markdown("")
        self.numbers = gui.add_markdown("")
        self.legend = gui.add_markdown(_legend())
        # uPlot reads an x axis as UNIX time unless told otherwise: flexion is in degrees
        self.plot = gui.add_uplot(data=(np.zeros(2), np.zeros(2), np.zeros(2)), series=(
            {"label": "flexion (°)"}, {"label": "graft AM (%)", "stroke": "red"},
            {"label": "intact aACL (%)", "stroke": "blue"}),
            title="Strain against flexion", scales={"x": {"time": False}},
            axes=({"label": "flexion (°)"}, {"label": "strain (%)"}), aspect=1.6)
        self.dropdown.on_update(lambda _: self.select(self.choices[self.dropdown.value]))
        self.slider.on_update(lambda _: self.pose(self.slider.value))
        self.intact.on_update(lambda _: self.pose(self.flexion_deg))
        self.force.on_update(lambda _: (self._lachman(), self.pose(self.flexion_deg)))
        views = gui.add_button_group("View", tuple(VIEWS))
        views.on_click(lambda event: self.look(event.target.value))
        self.play.on_click(lambda _: self._play())
        self.select(self.candidate_id)

    def _optimum(self, api) -> None:
        """Optimise's region (within 5 % of the optimum's criterion) as a closed line on the
        plateau, and the optimum as a sphere, both moving with the tibia."""
        outline = self.scene.region(self.optimum.region_tibial_mm)
        pairs = np.stack([outline, np.roll(outline, -1, axis=0)], axis=1)
        api.add_line_segments("/tibia/optimum_region", pairs, OPTIMUM_RGB, thickness=0.0015)
        best = self.scene.region([self.optimum.best.tibial_offset_mm])[0]
        api.add_icosphere("/tibia/optimum", radius=0.002, color=OPTIMUM_RGB, position=tuple(best))
        api.add_label("/tibia/optimum/label", "optimum", position=(0.0, 0.004, 0.0))

    def select(self, candidate_id: str) -> None:
        self.candidate_id = candidate_id
        self.pose(self.flexion_deg)
        self._panel()
        self._lachman()

    def pose(self, flexion_deg: float) -> None:
        """Pose the tibia and recolour and move the ligaments for the stored state at this angle."""
        with self.lock:
            self.flexion_deg = float(flexion_deg)
            shown = None if self.intact.value else self.candidate_id
            force = float(self.force.value)
            position, wxyz = self.scene.tibia_pose(shown, self.flexion_deg, force)
            segments = self.scene.segments(shown, self.flexion_deg, force)
            with self.server.atomic():
                self.tibia_frame.position, self.tibia_frame.wxyz = tuple(position), tuple(wxyz)
                for name in list(self.lines):
                    if name not in segments:
                        self.lines.pop(name).remove()
                for name, (pairs, rgb) in segments.items():
                    colors = np.tile(np.array(rgb, dtype=np.uint8), (len(pairs), 2, 1))
                    if name in self.lines:
                        self.lines[name].points, self.lines[name].colors = pairs, colors
                    else:
                        self.lines[name] = self.server.scene.add_line_segments(
                            f"/ligaments/{name}", pairs, colors, thickness=0.0012)

    def _panel(self) -> None:
        c = self.scene.by_id[self.candidate_id]
        lach, gait = c.lachman, c.activities["gait"]
        self.numbers.content = (
            f"**{c.name}** ({c.id}) — rank {c.rank} of {len(self.scene.candidates)}{' (Pareto)' if c.pareto else ''}\n\n"
            f"strain error {c.ranking_error:.2f} · Lachman 134 N {lach.att_134_mm:.1f} mm "
            f"({lach.difference_from_intact_mm:+.1f} vs intact, IKDC {lach.ikdc_grade}) · gait peak graft strain "
            f"{gait.peak_graft_strain * 100:.1f} %, slack {gait.slack_fraction * 100:.0f} %\n\n{c.why}")
        angles = np.arange(0.0, 81.0, 2.0)
        self.plot.data = (angles, 100.0 * c.curves.strain_at("graft_AM", angles),
                          100.0 * self.scene.plan.reference.curves.strain_at("aACL", angles))

    def _lachman(self) -> None:
        force = float(self.force.value)
        curves = self.scene.curves(None if self.intact.value else self.candidate_id).lachman
        moved = " (the tibia shown in the test's pose)" if force > 0 and curves.coordinates else ""
        self.lachman_text.content = (f"Lachman at {curves.flexion_deg:g}°: {force:.0f} N gives "
                                     f"**{curves.at(force):.1f} mm** anterior translation{moved}")

    def look(self, view: str) -> None:
        """Every connected client's camera to one of the surgeon's views of the joint."""
        position, up = VIEWS[view]
        if self.scene.injured.spec.side == "left":
            position = (position[0], position[1], -position[2])
        for client in self.server.get_clients().values():
            with client.atomic():
                client.camera.up_direction = up
                client.camera.position = position
                client.camera.look_at = JOINT_CENTRE

    def _play(self) -> None:
        if self.playing:
            return
        self.playing = True

        def run():
            try:
                for angle in [*np.arange(80.0, -1.0, -2.0), *np.arange(0.0, 81.0, 2.0)]:
                    self.slider.value = float(angle)  # triggers pose()
                    time.sleep(0.04)
            finally:
                self.playing = False

        threading.Thread(target=run, daemon=True).start()

    def stop(self) -> None:
        self.server.stop()


def _legend() -> str:
    stops = " → ".join(f"{s * 100:.0f} % rgb{c}" for s, c in SCALE_STOPS)
    return (f"**Strain colour scale**: slack rgb{SLACK_RGB}; taut {stops} and above (red at ≥ {SCALE_MAX * 100:.0f} %). "
            "Spheres: tibial tunnel sites, coloured by rank (blue best), labelled #rank.")
