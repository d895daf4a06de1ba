// The report step of the patient page: the PDF report of the latest plan, and this page printed
// (every step expanded, the controls left out: app.css's print rules).

import { token } from "./api.js";
import { h } from "./dom.js";

export function reportSection(id) {
  const download = h("button", { type: "button", id: "download-report" }, "Download the report (PDF)");
  const error = h("p", { class: "error", id: "report-error", role: "alert" });
  download.addEventListener("click", async () => {
    error.textContent = "";
    const response = await fetch(`/api/v1/patients/${id}/report.pdf`, { headers: { Authorization: `Bearer ${token()}` } });
    if (!response.ok) {
      const detail = (await response.json().catch(() => ({}))).detail;
      error.textContent = `No report: ${typeof detail === "string" ? detail : response.statusText}`;
      return;
    }
    const link = h("a", { href: URL.createObjectURL(await response.blob()), download: `acldss-report-${id}.pdf` });
    document.body.append(link); link.click(); link.remove();
  });
  const print = h("button", { type: "button", class: "secondary", id: "print-page", onclick: () => window.print() }, "Print this page");
  return h("section", { id: "report" }, h("h2", {}, "Report"),
    h("p", { class: "help" }, "The PDF states the examination, the calibration, the recommended reconstruction with its curves, the top candidates and the model's limits. Printing this page prints every step, the controls left out."),
    h("div", { class: "row screen-only" }, h("div", {}, download), h("div", {}, print)), error);
}
