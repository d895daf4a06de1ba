// A plan's result as a surgeon reads it: the recommendation first (the best candidate in words,
// how sure the ranking is, its curves against the intact knee), then the ranking (the top ten,
// the rest on request) with the Table 3.4 heat map of the candidate chosen, the footprint map to
// try the tunnel elsewhere (what-if) and the 3D viewer.

import { call } from "./api.js";
import { LIGAMENTS } from "./constants.js";
import { h } from "./dom.js";
import { footprintSection, tunnelPct } from "./footprint.js";
import { draw } from "./plots.js";
import { viewerButton } from "./viewer.js";

const TOP = 10;
const KIND_WORDS = { single: "single bundle", double: "double bundle", am_augmentation: "anteromedial augmentation, native pACL kept" };

// a candidate in words (the server's planning/naming.py); plans stored before it show their codes
export const nameOf = (c) => c.name || c.id;

// the measured walk's interval over every muscle coordination, else the schematic sweep's value
const gaitCell = (g) => (g.measured && g.peak_graft_strain_interval
  ? `${(g.peak_graft_strain_interval[0] * 100).toFixed(1)}–${(g.peak_graft_strain_interval[1] * 100).toFixed(1)} %`
  : `${(g.peak_graft_strain * 100).toFixed(1)} % (schematic)`);

// how sure the ranking is: the samples' verdict where the plan drew knees from the calibration's
// uncertainty, else the margin to the runner-up and what would measure it
function sureness(p) {
  const [best, second] = p.candidates;
  if (p.uncertainty) {
    return h("p", { id: "ranking-sureness", class: p.uncertainty.clearly_best ? "" : "warning" },
      h("span", { id: "uncertainty-summary" }, p.uncertainty.summary));
  }
  const margin = second ? `The runner-up's strain error is ${(second.ranking_error - best.ranking_error).toFixed(2)} higher ` +
    `(${(100 * (second.ranking_error - best.ranking_error) / Math.max(best.ranking_error, 1e-9)).toFixed(0)} %). ` : "";
  return h("p", { id: "ranking-sureness", class: "warning" }, `${margin}Planned on the calibrated knee alone, so how sure this ranking is ` +
    "was not measured: plan again with knees drawn from the calibration's uncertainty to see each candidate's chance of being best.");
}

