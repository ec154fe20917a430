"""The pages of a certificate: its figures and ``report.md``."""

from __future__ import annotations

import math
import os

import numpy as np

from jvs import outcomes
from jvs.app import report
from jvs.app.studies.certify.draws import START_CANDIDATES
from jvs.app.studies.certify.schema import TARGET_SHARE, Study

# --------------------------------------------------------------------------- the report


def figure_file(fig, name: str) -> report.Figure:
    """A matplotlib figure of the report, saved as ``NAME.png`` when the report is written."""
    return report.Figure(
        (f"{name}.png",), lambda d: fig.savefig(os.path.join(d, f"{name}.png"), dpi=120, bbox_inches="tight")
    )


# --------------------------------------------------------------------------- figures and markdown


def draw_figures(summary: dict, arrays: dict, study: Study) -> dict:
    from matplotlib import ticker
    from matplotlib.figure import Figure

    laws = [k for k, v in summary["laws"].items() if v.get("status") == "ran"]
    figs = {}
    fig = Figure(figsize=(6.4, 4.2))
    ax = fig.subplots()
    for name in laws:
        rows = summary["laws"][name]["scales"]
        x = [r["scale"] for r in rows]
        y = [r["share"] for r in rows]
        # a Wilson bound rounds a hair past a share of 0 or 1: clipped, never a negative bar
        lo = [max(r["share"] - r["wilson_low"], 0.0) for r in rows]
        hi = [max(r["wilson_high"] - r["share"], 0.0) for r in rows]
        ax.errorbar(x, y, yerr=[lo, hi], marker="o", capsize=3, label=name)
    ax.axhline(TARGET_SHARE, color="k", lw=0.8, ls="--", label=f"{100 * TARGET_SHARE:.0f} %")
    ax.set_xscale("log", base=2)
    ax.xaxis.set_major_formatter(ticker.FormatStrFormatter("%g"))
    ax.set_xlabel("uncertainty scale s (every σ × s)")
    ax.set_ylabel(f"share within {study.study.tolerance_deg:g}° / {study.study.tolerance_mm:g} mm")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("share against the uncertainty scale (95 % Wilson intervals)", fontsize=9)
    figs["share_vs_scale"] = fig

    fig = Figure(figsize=(9.0, 3.8))
    axes = fig.subplots(1, 2)
    for name in laws:
        conv = arrays[f"{name}.outcome"] == outcomes.CONVERGED
        for ax, k in zip(axes, ("rot_err_deg", "trans_err_mm")):
            x = np.sort(arrays[f"{name}.{k}"][conv])
            if x.size:
                ax.step(x, np.arange(1, x.size + 1) / conv.size, where="post", label=name)
    for ax, tol, unit in zip(axes, (study.study.tolerance_deg, study.study.tolerance_mm), ("°", "mm")):
        ax.axvline(tol, color="k", lw=0.8, ls="--")
        ax.set_xscale("log")
        ax.set_xlabel(f"final error at the tool ({unit})")
        ax.set_ylabel("share of draws converged with at most this error")
        ax.grid(alpha=0.3)
    if axes[0].get_legend_handles_labels()[0]:
        axes[0].legend(fontsize=8)
    fig.suptitle("final error distribution at the stated uncertainty (dashed: the tolerance)", fontsize=9)
    figs["errors"] = fig
    req = summary.get("required")
    if req:
        from jvs.app.studies.certify.schema import GROUPS

        fig = Figure(figsize=(6.4, 4.2))
        ax = fig.subplots()
        for label, f in [("every σ", req["overall"]), *((GROUPS[g], req["groups"][g]) for g in req["groups"])]:
            pts = f["points"]
            ax.plot([p["scale"] for p in pts], [p["wilson_low"] for p in pts], marker="o", label=label)
        ax.axhline(req["target"], color="k", lw=0.8, ls="--", label=f"{100 * req['target']:.0f} %")
        ax.set_xscale("log", base=2)
        ax.xaxis.set_major_formatter(ticker.FormatStrFormatter("%g"))
        ax.set_xlabel("uncertainty scale s of the group (its σ × s, the others as stated)")
        ax.set_ylabel("95 % Wilson lower bound of the share within tolerance")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title(
            f"required calibration for {req['law']} (the certified share against each group's scale)", fontsize=9
        )
        figs["required_calibration"] = fig
    return figs


