// The tibial footprint map of a finished plan: the plateau seen from above (anterior up),
// the native ACL attachments, the plan's grid of tunnel sites and a tunnel the surgeon places
// by dragging it, by the arrow keys on the focused map, or by typing its two coordinates.
// Each position is simulated on the plan's knees over a websocket on which the newest
// position wins; its numbers show under the map, its curves in the plan's plots, and it can
// be added to the ranking.  "Find the best position" runs optimise as a job and draws its
// optimum and the region within 5 % of it.

import { call, token } from "./api.js";
import { field, h, num } from "./dom.js";
import { jobPanel } from "./jobs.js";

const KEY_STEP_MM = 0.5, BIG_STEP_MM = 2; // an arrow key's move; with Shift
const ARROWS = { ArrowUp: [1, 0], ArrowDown: [-1, 0], ArrowRight: [0, 1], ArrowLeft: [0, -1] }; // [anterior, lateral]

const SVG = "http://www.w3.org/2000/svg";
const s = (tag, attrs = {}, ...children) => {
  const el = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs)) el.setAttribute(k, v);
  el.append(...children);
  return el;
};

// the tibial tunnel as surgeons place it: % of the plateau's depth from its anterior edge, of its
// width from its medial edge (absent in plans made before the convention)
export function tunnelPct(c) {
  const p = c.tibial_position_pct;
  return p ? `${p.anterior_posterior.toFixed(0)} %, ${p.medial_lateral.toFixed(0)} %` : "";
}

function positionOf(c, tibial) {
  const tension = c.pretension_n !== null && c.pretension_n !== undefined
    ? { pretension_n: c.pretension_n, fixation_flexion_deg: c.fixation_flexion_deg }
    : { resting_length_change_pct: c.resting_length_change_pct };
  return { bundles: c.kind, tibial_offset_mm: tibial, femoral_offset_mm: c.femoral_offset_mm, graft: c.graft, tension };
}

