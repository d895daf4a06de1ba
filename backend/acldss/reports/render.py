"""The report as PDF pages (matplotlib) and as one HTML page, from ``report_content``."""

from __future__ import annotations

import base64
import html
import io
import tempfile
import threading
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
matplotlib.rcParams["svg.hashsalt"] = "acldss"  # fixed SVG ids: the same content gives the same HTML
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.backends.backend_pdf import PdfPages  # noqa: E402

from ..knee.model import compile_model  # noqa: E402
from ..knee.names import ACL, LIGAMENTS  # noqa: E402
from ..knee.schema import loads_spec  # noqa: E402
from ..planning.graft import graft_bundles  # noqa: E402
from ..protocols.stress import TESTS  # noqa: E402
from .content import ReportContent  # noqa: E402

A4 = (8.27, 11.69)
MEDIA_TYPES = {"pdf": "application/pdf", "html": "text/html; charset=utf-8"}
COLUMNS = [*LIGAMENTS, "total"]


def _text_page(pdf, title, lines):
    fig = plt.figure(figsize=A4)
    fig.text(0.08, 0.95, title, fontsize=15, weight="bold", va="top")
    y = 0.91
    for line in lines:
        for chunk in _wrap(line, 105):
            fig.text(0.08, y, chunk, fontsize=9, va="top", family="DejaVu Sans")
            y -= 0.017
        y -= 0.006
    pdf.savefig(fig)
    plt.close(fig)


def _wrap(text, width):
    words, line, out = text.split(), "", []
    for w in words:
        if len(line) + len(w) + 1 > width:
            out.append(line)
            line = w
        else:
            line = f"{line} {w}".strip()
    return out + [line] if line or not out else out


def _table(ax, table):
    """A table as one block of monospaced text, its columns padded to their widest entry:
    a matplotlib Table lays out every cell on its own and cost half the PDF's time."""
    title, header, rows = table
    ax.axis("off")
    ax.set_title(title, fontsize=10, loc="left")
    cells = [[str(v) for v in row] for row in [header, *rows]]
    widths = [max(len(row[i]) for row in cells) for i in range(len(header))]
    lines = ["  ".join(v.ljust(w) for v, w in zip(row, widths, strict=True)) for row in cells]
    lines.insert(1, "-" * len(lines[0]))
    ax.text(0.0, 1.0, "\n".join(lines), family="DejaVu Sans Mono", fontsize=7, va="top", transform=ax.transAxes)


def _tables(c: ReportContent) -> dict[str, tuple[str, list[str], list[list]]]:
    """(title, header, rows) of the report's three tables: the PDF draws them on its pages,
    the HTML page writes them as tables (text a reader can select, and far cheaper than
    an image of a table)."""
    flagged = set(c.calibration.unidentifiable)
    parameters = [[b, f"{p.stiffness_n:.0f}{' *' if f'{b}.stiffness_n' in flagged else ''}",
                   f"{p.reference_strain:.3f}{' *' if f'{b}.reference_strain' in flagged else ''}"]
                  for b, p in c.calibration.parameters.items()]
    top = [[t.rank, t.id, _tunnel(t), f"{t.strain_error:.2f}", f"{t.difference_from_intact_mm:+.1f}", t.ikdc_grade,
            _gait_cell(t)] + (_sureness(t) if c.uncertainty else []) for t in c.top]
    grid = [[f"[{r.tibial_offset_mm[0]:+.1f}, {r.tibial_offset_mm[1]:+.1f}]"] +
            ["—" if r.errors[k] is None else f"{r.errors[k]:.2f}" for k in COLUMNS] for r in c.table_3_4.rows]
    return {
        "parameters": ("Fitted parameters (* not identifiable from the test: read nothing into it)",
                       ["bundle", "stiffness (N/strain)", "reference strain"], parameters),
        "top": (f"Top candidates; recommended: {c.recommended}",
                ["rank", "candidate", "tibial tunnel (% AP, % ML)", "strain error", "134 N vs intact (mm)", "IKDC",
                 "gait peak graft strain"]
                + (["P(best)", "rank, 90 % of knees"] if c.uncertainty else []), top),
        "grid": (f"Table 3.4 grid ({c.table_3_4.setting})", ["offset mm"] + COLUMNS, grid),
    }