export function showPlan(result, id, p, jobId) {
  const best = p.candidates[0];
  let selected = best, sortKey = "rank", ascending = true, everyRow = false;
  const table = h("table", { id: "ranking-table" });
  const toggle = h("button", { type: "button", class: "secondary screen-only", id: "ranking-toggle", "aria-controls": "ranking-table" });
  const rest = h("p", { class: "print-only", id: "ranking-rest" });
  const heat = h("div", { class: "plot", id: "heatmap-plot" });
  const strain = h("div", { class: "plot", id: "strain-plot" });
  const lachman = h("div", { class: "plot", id: "lachman-plot" });
  const curvesOf = h("h3", { id: "curves-of" });
  const back = h("button", { type: "button", class: "secondary screen-only", id: "show-recommended", hidden: true, onclick: () => choose(best) },
    "Back to the recommendation");
  const why = h("p", { id: "candidate-why" });
  const viewerBox = h("div", { id: "viewer-box", class: "screen-only" });
  const kept = (c) => (c.kept_native || []).map((b) => `${b} (native)`).join(", ");
  const sure = p.uncertainty ? [["p_best", "P(best)", (c) => -c.p_best], ["range", "Rank, 90 % of knees", (c) => c.rank_interval[1]]] : [];
  const columns = [["rank", "Rank", (c) => c.rank], ["name", "Candidate", (c) => nameOf(c)], ...sure, ["error", "Strain error", (c) => c.ranking_error],
    ["lax", "134 N vs intact (mm)", (c) => c.lachman.difference_from_intact_mm], ["ikdc", "IKDC", (c) => c.lachman.ikdc_grade],
    ["gait", "Gait peak graft strain (walk, every coordination)", (c) => c.activities.gait.peak_graft_strain], ["pareto", "Pareto", (c) => (c.pareto ? 0 : 1)], ["kept", "Native bundle kept", kept],
    ["tunnel", "Tibial tunnel (% AP, % ML)", (c) => (c.tibial_position_pct ? c.tibial_position_pct.anterior_posterior : 0)]];

  function drawTable() {
    const key = columns.find((c) => c[0] === sortKey)[2];
    const sorted = [...p.candidates].sort((a, b) => { const x = key(a), y = key(b); return (x < y ? -1 : x > y ? 1 : 0) * (ascending ? 1 : -1); });
    const rows = everyRow ? sorted : sorted.slice(0, TOP);
    table.replaceChildren(h("caption", {}, everyRow ? `All ${sorted.length} candidates` : `The first ${rows.length} of ${sorted.length} candidates`),
      h("thead", {}, h("tr", {}, columns.map(([k, label]) => h("th", { scope: "col", "aria-sort": k === sortKey ? (ascending ? "ascending" : "descending") : "none" },
        h("button", { type: "button", onclick: () => { ascending = k === sortKey ? !ascending : true; sortKey = k; drawTable(); } }, label))))),
      h("tbody", {}, rows.map((c) => h("tr", { class: c.id === selected.id ? "selected" : "", tabindex: 0, "data-id": c.id, title: c.id,
        "aria-selected": c.id === selected.id ? "true" : "false", onclick: () => choose(c), onkeydown: (e) => { if (e.key === "Enter") choose(c); } },
        h("td", {}, c.rank), h("td", { class: "candidate-name" }, nameOf(c)),
        p.uncertainty ? [h("td", {}, probabilityBar(c.p_best)), h("td", {}, rankRange(c.rank_interval, p.candidates.length))] : [],
        h("td", {}, c.ranking_error.toFixed(2)), h("td", {}, c.lachman.difference_from_intact_mm.toFixed(1)),
        h("td", {}, c.lachman.ikdc_grade), h("td", { class: "gait-cell" }, gaitCell(c.activities.gait)), h("td", {}, c.pareto ? "yes" : ""), h("td", {}, kept(c)),
        h("td", { class: "tunnel-pct" }, tunnelPct(c))))));
    toggle.hidden = sorted.length <= TOP;
    toggle.textContent = everyRow ? `Show the first ${TOP} only` : `Show all ${sorted.length} candidates`;
    toggle.setAttribute("aria-expanded", String(everyRow));
    rest.textContent = !everyRow && sorted.length > TOP ? `${sorted.length - TOP} more candidates are not printed.` : "";
  }
  toggle.addEventListener("click", () => { everyRow = !everyRow; drawTable(); });

  function drawHeat() {
    const kind = (c) => c.kind || (c.bundles === 1 ? "single" : "double");
    const same = p.candidates.filter((c) => kind(c) === kind(selected) && c.graft === selected.graft && c.pretension_n === selected.pretension_n);
    const offsets = p.options.tibial_offsets_mm;
    const at = (c) => offsets.findIndex((o) => o[0] === c.tibial_offset_mm[0] && o[1] === c.tibial_offset_mm[1]);
    const order = same.sort((a, b) => at(a) - at(b));
    const cols = [...LIGAMENTS, "total"];
    const tension = selected.pretension_n ?? `${selected.resting_length_change_pct} %`;
    draw(heat, [{ type: "heatmap", x: cols, y: order.map((c) => `[${c.tibial_offset_mm.map((v) => v.toFixed(1)).join(", ")}]`),
      z: order.map((c) => cols.map((l) => c.strain_error[l])), colorscale: "YlOrRd", hoverongaps: false,
      colorbar: { title: { text: "strain error" } } }],
    { x: "ligament bundle", y: "tibial offset [anterior, lateral] (mm)", layout: { margin: { t: 40, l: 110 } },
      title: `Strain error per ligament and tibial position (${KIND_WORDS[kind(selected)]}, ${tension}${selected.pretension_n === undefined ? "" : " N"})` });
  }

  function drawCurves(c) {
    const ref = p.reference.curves;
    const pct = (values) => values.map((v) => v * 100);
    const traces = [{ x: ref.flexion_deg, y: pct(ref.strain.aACL), name: "intact anteromedial bundle", line: { dash: "dot" } },
      { x: c.curves.flexion_deg, y: pct(c.curves.strain.graft_AM), name: "graft, anteromedial" }];
    if (c.curves.strain.graft_PL) traces.push({ x: ref.flexion_deg, y: pct(ref.strain.pACL), name: "intact posterolateral bundle", line: { dash: "dot" } },
      { x: c.curves.flexion_deg, y: pct(c.curves.strain.graft_PL), name: "graft, posterolateral" });
    draw(strain, traces, { x: "knee flexion (°)", y: "ligament strain (%)", title: "Strain against flexion", layout: { xaxis: { range: [0, 80] } } });
    const which = c === best ? "recommended" : c.rank ? `rank ${c.rank}` : "what-if";
    const L = (curve, name, dash) => ({ x: curve.lachman.anterior_translation_mm, y: curve.lachman.force_n, name, line: { dash } });
    draw(lachman, [L(ref, "intact", "dot"), L(p.acl_deficient.curves, "ACL-deficient", "dash"), L(c.curves, which, "solid")],
      { x: "anterior tibial translation (mm)", y: "anterior force (N)", title: `Lachman at ${ref.lachman.flexion_deg}° flexion` });
    curvesOf.textContent = c === best ? `Against the intact knee: the recommendation` : `Against the intact knee: ${which}, ${nameOf(c)}`;
    back.hidden = c === best;
    why.textContent = c.why;
  }
  function choose(c) { selected = c; drawTable(); drawHeat(); drawCurves(c); map.follow(c); }
  function rerank() {
    // the plan's order: by ranking error, what-ifs added among the grid's candidates
    [...p.candidates].sort((a, b) => a.ranking_error - b.ranking_error).forEach((c, i) => { c.rank = i + 1; });
  }
  const map = footprintSection(id, jobId, p, {
    start: selected,
    show: (c) => drawCurves({ ...c, rank: 0, why: `What-if: ${nameOf(c)}. ${c.why}` }),
    add: async (c, position) => {
      const answer = await call("POST", `/api/v1/patients/${id}/plans/${jobId}/candidates`, position);
      if (answer.status !== 200 && answer.status !== 201) { why.textContent = `Not added: ${JSON.stringify(answer.data?.detail)}`; return; }
      choose(join(answer.data));
    },
  });
  // a what-if added to the plan (kept by the server) joins the ranking where the plan's criterion puts it
  function join(placed) {
    const c = placed.candidate;
    const added = { ...c, id: `${c.id} (what-if)`, name: `${nameOf(c)} (what-if)`, ranking_error: placed.ranking_error_in_plan, why: `What-if added to the plan's ranking. ${c.why}` };
    const at = p.candidates.findIndex((x) => x.id === added.id);
    if (at >= 0) p.candidates[at] = added; else p.candidates.push(added);
    rerank();
    return added;
  }
  call("GET", `/api/v1/patients/${id}/plans/${jobId}/candidates`).then((answer) => {
    if (answer.status === 200 && answer.data.length) { answer.data.forEach(join); drawTable(); }
  });

  const recommendation = h("div", { id: "recommendation" }, h("h3", {}, "Recommended reconstruction"),
    h("p", { id: "recommendation-sentence", class: "recommendation" }, nameOf(best)), sureness(p),
    curvesOf, back, h("div", { class: "grid-2" }, strain, lachman), why);
  const ranking = h("div", { id: "ranking" }, h("h3", {}, "Ranking"),
    h("p", { class: "help screen-only" }, "By strain error against the intact knee (Table 3.4). Click a row, or press Enter on it, to see its curves; click a heading to sort."),
    table, rest, toggle, heat);
  result.replaceChildren(recommendation, ranking, map.section,
    h("div", { class: "row screen-only" }, h("div", {}, viewerButton(id, jobId, viewerBox))), viewerBox);
  choose(selected);
}

// the chance a candidate is best, as a bar and its per cent
function probabilityBar(p) {
  return h("span", { class: "p-best", title: `ranks first in ${(p * 100).toFixed(0)} % of the sampled knees` },
    h("span", { class: "bar" }, h("span", { style: `width: ${(p * 100).toFixed(1)}%` })), ` ${(p * 100).toFixed(0)} %`);
}

// the 5th-95th percentile of a candidate's rank, as an error bar along 1..n
function rankRange([low, high], n) {
  const at = (r) => ((r - 1) / Math.max(n - 1, 1)) * 100;
  return h("span", { class: "rank-range", title: `rank ${low} to ${high} in 90 % of the sampled knees` },
    h("span", { class: "track" }, h("span", { style: `left: ${at(low).toFixed(1)}%; width: ${Math.max(at(high) - at(low), 1.5).toFixed(1)}%` })),
    ` ${low}–${high}`);
}