#: what the simulation leaves out (the report's "Limits" list)
LIMITS = (
    "latency: each image is measured and its command applied within the same control period (no camera, "
    "processing or communication delay);",
    "outliers: every target corner and edge is found and matched, only with Gaussian pixel noise (no "
    "mismatches, occlusions, spurious edges or lost tracks beyond the target leaving the view);",
    "motion blur, rolling shutter, exposure and lighting changes are not simulated;",
    "the target is rigid, its geometry as stated; the arm's goal is reached at its nominal configuration;",
    "skew is not uncertain, and the worst-case box is a cube (one half-width per group of parameters); the "
    "mount translation along the optical axis is not searched;",
    "the classic laws run with their default gains.",
)


def _pct(x: float, f: str = ".1f") -> str:
    return f"{100 * x:{f}} %"


def pct_bound(x: float, digits: int = 1, up: bool = False) -> str:
    """A bound of a share as a percentage rounded outwards to ``digits`` decimals: a lower bound
    down, an upper bound (``up``) up, so that a bound of 0.9996 never reads "at least 100.0 %"."""
    scale = 10**digits
    v = 100 * x * scale
    v = math.ceil(v - 1e-9) if up else math.floor(v + 1e-9)
    return f"{v / scale:.{digits}f} %"


def _ci(w: dict) -> str:
    """A share with its 95 % Wilson interval, every number with its unit."""
    return (
        f"{_pct(w['share'], '.2f')} (95 % CI {pct_bound(w['wilson_low'], 2)}–{pct_bound(w['wilson_high'], 2, up=True)})"
    )


def _q(d: dict, unit: str) -> str:
    if d["median"] is None:
        return "–"
    return f"{d['median']:.3g} {unit} / {d['q95']:.3g} {unit}".replace(" °", "°")