BAR_CELLS = 10


def _tunnel(t) -> str:
    """The tibial tunnel in surgeons' percentages of the plateau (planning.conventions)."""
    p = t.tibial_position_pct
    return "—" if p is None else f"{p['anterior_posterior']:.0f} %, {p['medial_lateral']:.0f} %"


def _sureness(t) -> list[str]:
    """A candidate's chance of being best as a bar of block characters and its per cent,
    and its rank's 5th-95th percentile."""
    filled = round(t.p_best * BAR_CELLS)
    return [f"{'█' * filled}{'░' * (BAR_CELLS - filled)} {t.p_best * 100:3.0f} %",
            f"{t.rank_interval[0]}–{t.rank_interval[1]}"]


def _calibration_plot(ax, c: ReportContent):
    cal = c.calibration
    forces = [p.force_n for p in cal.points]
    ax.plot([p.measured_mm for p in cal.points], forces, "o", label="measured")
    ax.plot([p.fitted_mm for p in cal.points], forces, "-", label="fitted")
    ax.set(xlabel="anterior translation (mm)", ylabel="force (N)", title=f"Calibration fit: RMS {cal.rms_mm:.2f} mm")
    ax.legend()


def _curves_figure(c: ReportContent, size):
    # fixed spacing, not tight_layout: measuring every label to place the axes cost a sixth of the PDF
    fig, (ax1, ax2, ax3) = plt.subplots(3, 1, figsize=size, gridspec_kw={"hspace": 0.5})
    cv = c.curves
    ax1.plot(cv.flexion_deg, cv.graft_AM, label=f"graft AM ({c.recommended})")
    ax1.plot(cv.flexion_deg, cv.intact_aACL, "--", label="intact aACL")
    ax1.set(xlabel="flexion (deg)", ylabel="strain", xlim=(0, 80), title="Strain against flexion")
    ax1.legend()
    for key, style in (("intact", "--"), ("acl_deficient", ":"), ("candidate", "-")):
        curve = cv.lachman[key]
        ax2.plot(curve.anterior_translation_mm, curve.force_n, style, label=key.replace("_", "-"))
    ax2.set(xlabel="anterior translation (mm)", ylabel="force (N)",
            title=f"Predicted Lachman: IKDC {c.lachman.ikdc_grade} "
                  f"({c.lachman.difference_from_intact_mm:+.1f} mm vs intact at 134 N)")
    ax2.legend()
    names = sorted(c.activities["gait"].peak_strain)
    x = np.arange(len(names))
    for k, (activity, entry) in enumerate(c.activities.items()):
        if entry.measured:  # an interval over every muscle coordination of the measured walk
            low = [entry.peak_strain_interval[n][0] for n in names if n in entry.peak_strain_interval]
            high = [entry.peak_strain_interval[n][1] for n in names if n in entry.peak_strain_interval]
            graft_low, graft_high = entry.peak_graft_strain_interval
            ax3.bar(x + 0.4 * k, np.subtract(high, low), 0.4, bottom=low,
                    label=f"{activity}, measured walk: every muscle coordination (graft peak "
                          f"{graft_low * 100:.1f}-{graft_high * 100:.1f} %)")
        else:
            ax3.bar(x + 0.4 * k, [entry.peak_strain[n] for n in names], 0.4, label=f"{activity}, schematic "
                    f"(graft peak {entry.peak_graft_strain * 100:.1f} %, slack {entry.slack_fraction * 100:.0f} %)")
    ax3.set_xticks(x + 0.2, names)
    ax3.set(ylabel="peak strain", title="Activity strains of the other ligaments (measured: least to greatest)")
    ax3.legend(fontsize=7)
    return fig


