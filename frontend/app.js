// acldss web app: plain JavaScript over the REST API (/api/v1), no build step.
"use strict";

const LIGAMENTS = ["aACL", "pACL", "aPCL", "pPCL", "aMCL", "iMCL", "pMCL", "aDMCL", "pDMCL", "LCL"];
const view = document.getElementById("view");

// ---------- API ----------
async function call(method, path, body, { form = false, headers = {} } = {}) {
  const token = sessionStorage.getItem("token");
  const init = { method, headers: { ...headers } };
  if (token) init.headers.Authorization = `Bearer ${token}`;
  if (form) { init.body = new URLSearchParams(body); }
  else if (body !== undefined) { init.headers["Content-Type"] = "application/json"; init.body = JSON.stringify(body); }
  const response = await fetch(path, init);
  let data = null;
  try { data = await response.json(); } catch (_) { data = null; }
  if (response.status === 401 && !path.endsWith("/auth/token")) { logout(); }
  return { status: response.status, data };
}

function logout() { sessionStorage.removeItem("token"); location.hash = "#/login"; }
document.getElementById("logout").addEventListener("click", logout);

// ---------- DOM helpers ----------
function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k.startsWith("on")) el.addEventListener(k.slice(2), v);
    else if (v === true) el.setAttribute(k, "");
    else if (v !== false && v !== null && v !== undefined) el.setAttribute(k, v);
  }
  for (const c of children.flat()) el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  return el;
}

function field(id, label, input, { unit = "", help = "" } = {}) {
  input.id = id;
  input.setAttribute("aria-describedby", `${id}-error`);
  return h("div", { class: "field" }, h("label", { for: id }, label),
    input, unit ? h("span", { class: "unit" }, unit) : "",
    help ? h("div", { class: "help" }, help) : "", h("div", { class: "error", id: `${id}-error`, role: "alert" }));
}

const num = (attrs = {}) => h("input", { type: "number", step: "any", ...attrs });
const select = (options, value) => h("select", {}, options.map(([v, t]) => h("option", { value: v, selected: v === value }, t)));

function showErrors(container, detail, prefix) {
  // 422 details: [{loc: ["body", "field", ...], msg}] -> the message under the field's input
  container.querySelectorAll(".error").forEach((e) => { e.textContent = ""; });
  const general = [];
  for (const d of Array.isArray(detail) ? detail : [{ loc: [], msg: String(detail) }]) {
    const loc = (d.loc || []).filter((p) => p !== "body");
    const target = loc.length ? container.querySelector(`#${prefix}-${loc[0]}-error`) : null;
    const text = `${loc.slice(1).join(" ")} ${d.msg}`.trim();
    if (target) target.textContent = text; else general.push(`${loc.join(".")}: ${d.msg}`);
  }
  const box = container.querySelector(`#${prefix}-form-error`);
  if (box) box.textContent = general.join("; ");
}