def _law_table(summary: dict) -> list[str]:
    s = summary["study"]
    tol = f"{s['tolerance_deg']:g}° / {s['tolerance_mm']:g} mm"
    lines = [
        "",
        "## Per law",
        "",
        f"Each law on the same {s['draws']} draws at the stated uncertainty. Final errors and times over the draws "
        "that stopped; *certified up to* is the largest scale of every σ at which the share within tolerance is "
        "certified (the sweep below).",
        "",
        f"| law (what it runs) | within {tol} | stopped (stop rule fired) | final rotation error, median / q95 "
        "| final translation error, median / q95 | time to stop, median / q95 | certified up to | outcomes |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, v in summary["laws"].items():
        if v.get("status") != "ran":
            lines.append(f"| {name} | not applicable: {v['reason']} | | | | | | |")
            continue
        m = v.get("sigma_margin")
        outs = ", ".join(f"{'stopped' if k == 'converged' else k} {_pct(x, '.2f')}" for k, x in v["outcomes"].items())
        lines.append(
            f"| {name} (`{v['jvs_law']}`) | {_ci(v['within_tolerance'])} | {_ci(v['stopped'])} "
            f"| {_q(v['final_rot_deg'], '°')} | {_q(v['final_trans_mm'], 'mm')} | {_q(v['time_s'], 's')} | "
            + (f"not certified at {min(s['scales']):g}σ" if m is None else f"{m:g}σ")
            + f" | {outs} |"
        )
    n_sweep = min(s["scale_draws"], s["draws"])
    if n_sweep / (n_sweep + 1.959963984540054**2) < TARGET_SHARE:  # the Wilson lower bound of n of n
        lines += [
            "",
            f"(The sweep's {n_sweep} draws per scale other than 1 are too few to certify {100 * TARGET_SHARE:.0f} % "
            "whatever their share (at least 381 are needed): *certified up to* rests on the scales with enough draws.)",
        ]
    return lines


def _scale_table(summary: dict) -> list[str]:
    ran = [k for k, v in summary["laws"].items() if v.get("status") == "ran"]
    if not ran:
        return []
    s = summary["study"]
    scales = [r["scale"] for r in summary["laws"][ran[0]]["scales"]]
    lines = [
        "",
        "## Share against the uncertainty scale",
        "",
        f"Every σ × s, on the first {min(s['scale_draws'], s['draws'])} standard-normal draws ({s['draws']} at 1σ); "
        "each cell: the share within tolerance and its 95 % Wilson lower bound.",
        "",
        "| law | " + " | ".join(f"s = {x:g} (every σ × {x:g})" for x in scales) + " |",
        "|---|" + "---|" * len(scales),
    ]
    for name in ran:
        lines.append(
            f"| {name} | "
            + " | ".join(
                f"{_pct(r['share'])} (≥ {pct_bound(r['wilson_low'])})" for r in summary["laws"][name]["scales"]
            )
            + " |"
        )
    return lines


def _scale_text(x: float | None, below: bool) -> str:
    return ("–" if not below else "below the range") if x is None else f"{x:.3g}× σ"


def _required_section(summary: dict) -> list[str]:
    from jvs.app.studies.certify.schema import GROUPS

    req = summary.get("required")
    if not req:
        return []
    rows = [("every σ", req["overall"]), *((GROUPS[g], req["groups"][g]) for g in req["groups"])]
    any_point = next(iter(req["overall"]["points"]))
    lines = [
        "",
        "## Required calibration",
        "",
        f"How far the calibration may be off before {req['law']}'s certificate fails: the uncertainty scale s at "
        f"which the certified share (the 95 % Wilson lower bound of the share within tolerance, {any_point['n']} "
        f"draws per point) crosses {_pct(req['target'], '.0f')}, found by bisection in log s to a bracket of ratio "
        f"{req['overall']['resolution']:g}; every σ × s, then each group's σ × s with the others as stated. The "
        "calibration passes up to *certified up to* and fails from *fails from*; the required σ is the stated "
        "σ × *certified up to*.",
        "",
        "| parameters | certified up to | fails from | share at the bracket's ends (95 % CI) | stated σ | required σ |",
        "|---|---|---|---|---|---|",
    ]
    for label, f in rows:
        by = {p["scale"]: p for p in f["points"]}
        ends = "; ".join(f"{sc:.3g}× σ: {_ci(by[sc])}" for sc in (f["low"], f["high"]) if sc is not None)
        stated = ", ".join(
            f"{k} {v:.3g}{(' ' + u) if u and u != '°' else u}" for k, (v, u) in f["stated_sigma"].items()
        )
        need = (
            ", ".join(
                f"{k} ≤ {v * f['low']:.3g}{(' ' + u) if u and u != '°' else u}"
                for k, (v, u) in f["stated_sigma"].items()
            )
            if f["low"] is not None
            else "not certified at any scale tried"
        )
        if f["low"] is not None and f["high"] is None:
            need = "≥ " + need.replace("≤ ", "") + " (every scale tried passes)"
        lines.append(
            f"| {label} | {_scale_text(f['low'], True)} | {_scale_text(f['high'], False)} | {ends} | {stated} | {need} |"
        )
    order = req["order"]
    if req["overall"]["low"] is None:
        lines += [
            "",
            f"Not certified even with every σ × {min(p['scale'] for p in req['overall']['points']):.3g}: the "
            f"calibration is not what keeps {req['law']} from {_pct(req['target'], '.0f')} (its stop rule, the "
            "pixel noise or too few draws per point is).",
        ]
    elif order:
        first = req["groups"][order[0]]
        lows = {g: req["groups"][g]["low"] for g in order}
        if first["low"] is None or first["low"] < 1:
            lines += [
                "",
                f"Improve first: **{GROUPS[order[0]]}**, the group that tolerates the least scaling "
                f"(certified up to {_scale_text(first['low'], True)})."
                + "".join(
                    f" Then {GROUPS[g]} ({_scale_text(lows[g], True)})." for g in order[1:] if (lows[g] or 0) < 1
                ),
            ]
        elif all(req["groups"][g]["high"] is None for g in order):
            lines += [
                "",
                f"Every group passes scaled alone up to {_scale_text(first['low'], True)}, the largest scale "
                "searched: no part of this calibration needs improving for this law.",
            ]
        else:
            lines += [
                "",
                f"Each group may be off by more than stated before the certificate fails; the first to fail when "
                f"scaled alone is **{GROUPS[order[0]]}** (certified up to {_scale_text(first['low'], True)}).",
            ]
    return lines


def _worst_section(summary: dict) -> list[str]:
    lines = []
    for name, v in summary["laws"].items():
        wst = v.get("worst")
        if not wst:
            continue
        rp, sg = wst["replay"], wst["sigmas"]
        k = wst["k_sigma"]
        lines += [
            "",
            f"## Worst calibration found for {name}",
            "",
            f"The gradient search in the {k:g}σ box ({wst['horizon_steps']} steps, {wst['dtype']}), objective "
            f"{wst['value']:.3g} (final rotation / {summary['study']['tolerance_deg']:g}° + final translation / "
            f"{summary['study']['tolerance_mm']:g} mm):",
            "",
            "| parameter | error (σ units) |",
            "|---|---|",
            *(f"| {p} | {sg[p]:+.2f}σ (σ of {p}) |" for p in ("fx", "fy", "cx", "cy")),
            f"| hand-eye rotation | {sg['rotation']:.2f}σ (norm of the rotation vector / the largest per-axis σ; "
            f"the box is a cube per axis, so up to {k * 3**0.5:.2f}σ) |",
            f"| hand-eye translation | {sg['translation']:.2f}σ (norm across the optical axis / the largest per-axis σ; "
            f"up to {k * 2**0.5:.2f}σ) |",
            "",
            f"Replayed with the law's stop rule: {'stopped' if rp['outcome'] == 'converged' else rp['outcome']} after "
            f"{rp['time_s']:.2f} s, {rp['rot_err_deg']:.3g}° / {rp['trans_err_mm']:.3g} mm from the goal "
            f"({'within' if rp['within_tolerance'] else 'outside'} tolerance). Replay: `jvs run {wst['config']}`.",
        ]
    return lines


def _inputs_section(summary: dict, study: Study) -> list[str]:
    import yaml

    from jvs.app.studies.certify.schema import study_dict

    lines = ["", "## Inputs", "", "| input | file | SHA-256 |", "|---|---|---|"]
    for role, d in summary.get("inputs", {}).items():
        lines.append(f"| {role} | `{os.path.relpath(d['file'])}` | `{d['sha256']}` |")
    text = yaml.safe_dump(report.plain(study_dict(study)), sort_keys=False, allow_unicode=True)
    lines += ["", "The study as it ran (`config.yaml`):", "", "```yaml", text.rstrip("\n"), "```"]
    return lines


def _fmt(v, f=".3g"):
    return "–" if v is None else format(v, f)


def markdown(summary: dict, study: Study, figures: dict, command: str | None) -> str:
    s, cal = summary["study"], summary["calibration"]
    c, h = dict(cal["camera"]), dict(cal["hand_eye"])
    for d in (c, h):  # the files as the command's user wrote them: relative to the working folder
        if d["source"] and os.path.isabs(d["source"]):
            d["source"] = os.path.relpath(d["source"])
    lines = [
        "# jvs certify",
        "",
        f"**{summary['verdict']}**",
        "",
        f"*Certified* means that the 95 % Wilson lower bound of the share of draws within tolerance is at least "
        f"{100 * TARGET_SHARE:.0f} %. A draw has *stopped* when its law's stop rule fired; it is *within tolerance* "
        f"when it stopped with the final tool error at most {s['tolerance_deg']:g}° and {s['tolerance_mm']:g} mm "
        "from the goal: a draw can stop outside the tolerance.",
        "",
        "## Set-up",
        "",
        f"Camera `{c['source']}` ({c['format']}): {c['width']}×{c['height']} px, fx {c['fx']:.2f}, fy {c['fy']:.2f}, "
        f"cx {c['cx']:.2f}, cy {c['cy']:.2f} px; σ (fx, fy, cx, cy) = "
        + ", ".join(f"{v:.3g}" for v in c["std_px"].values())
        + " px"
        + (" (known exactly)" if not any(c["std_px"].values()) else "")
        + (
            f"; its {c['distortion_model']} distortion moves the image corners by up to {c['distortion_shift_px']:.2f} px "
            "(simulated: the true camera distorts with each draw's coefficients, the controller undistorts with the "
            "nominal ones; σ " + ", ".join(f"{k} {v:.3g}" for k, v in c["distortion_std"].items()) + ")"
            if c["distortion_simulated"]
            else ""
        )
        + ". Hand-eye `"
        + (h["source"] or "identity")
        + f"`: camera at {', '.join(f'{1e3 * v:.1f}' for v in h['translation_m'])} mm in the tool frame; σ rotation "
        + ", ".join(f"{v:.3g}" for v in h["rotation_std_deg"])
        + "°, σ translation "
        + ", ".join(f"{v:.3g}" for v in h["translation_std_mm"])
        + " mm"
        + (" (known exactly)" if not any(h["rotation_std_deg"]) and not any(h["translation_std_mm"]) else "")
        + ".",
        "",
        *(
            [
                "Ignored (not read: the formats' own metadata): "
                + "; ".join(
                    f"`{d['source']}`: " + ", ".join(f"`{k}`" for k in d["ignored"]) for d in (c, h) if d.get("ignored")
                )
                + ".",
                "",
            ]
            if c.get("ignored") or h.get("ignored")
            else []
        ),
        f"Plant `{summary['plant']['kind']}`"
        + (f" ({summary['plant']['arm']})" if summary["plant"].get("arm") else "")
        + f"; target `{summary['target']['kind']}` at {summary['target']['distance_m']} m; {s['draws']} draws of the true "
        f"calibration (seed {s['seed']}), the controller believing the nominal one; pixel noise σ = {s['noise_px']} px; "
        f"starts {s['start_rot_deg'][0]:g}–{s['start_rot_deg'][1]:g}° and {s['start_trans_mm'][0]:g}–"
        f"{s['start_trans_mm'][1]:g} mm from the goal, "
        + (
            "each seeing the whole target"
            if summary.get("starts_visible", 1.0) == 1.0
            else f"{100 * summary['starts_visible']:.1f} % of them seeing the whole target (no start of "
            f"{START_CANDIDATES} candidates does for the others: they end `feature_lost` at step 0)"
        )
        + f"; control period {s['dt']} s. "
        f"Theorem 1: {100 * summary['theorem1']['share_inside']:.2f} % of the draws inside its set, smallest margin "
        f"{summary['theorem1']['min_margin']:.4f}.",
        "",
    ]
    lines += _law_table(summary)
    lines += _scale_table(summary)
    lines += _required_section(summary)
    lines += _worst_section(summary)
    lines += ["", "## Arm", "", summary["plant"]["note"]]
    lines += _inputs_section(summary, study)
    lines += ["", "## Limits", "", "What the simulation leaves out; a real servo also meets:", ""]
    lines += [f"- {x}" for x in LIMITS]
    if figures:
        lines += ["", "## Figures", ""]
        lines += [f"![]({name}.png)" for name in figures]
    if command:
        lines += ["", f"Made by `{command}`."]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- report.html and draws.csv


def _inline(text: str) -> str:
    """``**bold**``, ``*emphasis*`` and ```code``` spans of one line of the report, as HTML."""
    import html
    import re

    out = []
    for i, part in enumerate(text.split("`")):
        if i % 2:
            out.append(f"<code>{html.escape(part)}</code>")
        else:
            part = html.escape(part)
            part = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", part)
            part = re.sub(r"(?<![\w*])\*(?!\s)(.+?)(?<!\s)\*(?![\w*])", r"<em>\1</em>", part)
            out.append(part)
    return "".join(out)


def html_page(md: str, figures: dict) -> str:
    """``report.md`` as one self-contained HTML page: the figures inline as base64 PNG (the
    Markdown this module writes: headings, paragraphs, tables, lists, code blocks, images)."""
    import base64
    import html
    import io

    images = {}
    for name, fig in figures.items():
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=120, bbox_inches="tight")
        images[f"{name}.png"] = base64.b64encode(buf.getvalue()).decode("ascii")
    body: list[str] = []
    lines = md.split("\n")
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.startswith("```"):
            j = i + 1
            while j < len(lines) and not lines[j].startswith("```"):
                j += 1
            body.append("<pre>" + html.escape("\n".join(lines[i + 1 : j])) + "</pre>")
            i = j + 1
            continue
        if line.startswith("|"):
            rows = []
            while i < len(lines) and lines[i].startswith("|"):
                rows.append([c.strip() for c in lines[i].strip().strip("|").split("|")])
                i += 1
            head, rest = rows[0], [r for r in rows[1:] if not all(set(c) <= set("-:") for c in r)]
            body.append(
                "<table><tr>"
                + "".join(f"<th>{_inline(c)}</th>" for c in head)
                + "</tr>"
                + "".join("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in r) + "</tr>" for r in rest)
                + "</table>"
            )
            continue
        if line.startswith("- "):
            items = []
            while i < len(lines) and lines[i].startswith("- "):
                items.append(f"<li>{_inline(lines[i][2:])}</li>")
                i += 1
            body.append("<ul>" + "".join(items) + "</ul>")
            continue
        if line.startswith("#"):
            level = len(line) - len(line.lstrip("#"))
            body.append(f"<h{level}>{_inline(line[level:].strip())}</h{level}>")
        elif line.startswith("![](") and line.endswith(")"):
            name = line[4:-1]
            if name in images:
                body.append(f'<p><img alt="{html.escape(name)}" src="data:image/png;base64,{images[name]}"></p>')
        elif line.strip():
            para = [line]
            while (
                i + 1 < len(lines)
                and lines[i + 1].strip()
                and not lines[i + 1].startswith(("#", "|", "- ", "```", "!["))
            ):
                i += 1
                para.append(lines[i])
            body.append("<p>" + _inline(" ".join(para)) + "</p>")
        i += 1
    style = (
        "body{font-family:sans-serif;max-width:70em;margin:2em auto;line-height:1.4}"
        "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:.25em .5em;"
        "vertical-align:top}th{background:#eee}pre{background:#f6f6f6;padding:.5em;overflow-x:auto}"
        "img{max-width:100%}"
    )
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>jvs certify</title>'
        f"<style>{style}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n"
    )


