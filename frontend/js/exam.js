// The examination section of the patient page: one stress test at a time (Lachman, drawers,
// varus-valgus, rotation) as load–reading rows typed or pasted from a spreadsheet, drawn as
// they are entered, saved; and the patient's saved tests, each removable.

import { call } from "./api.js";
import { EXAM_KINDS } from "./constants.js";
import { field, h, num, select, showErrors } from "./dom.js";
import { draw as drawPlot } from "./plots.js";

const DEVICE_LABELS = { unspecified: "not recorded", instrumented: "instrumented device", navigation: "navigation" };

export function examSection(id) {
  const rows = h("tbody", { id: "exam-rows" });
  const plot = h("div", { class: "plot screen-only", id: "exam-entry-plot" });
  const section = h("section", { id: "exam" }, h("h2", {}, "Examination"),
    h("p", { class: "help" }, "Every test of either knee helps the calibration tell the ligaments apart: the injured knee's Lachman or anterior drawer is required; the healthy knee's tests fit its ACL; varus-valgus fits the collaterals."));
  const kindSelect = select(Object.entries(EXAM_KINDS).map(([k, t]) => [k, t.label]), "lachman");
  const deviceSelect = h("select", {});
  const flexion = num({});
  const loadHead = h("th", {});
  const readingHead = h("th", {});
  const kind = () => EXAM_KINDS[kindSelect.value];

  function addRow(load = "", reading = "") {
    const tr = h("tr", {},
      h("td", {}, num({ class: "load", "aria-label": kind().loadLabel, value: load })),
      h("td", {}, num({ class: "reading", "aria-label": kind().readingLabel, value: reading })),
      h("td", {}, h("button", { type: "button", class: "secondary", onclick: () => { tr.remove(); draw(); } }, "Remove")));
    tr.querySelectorAll("input").forEach((i) => i.addEventListener("input", draw));
    rows.append(tr);
  }
  function points() {
    const t = kind();
    return [...rows.querySelectorAll("tr")].map((tr) => [tr.querySelector(".load").value, tr.querySelector(".reading").value])
      .filter(([a, b]) => a !== "" && b !== "").map(([a, b]) => ({ [t.load]: Number(a), [t.reading]: Number(b) }));
  }
  function draw() {
    const t = kind();
    const p = points();
    drawPlot(plot, [{ x: p.map((q) => q[t.reading]), y: p.map((q) => q[t.load]), mode: "lines+markers", name: "entered" }],
      { x: t.readingLabel, y: t.loadLabel });
  }
  function chooseKind() {
    // a new kind: its devices, its usual flexion, its columns and its load levels to fill in
    const t = kind();
    deviceSelect.replaceChildren(...t.devices.map((d) => h("option", { value: d }, DEVICE_LABELS[d] || d)));
    flexion.value = t.flexion;
    loadHead.textContent = t.loadLabel;
    readingHead.textContent = t.readingLabel;
    rows.replaceChildren();
    for (const level of t.levels) addRow(level, level === 0 ? 0 : "");
    setTimeout(draw, 0); // once the section is on the page
  }
  kindSelect.addEventListener("change", chooseKind);
  const paste = h("textarea", { rows: 3, cols: 30, placeholder: "Paste two columns from a spreadsheet: load, reading" });
  paste.addEventListener("paste", (e) => {
    e.preventDefault();
    const text = (e.clipboardData || window.clipboardData).getData("text");
    rows.replaceChildren();
    for (const line of text.split(/\r?\n/)) {
      const cells = line.trim().split(/[\t,; ]+/);
      if (cells.length >= 2 && !isNaN(Number(cells[0]))) addRow(cells[0], cells[1]);
    }
    draw();
  });
  const form = h("form", { id: "exam-form", novalidate: true },
    h("div", { class: "row" },
      field("exam-kind", "Test", kindSelect),
      field("exam-knee", "Which knee", select([["injured", "injured"], ["contralateral", "contralateral (healthy)"]], "injured")),
      field("exam-device", "Device", deviceSelect),
      field("exam-flexion_deg", "Knee flexion", flexion, { unit: "deg" }),
      field("exam-date", "Date", h("input", { type: "date" }))),
    h("table", {}, h("thead", {}, h("tr", {}, loadHead, readingHead, h("th", {}, ""))), rows),
    h("div", { id: "exam-points-error", class: "error", role: "alert" }),
    h("div", { class: "row" }, h("div", {}, h("button", { type: "button", class: "secondary", id: "add-row", onclick: () => addRow() }, "Add row")),
      field("exam-paste", "Paste", paste)),
    h("div", { class: "error", id: "exam-form-error", role: "alert" }),
    h("button", { type: "submit", id: "save-exam" }, "Save test"));
  const saved = h("ul", { id: "exam-saved" });
  form.addEventListener("submit", async (e) => {
    e.preventDefault();
    const val = (k) => form.querySelector(`#exam-${k}`).value;
    const body = { kind: val("kind"), device: val("device"), flexion_deg: Number(val("flexion_deg")), knee: val("knee"), date: val("date") || null, points: points() };
    const r = await call("POST", `/api/v1/patients/${id}/exam-tests`, body);
    if (r.status === 422) { showErrors(form, r.data.detail, "exam"); return; }
    form.querySelectorAll(".error").forEach((x) => { x.textContent = ""; });
    await loadSaved();
  });
  function describe(t) {
    const k = EXAM_KINDS[t.kind];
    const unit = (field) => (field.endsWith("_mm") ? "mm" : field.endsWith("_deg") ? "°" : field.endsWith("_nm") ? "N·m" : "N");
    return `${k.label}, ${t.knee} knee, ${DEVICE_LABELS[t.device] || t.device}, ${t.flexion_deg}°: ` +
      t.points.map((p) => `${p[k.load]} ${unit(k.load)} → ${p[k.reading]} ${unit(k.reading)}`).join(", ");
  }
  async function loadSaved() {
    const r = await call("GET", `/api/v1/patients/${id}/exam-tests?limit=100`);
    saved.replaceChildren(...(r.data?.items || []).map((t) => h("li", { "data-kind": t.kind, "data-knee": t.knee }, describe(t), " ",
      h("button", { type: "button", class: "secondary remove-test", onclick: async () => { await call("DELETE", `/api/v1/patients/${id}/exam-tests/${t.id}`); await loadSaved(); } }, "Remove"))));
  }
  section.append(form, plot, h("h2", {}, "Saved tests"),
    h("p", { class: "help" }, "A calibration uses the newest test of each kind and knee."), saved);
  chooseKind();
  loadSaved();
  return section;
}