// ---------- routing ----------
async function route() {
  const token = sessionStorage.getItem("token");
  document.getElementById("logout").hidden = !token;
  const hash = location.hash || "#/patients";
  if (!token && hash !== "#/login") { location.hash = "#/login"; return; }
  view.replaceChildren();
  let m;
  if (hash === "#/login") return loginView();
  if (hash === "#/patients") return patientsView();
  if (hash === "#/patients/new") return patientFormView(null);
  if ((m = hash.match(/^#\/patients\/(\d+)\/edit$/))) return patientFormView(Number(m[1]));
  if ((m = hash.match(/^#\/patients\/(\d+)$/))) return patientView(Number(m[1]));
  location.hash = "#/patients";
}
window.addEventListener("hashchange", route);

// ---------- log in ----------
function loginView() {
  const form = h("form", { id: "login-form" },
    h("h1", {}, "Log in"),
    field("login-username", "User name", h("input", { autocomplete: "username", required: true })),
    field("login-password", "Password", h("input", { type: "password", autocomplete: "current-password", required: true })),
    h("div", { class: "error", id: "login-form-error", role: "alert" }),
    h("button", { type: "submit" }, "Log in"));
  form.addEventListener("submit", async (e) => {
    e.preventDefault();
    const r = await call("POST", "/api/v1/auth/token",
      { username: form.querySelector("#login-username").value, password: form.querySelector("#login-password").value }, { form: true });
    if (r.status !== 200) { form.querySelector("#login-form-error").textContent = "Wrong user name or password."; return; }
    sessionStorage.setItem("token", r.data.access_token);
    location.hash = "#/patients";
  });
  view.append(h("section", {}, form));
  form.querySelector("#login-username").focus();
}

// ---------- patients ----------
async function patientsView() {
  const search = h("input", { id: "patient-search", type: "search", placeholder: "code contains…" });
  const table = h("table", { id: "patient-table" });
  async function load() {
    const r = await call("GET", `/api/v1/patients?limit=200&code=${encodeURIComponent(search.value)}`);
    table.replaceChildren(h("thead", {}, h("tr", {}, ["Code", "Birth year", "Sex", "Height m", "Mass kg", "Injured side"].map((t) => h("th", {}, t)))),
      h("tbody", {}, (r.data?.items || []).map((p) => h("tr", {},
        h("td", {}, h("a", { href: `#/patients/${p.id}` }, p.code)), h("td", {}, p.birth_year), h("td", {}, p.sex),
        h("td", {}, p.height_m), h("td", {}, p.mass_kg), h("td", {}, p.injured_side)))));
  }
  search.addEventListener("input", load);
  view.append(h("section", {}, h("h1", {}, "Patients"),
    h("div", { class: "row" }, field("patient-search", "Search by pseudonymous code", search),
      h("div", {}, h("a", { href: "#/patients/new" }, h("button", { type: "button", id: "new-patient" }, "New patient")))),
    table));
  await load();
}

async function patientFormView(id) {
  const existing = id ? (await call("GET", `/api/v1/patients/${id}`)).data : null;
  const mri = id ? (await call("GET", `/api/v1/patients/${id}/mri`)).data : {};
  const v = (k, d = "") => (existing ? existing[k] : d);
  const form = h("form", { id: "patient-form", novalidate: true },
    h("h1", {}, id ? `Edit patient ${existing.code}` : "New patient"),
    field("patient-code", "Pseudonymous code", h("input", { value: v("code") }), { help: "No names: letters, digits, . _ - only." }),
    h("div", { class: "row" },
      field("patient-birth_year", "Birth year", num({ value: v("birth_year"), step: 1 })),
      field("patient-sex", "Sex", select([["female", "female"], ["male", "male"], ["other", "other"]], v("sex", "female"))),
      field("patient-injured_side", "Injured side", select([["right", "right"], ["left", "left"]], v("injured_side", "right")))),
    h("div", { class: "row" },
      field("patient-height_m", "Height", num({ value: v("height_m") }), { unit: "m" }),
      field("patient-mass_kg", "Mass", num({ value: v("mass_kg") }), { unit: "kg" })),
    h("h2", {}, "MRI ligament lengths (optional)"),
    h("div", { class: "row" }, ["acl", "pcl", "mcl", "lcl"].map((l) =>
      field(`mri-${l}_length_mm`, `${l.toUpperCase()} length`, num({ value: mri?.[`${l}_length_mm`] ?? "" }), { unit: "mm" }))),
    h("div", { class: "error", id: "patient-form-error", role: "alert" }),
    h("button", { type: "submit" }, "Save"));
  form.addEventListener("submit", async (e) => {
    e.preventDefault();
    const val = (k) => form.querySelector(`#patient-${k}`).value;
    const body = { code: val("code"), birth_year: val("birth_year") === "" ? null : Number(val("birth_year")),
      sex: val("sex"), height_m: val("height_m") === "" ? null : Number(val("height_m")),
      mass_kg: val("mass_kg") === "" ? null : Number(val("mass_kg")), injured_side: val("injured_side") };
    const r = await call(id ? "PUT" : "POST", id ? `/api/v1/patients/${id}` : "/api/v1/patients", body);
    if (r.status === 422) { showErrors(form, r.data.detail, "patient"); return; }
    if (r.status !== 200 && r.status !== 201) { form.querySelector("#patient-form-error").textContent = r.data?.detail || "Could not save."; return; }
    const lengths = {};
    for (const l of ["acl", "pcl", "mcl", "lcl"]) {
      const x = form.querySelector(`#mri-${l}_length_mm`).value;
      if (x !== "") lengths[`${l}_length_mm`] = Number(x);
    }
    const m = await call("PUT", `/api/v1/patients/${r.data.id}/mri`, lengths);
    if (m.status === 422) { showErrors(form, m.data.detail, "mri"); return; }
    location.hash = `#/patients/${r.data.id}`;
  });
  view.append(h("section", {}, form));
}

// ---------- one patient ----------
async function patientView(id) {
  const patient = (await call("GET", `/api/v1/patients/${id}`)).data;
  if (!patient) { view.append(h("section", {}, "No such patient.")); return; }
  view.append(h("section", {}, h("h1", {}, `Patient ${patient.code}`),
    h("p", {}, `${patient.sex}, born ${patient.birth_year}, ${patient.height_m} m, ${patient.mass_kg} kg, injured side ${patient.injured_side} · `,
      h("a", { href: `#/patients/${id}/edit` }, "edit"))));
  view.append(lachmanSection(id), calibrationSection(id), planSection(id));
}

function lachmanSection(id) {
  const rows = h("tbody", { id: "lachman-rows" });
  const plot = h("div", { class: "plot", id: "lachman-entry-plot" });
  const section = h("section", { id: "lachman" }, h("h2", {}, "Lachman test"));
  function addRow(force = "", translation = "") {
    const tr = h("tr", {},
      h("td", {}, h("input", { type: "number", step: "any", class: "force", "aria-label": "force in N", value: force })),
      h("td", {}, h("input", { type: "number", step: "any", class: "translation", "aria-label": "anterior translation in mm", value: translation })),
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
    form.querySelector("#lachman-form-error").textContent = "";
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

function jobPanel(prefix) {
  const bar = h("div", {});
  const text = h("div", { id: `${prefix}-status`, "aria-live": "polite" });
  const cancel = h("button", { type: "button", class: "secondary", id: `${prefix}-cancel`, hidden: true }, "Cancel");
  const panel = h("div", { id: `${prefix}-progress` }, h("div", { class: "progress", role: "progressbar", "aria-label": `${prefix} progress` }, bar), text, cancel);
  async function follow(statusUrl, done) {
    cancel.hidden = false;
    cancel.onclick = () => call("POST", `${statusUrl}/cancel`);
    for (;;) {
      const job = (await call("GET", statusUrl)).data;
      bar.style.width = `${Math.round(job.progress * 100)}%`;
      text.textContent = `${job.status}` + (job.queue_position ? ` — position ${job.queue_position} in the queue` : "") + (job.message ? ` — ${job.message}` : "") +
        (job.error ? ` — ${job.error}` : "");
      if (["succeeded", "failed", "cancelled"].includes(job.status)) { cancel.hidden = true; if (job.status === "succeeded") await done(job); return job; }
      await new Promise((r) => setTimeout(r, 500));
    }
  }
  return { panel, follow };
}

function calibrationSection(id) {
  const section = h("section", { id: "calibration" }, h("h2", {}, "Calibration"),
    h("p", { class: "help" }, "Fits the knee model's ligaments to the injured knee's Lachman test (dissertation eq. 3.7); the healthy knee's test, if given, fits the intact twin's ACL."));
  const starts = num({ value: 8, step: 1, min: 1, max: 64 });
  const { panel, follow } = jobPanel("calibration");
  const result = h("div", { id: "calibration-result" });
  const button = h("button", { type: "button", id: "calibrate" }, "Calibrate");
  const error = h("div", { class: "error", id: "calibration-form-error", role: "alert" });
  button.addEventListener("click", async () => {
    error.textContent = "";
    const r = await call("POST", `/api/v1/patients/${id}/calibrations`, { starts: Number(starts.value) });
    if (r.status !== 202) { error.textContent = (r.data?.detail?.[0]?.msg) || r.data?.detail || "Could not start."; return; }
    await follow(r.data.status_url, async (job) => showCalibration((await call("GET", job.result_url)).data));
  });
  function showCalibration(c) {
    const plot = h("div", { class: "plot", id: "fit-plot" });
    const flagged = new Set(c.unidentifiable);
    const table = h("table", { id: "parameter-table" }, h("thead", {}, h("tr", {}, ["Bundle", "Stiffness (N per unit strain)", "Reference strain"].map((t) => h("th", {}, t)))),
      h("tbody", {}, Object.entries(c.parameters).map(([name, p]) => h("tr", {}, h("td", {}, name),
        h("td", {}, p.stiffness_n.toFixed(0), flagged.has(`${name}.stiffness_n`) ? h("span", { class: "flag", title: "the test cannot identify it" }, " *") : ""),
        h("td", {}, p.reference_strain.toFixed(3), flagged.has(`${name}.reference_strain`) ? h("span", { class: "flag", title: "the test cannot identify it" }, " *") : "")))));
    result.replaceChildren(h("p", { id: "calibration-rms" }, `Fit RMS ${c.rms_mm.toFixed(2)} mm over ${c.points.length} points; ${c.starts} starts, ${c.near_optimal} near-optimal.`),
      plot, table, h("p", { class: "help" }, "* not identifiable from this test: read nothing into these values."));
    Plotly.newPlot(plot, [
      { x: c.points.map((p) => p.measured_mm), y: c.points.map((p) => p.force_n), mode: "markers", name: "measured" },
      { x: c.points.map((p) => p.fitted_mm), y: c.points.map((p) => p.force_n), mode: "lines+markers", name: "fitted" }],
      { margin: { t: 20, r: 10 }, xaxis: { title: "anterior translation (mm)" }, yaxis: { title: "force (N)" } }, { responsive: true });
  }
  section.append(h("div", { class: "row" }, field("calibration-starts", "Optimiser starts", starts, { help: "More starts: a surer optimum, a longer wait." }),
    h("div", {}, button)), error, panel, result);
  (async () => {
    const list = (await call("GET", `/api/v1/patients/${id}/calibrations`)).data?.items || [];
    const last = list.find((j) => j.status === "succeeded");
    if (last) showCalibration((await call("GET", last.result_url)).data);
  })();
  return section;
}

function planSection(id) {
  const section = h("section", { id: "plan" }, h("h2", {}, "Surgical plan"),
    h("p", { class: "help" }, "Simulates each candidate graft on the calibrated knee and ranks them by how closely they restore the intact twin's ligament strains (Table 3.4)."));
  const single = h("input", { type: "checkbox", checked: true }), double = h("input", { type: "checkbox", checked: true });
  const augmentation = h("input", { type: "checkbox", id: "plan-am-augmentation" });
  const tensions = h("input", { value: "20, 40, 60, 90" });
  const graft = select([["bptb", "bone–patellar tendon–bone"], ["hamstring", "quadrupled hamstring"], ["quadriceps", "quadriceps tendon"]], "bptb");
  const { panel, follow } = jobPanel("plan");
  const result = h("div", { id: "plan-result" });
  const error = h("div", { class: "error", id: "plan-form-error", role: "alert" });
  const button = h("button", { type: "button", id: "start-plan" }, "Plan");
  button.addEventListener("click", async () => {
    error.textContent = "";
    const bundles = [single.checked ? "single" : null, double.checked ? "double" : null,
      augmentation.checked ? "am_augmentation" : null].filter(Boolean);
    const options = { bundles, grafts: [graft.value],
      tensions: tensions.value.split(/[,; ]+/).filter(Boolean).map((t) => ({ pretension_n: Number(t) })) };
    const r = await call("POST", `/api/v1/patients/${id}/plans`, { options });
    if (r.status !== 202) { error.textContent = (r.data?.detail || []).map?.((d) => `${(d.loc || []).slice(1).join(".")}: ${d.msg}`).join("; ") || r.data?.detail || "Could not start."; return; }
    await follow(r.data.status_url, async (job) => showPlan((await call("GET", job.result_url)).data, job.id));
  });
  function showPlan(p, jobId) {
    let selected = p.candidates[0];
    let sortKey = "rank", ascending = true;
    const table = h("table", { id: "ranking-table" });
    const heat = h("div", { class: "plot", id: "heatmap-plot" });
    const strain = h("div", { class: "plot", id: "strain-plot" });
    const lachman = h("div", { class: "plot", id: "lachman-plot" });
    const why = h("p", { id: "candidate-why" });
    const viewerBox = h("div", { id: "viewer-box" });
    const kept = (c) => (c.kept_native || []).map((b) => `${b} (native)`).join(", ");
    const columns = [["rank", "Rank", (c) => c.rank], ["id", "Candidate", (c) => c.id], ["error", "Strain error", (c) => c.ranking_error],
      ["lax", "134 N vs intact (mm)", (c) => c.lachman.difference_from_intact_mm], ["ikdc", "IKDC", (c) => c.lachman.ikdc_grade],
      ["gait", "Gait peak graft strain", (c) => c.activities.gait.peak_graft_strain], ["pareto", "Pareto", (c) => (c.pareto ? 0 : 1)], ["kept", "Native bundle kept", kept]];
    function drawTable() {
      const rows = [...p.candidates].sort((a, b) => { const f = columns.find((c) => c[0] === sortKey)[2]; const x = f(a), y = f(b); return (x < y ? -1 : x > y ? 1 : 0) * (ascending ? 1 : -1); });
      table.replaceChildren(h("thead", {}, h("tr", {}, columns.map(([key, label]) => h("th", { "aria-sort": key === sortKey ? (ascending ? "ascending" : "descending") : "none" },
        h("button", { type: "button", onclick: () => { ascending = key === sortKey ? !ascending : true; sortKey = key; drawTable(); } }, label))))),
        h("tbody", {}, rows.map((c) => h("tr", { class: c.id === selected.id ? "selected" : "", tabindex: 0, "data-id": c.id,
          onclick: () => choose(c), onkeydown: (e) => { if (e.key === "Enter") choose(c); } },
          h("td", {}, c.rank), h("td", {}, c.id), h("td", {}, c.ranking_error.toFixed(2)), h("td", {}, c.lachman.difference_from_intact_mm.toFixed(1)),
          h("td", {}, c.lachman.ikdc_grade), h("td", {}, `${(c.activities.gait.peak_graft_strain * 100).toFixed(1)} %`), h("td", {}, c.pareto ? "yes" : ""), h("td", {}, kept(c))))));
    }
    function drawHeat() {
      const kind = (c) => c.kind || (c.bundles === 1 ? "single" : "double");
      const same = p.candidates.filter((c) => kind(c) === kind(selected) && c.graft === selected.graft && c.pretension_n === selected.pretension_n);
      const offsets = p.options.tibial_offsets_mm;
      const order = same.sort((a, b) => offsets.findIndex((o) => o[0] === a.tibial_offset_mm[0] && o[1] === a.tibial_offset_mm[1]) -
        offsets.findIndex((o) => o[0] === b.tibial_offset_mm[0] && o[1] === b.tibial_offset_mm[1]));
      const cols = [...LIGAMENTS, "total"];
      Plotly.react(heat, [{ type: "heatmap", x: cols, y: order.map((c) => `[${c.tibial_offset_mm.map((v) => v.toFixed(1)).join(", ")}]`),
        z: order.map((c) => cols.map((l) => c.strain_error[l])), colorscale: "YlOrRd", hoverongaps: false }],
        { title: { text: `Strain error per ligament and tibial position (${{ single: "single", double: "double", am_augmentation: "anteromedial augmentation, native pACL kept" }[kind(selected)]}, ${selected.pretension_n ?? `${selected.resting_length_change_pct} %`}${selected.pretension_n === undefined ? "" : " N"})`, font: { size: 13 } },
          margin: { t: 40, l: 110 }, yaxis: { title: "tibial offset [ant, lat] mm" } }, { responsive: true });
    }
    function drawCurves() {
      const ref = p.reference.curves;
      const traces = [{ x: ref.flexion_deg, y: ref.strain.aACL, name: "intact aACL", line: { dash: "dot" } },
        { x: selected.curves.flexion_deg, y: selected.curves.strain.graft_AM, name: "graft AM" }];
      if (selected.curves.strain.graft_PL) traces.push({ x: ref.flexion_deg, y: ref.strain.pACL, name: "intact pACL", line: { dash: "dot" } },
        { x: selected.curves.flexion_deg, y: selected.curves.strain.graft_PL, name: "graft PL" });
      Plotly.react(strain, traces, { margin: { t: 20 }, xaxis: { title: "flexion (deg)", range: [0, 80] }, yaxis: { title: "strain" } }, { responsive: true });
      const L = (c, name, dash) => ({ x: c.lachman.anterior_translation_mm, y: c.lachman.force_n, name, line: { dash } });
      Plotly.react(lachman, [L(ref, "intact", "dot"), L(p.acl_deficient.curves, "ACL-deficient", "dash"), L(selected.curves, selected.id, "solid")],
        { margin: { t: 20 }, xaxis: { title: "anterior translation (mm)" }, yaxis: { title: "force (N)" } }, { responsive: true });
      why.textContent = selected.why;
    }
    function choose(c) { selected = c; drawTable(); drawHeat(); drawCurves(); }
    const openViewer = h("button", { type: "button", id: "open-viewer" }, "Show in 3D");
    openViewer.addEventListener("click", async () => {
      const r = await call("POST", `/api/v1/patients/${id}/plans/${jobId}/viewer`);
      if (r.status === 201) viewerBox.replaceChildren(h("iframe", { class: "viewer", src: r.data.url, title: "3D viewer of the plan" }),
        h("a", { href: r.data.url, target: "_blank", rel: "noopener" }, "open the viewer in its own tab"));
    });
    const report = h("button", { type: "button", class: "secondary", id: "download-report" }, "Download the report (PDF)");
    report.addEventListener("click", async () => {
      const response = await fetch(`/api/v1/patients/${id}/report.pdf`, { headers: { Authorization: `Bearer ${sessionStorage.getItem("token")}` } });
      if (!response.ok) return;
      const link = h("a", { href: URL.createObjectURL(await response.blob()), download: `acldss-report-${id}.pdf` });
      document.body.append(link); link.click(); link.remove();
    });
    result.replaceChildren(h("h2", {}, "Ranking"), h("p", { class: "help" }, "Click a row to see it; click a heading to sort."), table, why,
      h("div", { class: "grid-2" }, strain, lachman), heat, h("div", { class: "row" }, h("div", {}, openViewer), h("div", {}, report)), viewerBox);
    choose(selected);
  }
  section.append(h("div", { class: "row" },
    h("fieldset", {}, h("legend", {}, "Graft bundles"), h("label", {}, single, " single (anteromedial)"), h("label", {}, double, " double"),
      h("label", {}, augmentation, " anteromedial augmentation (native posterolateral bundle kept)")),
    field("plan-tensions", "Pretensions at 30°", tensions, { unit: "N", help: "Comma-separated; the default is the dissertation's 20, 40, 60, 90 N." }),
    field("plan-graft", "Graft", graft)), h("p", { class: "help" }, "Tibial tunnel: the native footprint and an octagon of 10 mm apothem around it."),
    button, error, panel, result);
  (async () => {
    const list = (await call("GET", `/api/v1/patients/${id}/plans`)).data?.items || [];
    const last = list.find((j) => j.status === "succeeded");
    if (last) showPlan((await call("GET", last.result_url)).data, last.job_id);
  })();
  return section;
}

route();