def _gait_cell(t) -> str:
    """The graft's gait peak: the measured walk's interval over every coordination, else one value."""
    if t.gait_peak_graft_strain_interval:
        low, high = t.gait_peak_graft_strain_interval
        return f"{low * 100:.1f}-{high * 100:.1f} %"
    return f"{t.gait_peak_graft_strain * 100:.1f} %"


def _pdf_pages(c: ReportContent):
    """The PDF's figure pages after the summary: plots and tables together."""
    tables = _tables(c)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=A4, gridspec_kw={"height_ratios": [1, 1.3]})
    _calibration_plot(ax1, c)
    _table(ax2, tables["parameters"])
    yield fig
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=A4)
    _table(ax1, tables["top"])
    _table(ax2, tables["grid"])
    yield fig
    yield _curves_figure(c, A4)
    yield _graft_3d(c, A4)


def _graft_3d(c: ReportContent, size):
    intact = compile_model(loads_spec(c.knees["intact"]))
    fig = plt.figure(figsize=size)
    ax = fig.add_subplot(projection="3d")
    kept = set(c.kept_native)
    for b in intact.spec.ligaments:
        if b.name not in ACL or b.name in kept:
            ax.plot(*np.array([b.femur_mm, b.tibia_mm]).T[[0, 2, 1]], color="0.6",
                    **({"label": f"{b.name} (native, kept)"} if b.name in kept else {}))
    for b in graft_bundles(intact, c.recommended_candidate):
        ax.plot(*np.array([b.femur_mm, b.tibia_mm]).T[[0, 2, 1]], color="red", linewidth=3, label=b.name)
    for comp in intact.spec.contact.compartments:
        u = np.linspace(0, 2 * np.pi, 30)
        cx, cy, cz = comp.condyle_center_mm
        ax.plot(cx + comp.condyle_radius_mm * np.cos(u), cz + 0 * u, cy + comp.condyle_radius_mm * np.sin(u), color="0.8")
    ax.set(xlabel="anterior (mm)", ylabel="lateral (mm)", zlabel="superior (mm)",
           title=f"Recommended graft {c.recommended} at full extension")
    ax.view_init(elev=10, azim=-60)
    ax.legend()
    return fig


def _test_line(t: dict) -> str:
    """One entered test: its kind, knee, device and flexion, then load → reading per point."""
    test = TESTS[t["kind"]]
    load_unit = "N" if test.load == "force" else "N m"
    return (f"{test.kind.replace('_', ' ').capitalize()} ({t['knee']} knee, {t['device']}, {t['flexion_deg']}°): " +
            ", ".join(f"{q[test.magnitude_field]:g} {load_unit} → {q[test.reading]:g} {test.unit}" for q in t["points"]))


def _summary_lines(c: ReportContent) -> list[str]:
    p = c.inputs["patient"]
    lines = [f"Patient {c.code} · report date {c.date}",
             f"Height {p['height_m']} m, mass {p['mass_kg']} kg, injured side {p['injured_side']}"
             + (f", {p['sex']}, born {p['birth_year']}" if p.get("sex") else ""),
             "MRI lengths: " + (", ".join(f"{k} {v} mm" for k, v in (c.inputs["mri"] or {}).items() if v) or "none")]
    lines += [_test_line(t) for t in c.inputs["tests"]]
    rotation = f", {c.calibration.rms_deg:.2f}° over the rotation tests" if c.calibration.rms_deg is not None else ""
    lines.append(f"Calibration: fit RMS {c.calibration.rms_mm:.2f} mm{rotation}; {c.calibration.starts} starts; "
                 f"{len(c.calibration.identifiable)} of {len(c.calibration.identifiable) + len(c.calibration.unidentifiable)}"
                 " parameters identifiable.")
    lines.append(f"Recommended: {c.recommended_name or c.recommended} ({c.recommended}). "
                 f"Intact knee: {c.reference.att_134_mm:.1f} mm at 134 N.")
    if c.uncertainty:
        lines.append("Uncertainty: " + c.uncertainty.summary)
    lines += [f"#{t.rank} {t.name or t.id} ({t.id}): {t.why}" for t in c.top]
    pv = c.provenance
    lines.append(f"Provenance: acldss {pv.acldss_version}, inputs {pv.inputs_hash}, calibrated model "
                 f"{pv.calibrated_model_hash}, plan {pv.plan_hash}, {pv.date}.")
    lines.append("Limits: " + c.limits)
    return lines


