// The Lachman section of the patient page: force–translation rows typed or pasted from a
// spreadsheet, drawn as they are entered, saved as a test, and the patient's saved tests.

import { call } from "./api.js";
import { field, h, num, select, showErrors } from "./dom.js";

export function lachmanSection(id) {
  const rows = h("tbody", { id: "lachman-rows" });
  const plot = h("div", { class: "plot", id: "lachman-entry-plot" });
  const section = h("section", { id: "lachman" }, h("h2", {}, "Lachman test"));
  function addRow(force = "", translation = "") {
    const tr = h("tr", {},
      h("td", {}, num({ class: "force", "aria-label": "force in N", value: force })),
      h("td", {}, num({ class: "translation", "aria-label": "anterior translation in mm", value: translation })),
      h("td", {}, h("button", { type: "button", class: "secondary", onclick: () => { tr.remove(); draw(); } }, "Remove")));
    tr.querySelectorAll("input").forEach((i) => i.addEventListener("input", draw));
    rows.append(tr);
  }
  function points() {
    return [...rows.querySelectorAll("tr")].map((tr) => ({ force_n: tr.querySelector(".force").value, anterior_translation_mm: tr.querySelector(".translation").value }))
      .filter((p) => p.force_n !== "" && p.anterior_translation_mm !== "").map((p) => ({ force_n: Number(p.force_n), anterior_translation_mm: Number(p.anterior_translation_mm) }));
  }
  function draw() {
    const p = points();
    Plotly.react(plot, [{ x: p.map((q) => q.anterior_translation_mm), y: p.map((q) => q.force_n), mode: "lines+markers", name: "entered" }],
      { margin: { t: 20, r: 10 }, xaxis: { title: "anterior translation (mm)" }, yaxis: { title: "force (N)" } }, { responsive: true });
  }
  const paste = h("textarea", { rows: 3, cols: 30, placeholder: "Paste two columns from a spreadsheet: force, translation" });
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
  const form = h("form", { id: "lachman-form", novalidate: true },
    h("div", { class: "row" },
      field("lachman-device", "Device", select([["KT-1000", "KT-1000"], ["KT-2000", "KT-2000"], ["Rolimeter", "Rolimeter"], ["other", "other"]], "KT-1000")),
      field("lachman-flexion_deg", "Knee flexion", num({ value: 25 }), { unit: "deg", help: "Lachman: about 20-30°." }),
      field("lachman-knee", "Which knee", select([["injured", "injured"], ["contralateral", "contralateral (healthy)"]], "injured")),
      field("lachman-date", "Date", h("input", { type: "date" }))),
    h("table", {}, h("thead", {}, h("tr", {}, h("th", {}, "Force (N)"), h("th", {}, "Anterior translation (mm)"), h("th", {}, ""))), rows),
    h("div", { id: "lachman-points-error", class: "error", role: "alert" }),
    h("div", { class: "row" }, h("div", {}, h("button", { type: "button", class: "secondary", id: "add-row", onclick: () => addRow() }, "Add row")),
      field("lachman-paste", "Paste", paste)),
    h("div", { class: "error", id: "lachman-form-error", role: "alert" }),
    h("button", { type: "submit", id: "save-lachman" }, "Save test"));
  const saved = h("ul", { id: "lachman-saved" });
  form.addEventListener("submit", async (e) => {
    e.preventDefault();
    const val = (k) => form.querySelector(`#lachman-${k}`).value;
    const body = { device: val("device"), flexion_deg: Number(val("flexion_deg")), knee: val("knee"), date: val("date") || null, points: points() };
    const r = await call("POST", `/api/v1/patients/${id}/lachman-tests`, body);
    if (r.status === 422) { showErrors(form, r.data.detail, "lachman"); return; }
    form.querySelectorAll(".error").forEach((x) => { x.textContent = ""; });
    await loadSaved();
  });
  async function loadSaved() {
    const r = await call("GET", `/api/v1/patients/${id}/lachman-tests`);
    saved.replaceChildren(...(r.data?.items || []).map((t) => h("li", {}, `${t.knee} knee, ${t.device}, ${t.flexion_deg}°: ` +
      t.points.map((p) => `${p.force_n} N → ${p.anterior_translation_mm} mm`).join(", "))));
  }
  for (const [f, x] of [[0, 0], [30, ""], [67, ""], [89, ""], [134, ""]]) addRow(f, x);
  section.append(form, plot, h("h2", {}, "Saved tests"), saved);
  setTimeout(draw, 0);
  loadSaved();
  return section;
}