def draws_table(study: Study, summary: dict, arrays: dict) -> dict[str, np.ndarray]:
    """``draws.csv``: one row per draw at the stated uncertainty, every column's unit in its
    name: the calibration errors (true minus nominal), its σ distance, Theorem 1's margin, the
    start, and per law that ran its outcome, whether it stopped, whether within tolerance, its
    steps, time and final errors."""
    s = study.study
    n = s.draws
    cols: dict[str, np.ndarray] = {"draw": np.arange(n)}
    d_int = arrays["d_intrinsics"]
    for j, k in enumerate(("fx", "fy", "cx", "cy")):
        cols[f"d_{k}_px"] = d_int[:, j]
    for j, a in enumerate("xyz"):
        cols[f"d_rot_{a}_deg"] = np.rad2deg(arrays["d_rot"][:, j])
    for j, a in enumerate("xyz"):
        cols[f"d_trans_{a}_mm"] = 1e3 * arrays["d_trans"][:, j]
    if "d_distortion" in arrays:
        for j, k in enumerate(study.camera.lens_names()):
            cols[f"d_{k}"] = arrays["d_distortion"][:, j]
    cols["sigma_distance"] = arrays["sigmas"]
    cols["theorem1_margin"] = arrays["margin"]
    if "start_rotvec" in arrays:
        for j, a in enumerate("xyz"):
            cols[f"start_rotvec_{a}_deg"] = np.rad2deg(arrays["start_rotvec"][:, j])
        for j, a in enumerate("xyz"):
            cols[f"start_trans_{a}_mm"] = 1e3 * arrays["start_trans"][:, j]
    names = np.asarray(["stopped" if x == "converged" else x for x in outcomes.NAMES], dtype=object)
    for law, v in summary["laws"].items():
        if v.get("status") != "ran":
            continue
        code = arrays[f"{law}.outcome"]
        rot, trans = arrays[f"{law}.rot_err_deg"], arrays[f"{law}.trans_err_mm"]
        stopped = code == outcomes.CONVERGED
        cols[f"{law}.outcome"] = names[code]
        cols[f"{law}.stopped"] = stopped
        cols[f"{law}.within_tolerance"] = stopped & (rot <= s.tolerance_deg) & (trans <= s.tolerance_mm)
        cols[f"{law}.steps"] = arrays[f"{law}.steps"]
        cols[f"{law}.time_s"] = s.dt * arrays[f"{law}.steps"].astype(np.float64)
        cols[f"{law}.final_rot_deg"] = rot
        cols[f"{law}.final_trans_mm"] = trans
    return cols
