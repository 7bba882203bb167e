"""The validation report: REPORT/index.html with its PNG figures (matplotlib, Agg)."""

from __future__ import annotations

import html
import io
from pathlib import Path

import cv2
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import rust_core
from binsight.cad.rest import RESTS
from binsight.evaluate.scoring import Tally
from binsight.io import atomic
from binsight.io.bop_scene import load_scene

COLOURS = {"green": (0, 200, 0), "yellow": (255, 200, 0), "red": (230, 0, 0), "ignored": (150, 150, 150)}
ERROR_LABELS = {"add": "ADD", "add_sym": "ADD over the symmetries", "adi": "ADD-S"}
LABELS = {"single_view": "single-view", "pose_fusion": "pose fusion", "ppf": "PPF", "ours": "ours (multi-view)",
          "oracle": "oracle"}


def _save(fig, path: Path) -> str:
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    atomic.write_bytes(path, buf.getvalue())
    return path.name


def pr_figure(summary: dict, out: Path) -> str:
    fig, ax = plt.subplots(figsize=(5, 4))
    for m, s in summary["methods"].items():
        if "pr" in s:
            ax.plot(s["pr"]["recall"], s["pr"]["precision"], label=f"{LABELS[m]} (AP {s['average_precision']:.2f})")
    ax.set_xlabel("recall")
    ax.set_ylabel("precision")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.05)
    ax.legend(fontsize=8)
    ax.set_title("precision-recall (confidence threshold)")
    return _save(fig, out / "precision_recall.png")


def uncertainty_figure(tallies: dict[str, Tally], out: Path) -> str:
    methods = [m for m in ("ours", "oracle", "single_view") if m in tallies][:2]
    fig, axes = plt.subplots(1, len(methods), figsize=(5 * len(methods), 3.5), squeeze=False)
    for ax, m in zip(axes[0], methods, strict=True):
        u = tallies[m].uncertainty
        allu = [x for v in u.values() for x in v]
        bins = np.linspace(min(allu, default=0), max(allu, default=1) + 1e-9, 25)
        for kind in ("green", "yellow", "red"):
            if u[kind]:
                ax.hist(u[kind], bins=bins, alpha=0.6, color=np.array(COLOURS[kind]) / 255, label=kind)
        ax.set_xlabel("keypoint uncertainty (mean -log p per keypoint and view)")
        ax.set_ylabel("objects")
        ax.set_title(f"{LABELS[m]}: uncertainty by outcome")
        ax.legend(fontsize=8)
    return _save(fig, out / "uncertainty_histogram.png")


def views_figure(summary: dict, out: Path) -> str | None:
    curve = summary["views_curve"]
    if not curve:
        return None
    fig, ax = plt.subplots(figsize=(5, 3.5))
    xs = [int(k) for k in curve]
    ax.plot(xs, [100 * curve[k] for k in curve], "o-")
    ax.set_xscale("log", base=2)
    ax.set_xticks(xs, [str(x) for x in xs])
    ax.set_xlabel("views")
    ax.set_ylabel("correct-detection rate (%)")
    ax.set_ylim(0, 100)
    ax.set_title("ours: accuracy against the number of views")
    return _save(fig, out / "views_curve.png")


def time_figure(summary: dict, out: Path) -> str:
    secs = {k: v for k, v in summary["seconds"].items() if v > 0}
    fig, ax = plt.subplots(figsize=(5, 3))
    ax.barh(list(secs), list(secs.values()))
    ax.set_xlabel(f"seconds over {summary['scenes']} scenes")
    ax.set_title("time per stage")
    return _save(fig, out / "time_per_stage.png")


