// DOM building blocks every view uses: elements from a tag, attributes and children,
// labelled form fields with an error line, and the API's 422 messages under their fields.

export function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k.startsWith("on")) el.addEventListener(k.slice(2), v);
    else if (v === true) el.setAttribute(k, "");
    else if (v !== false && v !== null && v !== undefined) el.setAttribute(k, v);
  }
  for (const c of children.flat()) el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  return el;
}

export function field(id, label, input, { unit = "", help = "" } = {}) {
  input.id = id;
  input.setAttribute("aria-describedby", `${id}-error`);
  return h("div", { class: "field" }, h("label", { for: id }, label),
    input, unit ? h("span", { class: "unit" }, unit) : "",
    help ? h("div", { class: "help" }, help) : "", h("div", { class: "error", id: `${id}-error`, role: "alert" }));
}

export const num = (attrs = {}) => h("input", { type: "number", step: "any", ...attrs });
export const select = (options, value) => h("select", {}, options.map(([v, t]) => h("option", { value: v, selected: v === value }, t)));

export function showErrors(container, detail, prefix) {
  // 422 details: [{loc: ["body" or "query", "field", ...], msg}] -> the message under the field's input
  container.querySelectorAll(".error").forEach((e) => { e.textContent = ""; });
  const general = [];
  for (const d of Array.isArray(detail) ? detail : [{ loc: [], msg: String(detail) }]) {
    const loc = (d.loc || []).filter((p) => p !== "body" && p !== "query");
    const target = loc.length ? container.querySelector(`#${prefix}-${loc[0]}-error`) : null;
    const text = `${loc.slice(1).join(" ")} ${d.msg}`.trim();
    if (target) target.textContent = text; else general.push(`${loc.join(".")}: ${d.msg}`);
  }
  const box = container.querySelector(`#${prefix}-form-error`);
  if (box) box.textContent = general.join("; ");
}