WEB = (8.0, 5.0)  # a figure's size on the HTML page (in)


def write_pdf(content: ReportContent, path: str | Path) -> Path:
    """The PDF, written beside ``path`` and moved into place: a reader never sees half a file."""
    path = Path(path)
    temporary = path.with_suffix(".pdf.tmp")
    with PdfPages(temporary, metadata={"Title": f"acldss report {content.code}", "CreationDate": None}) as pdf:
        _text_page(pdf, f"ACL reconstruction plan — patient {content.code}", _summary_lines(content))
        for fig in _pdf_pages(content):
            pdf.savefig(fig)
            plt.close(fig)
    temporary.replace(path)
    return path


def _svg(fig) -> str:
    buffer = io.StringIO()
    fig.savefig(buffer, format="svg", metadata={"Date": None})
    plt.close(fig)
    return base64.b64encode(buffer.getvalue().encode()).decode()


def _html_table(table) -> str:
    title, header, rows = table
    head = "".join(f"<th>{html.escape(str(h))}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(v))}</td>" for v in row) + "</tr>" for row in rows)
    return f"<table><caption>{html.escape(title)}</caption><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _html_parts(content: ReportContent) -> list[str]:
    tables = _tables(content)
    fig, ax = plt.subplots(figsize=WEB)
    _calibration_plot(ax, content)
    figures = {"calibration": fig, "curves": _curves_figure(content, (8.0, 10.0)),
               "graft in 3D": _graft_3d(content, (8.0, 8.0))}
    images = {title: f"<h2>{html.escape(title)}</h2><img alt='{html.escape(title)}' "
                     f"src='data:image/svg+xml;base64,{_svg(fig)}'>" for title, fig in figures.items()}
    return [images["calibration"], _html_table(tables["parameters"]), "<h2>candidates</h2>",
            _html_table(tables["top"]), _html_table(tables["grid"]), images["curves"], images["graft in 3D"]]


def write_html(content: ReportContent, path: str | Path) -> Path:
    parts = [f"<!doctype html><meta charset='utf-8'><title>acldss report {html.escape(content.code)}</title>",
             "<style>table{border-collapse:collapse;font:13px sans-serif;margin:1em 0}"
             "td,th{border:1px solid #ccc;padding:2px 6px;text-align:left}caption{text-align:left;font-weight:bold}"
             "</style>",
             f"<h1>ACL reconstruction plan — patient {html.escape(content.code)}</h1>"]
    parts += [f"<p>{html.escape(line)}</p>" for line in _summary_lines(content)]
    path = Path(path)
    path.write_text("\n".join(parts + _html_parts(content)))
    return path


RENDERING = threading.Lock()  # pyplot's figures are process-wide state: one report at a time


def render(content: ReportContent, fmt: str) -> bytes:
    """The report as the bytes of a file of ``fmt`` (a key of MEDIA_TYPES); safe to call
    from several threads."""
    writer = {"pdf": write_pdf, "html": write_html}[fmt]
    with RENDERING, tempfile.TemporaryDirectory() as folder:
        return writer(content, Path(folder) / f"report.{fmt}").read_bytes()