def contact_sheet(scene_dir: Path, n_views: int, estimates, outcomes, obj, path: Path,
                  threshold: float | None = None) -> tuple[str, list[str], dict[str, int]]:
    """A scene's views with every estimate's outline: coloured by outcome at or above `threshold`
    (the run's accept confidence), faint below it, grey for parts outside the evaluated set. Writes the
    sheet and each view at full size beside it; returns their names and the count of each kind."""
    scene = load_scene(scene_dir, n_views)
    verts, faces = np.asarray(obj.mesh.vertices), np.asarray(obj.mesh.faces)
    kinds = [k if k == "ignored" or threshold is None or e.confidence >= threshold else "below"
             for e, k in zip(estimates, outcomes, strict=True)]
    tiles, views = [], []
    for v, view in enumerate(scene.views):
        img = cv2.cvtColor(scene.rgb(v), cv2.COLOR_RGB2BGR)
        faint = img.copy()
        # The faint ones first and blended, so the decided ones read on top.
        for pass_faint in (True, False):
            for e, kind in zip(estimates, kinds, strict=True):
                if (kind == "below") != pass_faint:
                    continue
                R, t = view.R_w2c @ e.R, view.R_w2c @ e.t + view.t_w2c
                ras = rust_core.rasterize([(verts @ R.T + t, faces)], view.K, scene.width, scene.height)
                m = (ras["index"] >= 0).astype(np.uint8)
                contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
                r, g, b = COLOURS["red" if kind == "below" else kind]
                cv2.drawContours(faint if pass_faint else img, contours, -1, (b, g, r), 1 if pass_faint else 2)
            if pass_faint:
                img = cv2.addWeighted(faint, 0.35, img, 0.65, 0)
        full = path.with_name(f"{path.stem}_view{view.im_id:02d}.png")
        _write_png(full, img)
        views.append(full.name)
        scale = 320 / img.shape[1]
        tiles.append(cv2.resize(img, (320, round(img.shape[0] * scale)), interpolation=cv2.INTER_AREA))
    cols = 4
    rows = [np.hstack(tiles[i : i + cols] + [np.zeros_like(tiles[0])] * (cols - len(tiles[i : i + cols])))
            for i in range(0, len(tiles), cols)]
    _write_png(path, np.vstack(rows))
    return path.name, views, {k: kinds.count(k) for k in ("green", "yellow", "red", "below", "ignored")}


def _write_png(path: Path, img: np.ndarray) -> None:
    ok, buf = cv2.imencode(".png", img)
    if ok:
        atomic.write_bytes(path, buf.tobytes())


def sheet_legend(threshold: float | None) -> str:
    below = ("" if threshold is None else f"; faint: below the accept confidence {threshold:.3g} (what a cell would "
             "reject)")
    return ("green: correct; yellow: within the coarse threshold; red: wrong; grey: a part outside the evaluated "
            f"set (hidden under others in most views){below}. Click a view for it at full size.")


def sheet_html(sheet: str, views: list[str], counts: dict[str, int]) -> str:
    legend = ", ".join(f"{n} {k}" for k, n in counts.items() if n)
    links = " ".join(f'<a href="{v}">view {i}</a>' for i, v in enumerate(views))
    return f'<p>{sheet}: {legend or "no estimates"}<br><a href="{views[0]}"><img src="{sheet}"></a><br>{links}</p>'


def bop_html(summary: dict, ms: list[str]) -> str:
    """BOP's per-image protocol (binsight/evaluate/bop_protocol.py) beside the table above."""
    bop = summary.get("bop") or {}
    ms = [m for m in ms if m in bop]
    if not ms:
        return ""
    n = bop[ms[0]]
    rows = "".join(f"<tr><th>{label}</th>" + "".join(f"<td>{fmt(bop[m][key])}</td>" for m in ms) + "</tr>"
                   for label, key, fmt in (("AR<sub>MSSD</sub>", "ar_mssd", lambda v: f"{v:.3f}"),
                                           ("AR<sub>MSPD</sub>", "ar_mspd", lambda v: f"{v:.3f}"),
                                           ("recall at 0.1 d", "recall_add", lambda v: f"{100 * v:.1f}%")))
    return (f"<h2>BOP protocol</h2><p>As bop_toolkit's eval_bop19_pose.py scores the results CSV: per image, every "
            f"instance at least 10% visible in that image is a target ({n['targets']} in {n['images']} images), "
            "the image's top estimates by score (as many as it has targets) are matched, and recall is averaged over "
            "MSSD 0.05-0.5 d and MSPD 5-50 px (at 640 px width). The table above counts each object once per scene, "
            "and only those visible in most views; here a part counts once per image that sees 10% of it, so parts "
            "deep in the pile and at the image border weigh in. Recall at 0.1 d uses the table's error. VSD, which "
            "needs a renderer, is left out.</p>"
            f"<table><tr><th></th>{''.join(f'<th>{LABELS[m]}</th>' for m in ms)}</tr>{rows}</table>")