export function footprintSection(id, jobId, plan, { start, show, add }) {
  const numbers = h("p", { id: "whatif-numbers", "aria-live": "polite" }, "Drag the tunnel, move it with the arrow keys, or type its position to try another.");
  const addButton = h("button", { type: "button", class: "secondary", id: "whatif-add", disabled: true }, "Add to the ranking");
  const svg = s("svg", { id: "footprint-map", tabindex: 0, role: "application", "aria-roledescription": "tunnel position map",
    "aria-label": "Tibial plateau seen from above, anterior up. Arrow keys move the tibial tunnel half a millimetre, with Shift 2 mm; up is anterior, right is lateral.",
    "aria-describedby": "whatif-numbers" });
  const anterior = num({ step: "0.1" }), lateral = num({ step: "0.1" });
  const typed = h("form", { id: "whatif-typed", class: "row", novalidate: true },
    field("whatif-anterior", "Anterior of the native footprint", anterior, { unit: "mm", help: "negative: posterior" }),
    field("whatif-lateral", "Lateral of the native footprint", lateral, { unit: "mm", help: "negative: medial" }),
    h("div", {}, h("button", { type: "submit", class: "secondary", id: "whatif-try" }, "Try this position")));
  typed.addEventListener("submit", (e) => {
    e.preventDefault();
    const wanted = [Number(anterior.value), Number(lateral.value)];
    const bad = [[anterior, "whatif-anterior"], [lateral, "whatif-lateral"]].filter(([input]) => input.value === "" || !Number.isFinite(Number(input.value)));
    typed.querySelectorAll(".error").forEach((x) => { x.textContent = ""; });
    for (const [, fieldId] of bad) typed.querySelector(`#${fieldId}-error`).textContent = "a number of millimetres";
    if (!bad.length) moveTo(wanted);
  });
  svg.addEventListener("keydown", (e) => {
    const arrow = ARROWS[e.key];
    if (!arrow) return;
    e.preventDefault(); // the page does not scroll while the tunnel moves
    const step = e.shiftKey ? BIG_STEP_MM : KEY_STEP_MM;
    moveTo([here[0] + arrow[0] * step, here[1] + arrow[1] * step]);
  });
  const optimiseButton = h("button", { type: "button", class: "secondary", id: "optimise" }, "Find the best position");
  const optimum = h("p", { id: "optimum-summary", "aria-live": "polite" });
  const { panel, follow } = jobPanel("optimise");
  const section = h("section", { id: "footprint" }, h("h3", {}, "Tibial tunnel: what if it were here?"),
    h("p", { class: "help" }, "The plateau from above, anterior up, lateral to the right; mm from the native anteromedial bundle's attachment. Grey dots: the plan's tunnel sites. Click the map, then use the arrow keys (Shift: larger steps)."),
    svg, h("div", { class: "screen-only" }, typed), numbers,
    h("div", { class: "row screen-only" }, h("div", {}, addButton), h("div", {}, optimiseButton)), panel, optimum);
  const region = s("polygon", { class: "optimum-region", points: "" });
  const best = s("circle", { class: "optimum-site", r: 1.2, visibility: "hidden" });
  optimiseButton.addEventListener("click", async () => {
    const c = base;
    const asked = { bundles: c.kind, graft: c.graft, tension: positionOf(c, c.tibial_offset_mm).tension };
    const r = await call("POST", `/api/v1/patients/${id}/plans/${jobId}/optimise`, asked);
    if (r.status !== 202) { optimum.textContent = r.data?.detail?.[0]?.msg || r.data?.detail || "Could not start."; return; }
    await follow(r.data.status_url, async (job) => {
      const o = (await call("GET", job.result_url)).data;
      region.setAttribute("points", o.region_tibial_mm.map(([a, l]) => `${l},${-a}`).join(" "));
      best.setAttribute("cx", o.best.tibial_offset_mm[1]);
      best.setAttribute("cy", -o.best.tibial_offset_mm[0]);
      best.setAttribute("visibility", "visible");
      const gridBest = plan.candidates.find((x) => x.id === o.grid_best_id);
      optimum.textContent = `Best position [${o.best.tibial_offset_mm.map((v) => v.toFixed(1)).join(", ")}] mm (${tunnelPct(o.best)}): ` +
        `strain error ${o.best.ranking_error.toFixed(2)} against the grid's best ${o.grid_best_error.toFixed(2)} (${gridBest?.name || o.grid_best_id}); ` +
        `the shaded region is within 5 % of it; ${o.evaluations} positions in ${o.elapsed_s.toFixed(1)} s.`;
    });
  });
  let base = start, seq = 0, latest = null, socket = null, pending = null;
  let here = [...start.tibial_offset_mm]; // the tunnel's offset as drawn
  function place(tibial) {
    here = tibial;
    tunnel.setAttribute("cx", tibial[1]);
    tunnel.setAttribute("cy", -tibial[0]);
    anterior.value = Math.round(tibial[0] * 100) / 100;
    lateral.value = Math.round(tibial[1] * 100) / 100;
  }
  const tunnel = s("circle", { id: "whatif-tunnel", r: 1.6 });

  function connect() {
    const scheme = location.protocol === "https:" ? "wss" : "ws";
    socket = new WebSocket(`${scheme}://${location.host}/api/v1/patients/${id}/plans/${jobId}/what-if/live`);
    socket.addEventListener("open", () => {
      socket.send(JSON.stringify({ token: token() }));
      if (pending) socket.send(JSON.stringify(pending)); // a position dragged before the socket opened
    });
    socket.addEventListener("close", (e) => { if (e.code === 1008) numbers.textContent = `What-if unavailable: ${e.reason}`; });
    socket.addEventListener("message", (e) => {
      const answer = JSON.parse(e.data);
      if (answer.seq !== seq) return; // an older position's: the hand has moved on
      if (answer.error) { numbers.textContent = answer.error; addButton.disabled = true; return; }
      latest = answer.candidate;
      const c = latest;
      numbers.textContent = `[${c.tibial_offset_mm.map((v) => v.toFixed(1)).join(", ")}] mm (${tunnelPct(c)} of the plateau's depth, width): strain error ${c.ranking_error.toFixed(2)}, ` +
        `134 N ${c.lachman.difference_from_intact_mm.toFixed(1)} mm vs intact (IKDC ${c.lachman.ikdc_grade}), gait peak graft strain ${(c.activities.gait.peak_graft_strain * 100).toFixed(1)} %${c.activities.gait.measured ? "" : " (schematic sweep)"}`;
      addButton.disabled = false;
      show(c);
    });
  }
  let bounds = null; // the footprint map's, once loaded
  function allowed(tibial) {
    // on the plateau and in the search disc, as the server requires (planning/candidates.py)
    if (!bounds) return tibial;
    const box = bounds.on_plateau_mm, inside = (v, [lo, hi]) => Math.min(Math.max(v, lo), hi);
    let [a, l] = [inside(tibial[0], box.anterior), inside(tibial[1], box.lateral)];
    const r = Math.hypot(a, l), limit = bounds.search_radius_mm - 0.05;
    if (r > limit) [a, l] = [a * limit / r, l * limit / r];
    return [Math.round(a * 100) / 100, Math.round(l * 100) / 100];
  }
  function moveTo(wanted) {
    const tibial = allowed(wanted);
    place(tibial);
    seq += 1;
    pending = { seq, position: positionOf(base, tibial) };
    if (socket && socket.readyState === WebSocket.OPEN) socket.send(JSON.stringify(pending));
  }
  function mm(event) {
    const p = svg.createSVGPoint();
    p.x = event.clientX; p.y = event.clientY;
    const q = p.matrixTransform(svg.getScreenCTM().inverse());
    return [Math.round(-q.y * 10) / 10, Math.round(q.x * 10) / 10];
  }
  let dragging = false;
  svg.addEventListener("pointerdown", (e) => { dragging = true; svg.setPointerCapture(e.pointerId); moveTo(mm(e)); });
  svg.addEventListener("pointermove", (e) => { if (dragging) moveTo(mm(e)); });
  svg.addEventListener("pointerup", () => { dragging = false; });
  addButton.addEventListener("click", () => { if (latest) add(latest, pending.position); addButton.disabled = true; });

  (async () => {
    const map = (await call("GET", `/api/v1/patients/${id}/plans/${jobId}/footprint-map`)).data;
    if (!map) { numbers.textContent = "The map could not be loaded."; return; }
    bounds = map;
    const xs = map.compartments.flatMap((c) => [c.center_mm[1] - c.ml_mm / 2, c.center_mm[1] + c.ml_mm / 2]);
    const ys = map.compartments.flatMap((c) => [-c.center_mm[0] - c.ap_mm / 2, -c.center_mm[0] + c.ap_mm / 2]);
    const pad = 4, x0 = Math.min(...xs, -map.search_radius_mm) - pad, y0 = Math.min(...ys, -map.search_radius_mm) - pad;
    svg.setAttribute("viewBox", `${x0} ${y0} ${Math.max(...xs) + pad - x0} ${Math.max(...ys, map.search_radius_mm) + pad - y0}`);
    for (const c of map.compartments) {
      svg.append(s("ellipse", { class: "compartment", cx: c.center_mm[1], cy: -c.center_mm[0], rx: c.ml_mm / 2, ry: c.ap_mm / 2 }),
        s("text", { class: "map-label", x: c.center_mm[1], y: -c.center_mm[0], "text-anchor": "middle" }, `${c.name} plateau`));
    }
    svg.append(s("circle", { class: "search-disc", cx: 0, cy: 0, r: map.search_radius_mm }));
    for (const o of plan.options.tibial_offsets_mm) svg.append(s("circle", { class: "grid-site", cx: o[1], cy: -o[0], r: 0.7 }));
    for (const [name, at] of Object.entries(map.native_mm)) {
      svg.append(s("circle", { class: "native-site", cx: at[1], cy: -at[0], r: 1.0 }),
        s("text", { class: "map-label", x: at[1] + 1.5, y: -at[0] - 1.5 }, `native ${name}`));
    }
    svg.append(s("text", { class: "map-label", x: x0 + 1, y: y0 + 4 }, "anterior ↑  lateral →"), region, best, tunnel);
    place(base.tibial_offset_mm);
    connect();
  })();
  return {
    section,
    follow(c) { base = c; place(c.tibial_offset_mm); },
  };
}