def write_report(out: Path, summary: dict, tallies, scenes, data: Path, split: str, n_views: int, obj,
                 n_sheets: int) -> Path:
    figs = [pr_figure(summary, out), uncertainty_figure(tallies, out), time_figure(summary, out)]
    vf = views_figure(summary, out)
    if vf:
        figs.insert(2, vf)
    sheets = []
    method = next((m for m in ("ours", "oracle") if scenes and m in scenes[0].estimates), None)
    if method is None:  # single-view alone (views without camera poses): no fused estimates to draw
        n_sheets = 0
    th = summary.get("thresholds") or {}
    threshold = th.get("accept") if th.get("accept") is not None else th.get("review")
    for sc in scenes[:n_sheets]:
        name = f"scene_{sc.scene_id:06d}_{method}.png"
        sheets.append(contact_sheet(data / split / f"{sc.scene_id:06d}", n_views, sc.estimates.get(method, []),
                                    sc.outcomes.get(method, []), obj, out / name,
                                    threshold if method == "ours" else None))
    ms = list(summary["methods"])

    def cell(m, f):
        return f"<td>{f(summary['methods'][m])}</td>"

    def err(e):
        return "-" if e is None else f"({e[0]:.2f} mm, {e[1]:.2f}&deg;)"

    rows = [
        "<tr><th>correct-detection rate</th>" + "".join(
            cell(m, lambda s: f"<b>{100 * s['correct_detection_rate']:.1f}%</b>") for m in ms) + "</tr>",
        *("<tr><th>" + k + "</th>" + "".join(
            cell(m, lambda s, k=k: f"{100 * s['share'][k]:.1f}% {err(s['mean_error'][k])}") for m in ms) + "</tr>"
          for k in ("green", "yellow", "red")),
        "<tr><th>median error, green</th>" + "".join(
            cell(m, lambda s: err(s["median_error"]["green"])) for m in ms) + "</tr>",
        "<tr><th>average precision</th>" + "".join(cell(m, lambda s: f"{s['average_precision']:.3f}") for m in ms)
        + "</tr>",
        "<tr><th>precision at recall</th>" + "".join(cell(m, lambda s: ", ".join(
            f"{r}: {'-' if p is None else f'{p:.2f}'}" for r, p in s.get("precision_at_recall", {}).items()))
            for m in ms) + "</tr>",
        "<tr><th>ground truths</th>" + "".join(cell(m, lambda s: str(s["n_gt"])) for m in ms) + "</tr>",
    ]
    rest_rows = [
        f"<tr><th>{r}</th>" + "".join(
            "<td>-</td>" if (c := summary["methods"][m].get("by_rest", {}).get(r)) is None else
            f"<td>{100 * c['correct_detection_rate']:.1f}% of {c['n_gt']} {err(c['mean_error'])}</td>" for m in ms)
        + "</tr>"
        for r in RESTS if any(r in summary["methods"][m].get("by_rest", {}) for m in ms)]
    rest_html = "" if not rest_rows else (
        "<h2>By how the part lies</h2><p>Which principal axis points most nearly up: the thickness (flat), the "
        "middle axis (on edge) or the longest (on end). A part on edge shows the stereo sensor steep faces "
        "whose depth is mostly the projector's pattern mirrored. Correct-detection rate of the evaluated "
        "objects (single-view: of the views that see them), and the mean error of the correct ones.</p>"
        f"<table><tr><th></th>{''.join(f'<th>{LABELS[m]}</th>' for m in ms)}</tr>{''.join(rest_rows)}</table>")
    body = f"""<!doctype html><html><head><meta charset="utf-8"><title>binsight validation</title>
<style>body{{font-family:sans-serif;margin:2em}}table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;
padding:4px 8px;text-align:left}}img{{max-width:100%}}</style></head><body>
<h1>binsight validation: object {summary['obj_id']}</h1>
<p>{summary['scenes']} {html.escape(split)} scenes, views per scene: {summary['views']}, {summary['evaluated_objects']}
evaluated objects (visible &ge; the threshold in most views).
Error: {ERROR_LABELS.get(summary['error'], summary['error'])}; correct below 0.1 x
diameter ({summary['diameter_mm']:.1f} mm). Single-view is scored per view on the objects that view sees.
Depth: {"the renderer's exact depth (validate.depth: ideal)" if summary['depth'] == 'ideal' else 'the sensor'}; every
method {'ends with' if summary['depth_refine'] else 'without'} the depth refinement.</p>
<table><tr><th></th>{''.join(f'<th>{LABELS[m]}</th>' for m in ms)}</tr>{''.join(rows)}</table>
<p>green: correct; yellow: closest estimate within the coarse threshold; red: wrong or missed. Errors are the mean
translation and rotation errors (symmetry-aware) of each class; each evaluated object's outcome and errors, per
method: <a href="objects.csv">objects.csv</a>.</p>
{bop_html(summary, ms)}
{rest_html}
{''.join(f'<p><img src="{f}"></p>' for f in figs)}
<h2>Scenes ({method}; outline colour = outcome)</h2>
<p>{sheet_legend(threshold if method == "ours" else None)}</p>
{''.join(sheet_html(*s) for s in sheets)}
</body></html>"""
    path = out / "index.html"
    atomic.write_text(path, body)
    return path
