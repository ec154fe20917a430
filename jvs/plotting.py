"""Figures of sweeps (the only module importing matplotlib; PNG files). It keeps the
importer's backend: the ``jvs`` command picks Agg itself.

* :func:`heatmaps`: convergence rate, median steps of converged trials and median final errors
  of all trials (log colour scale) over a 2-D
  grid of calibration parameters (:func:`jvs.summary.grid_summary`), one row per estimator, with the
  contour ``median λmin(sym(R̃Ã)) = 0`` of Theorem 1 overlaid (dashed white/black).
* :func:`margin_scatter`: Theorem 1 margin against outcome, one panel per estimator.
"""

from __future__ import annotations

import os

import matplotlib.pyplot as plt
import numpy as np

from jvs import outcomes

_PANELS = (
    ("convergence_rate", "convergence rate", "viridis", (0.0, 1.0)),
    ("median_steps", "median steps to converge", "magma", None),
    ("median_rot_err_all_deg", "median final rot. err, all trials (deg)", "cividis", None),
    ("median_trans_err_all_mm", "median final trans. err, all trials (mm)", "cividis", None),
)
#: one colour per outcome code (``len(_COLORS) == len(outcomes.Outcome)``, tested)
_COLORS = ("tab:green", "tab:orange", "tab:red", "tab:purple", "black", "tab:brown", "tab:pink", "tab:gray")


def _edges(v: np.ndarray) -> np.ndarray:
    """Cell edges for pcolormesh from (n,) cell centres."""
    v = np.asarray(v, np.float64)
    if v.size == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def heatmaps(summaries, xlabel: str, ylabel: str, path: str, title: str = "") -> str:
    """Write a PNG of per-cell statistics over a 2-D grid.

    Args:
      summaries: one :func:`jvs.summary.grid_summary` dict, or ``{label: summary}`` (one row each,
        e.g. one per estimator, all on the same grid).
      xlabel, ylabel: axis labels (the grid's x and y parameters).
      path: output PNG file.
      title: figure title.

    Returns:
      ``path``.
    """
    if "convergence_rate" in summaries:
        summaries = {"": summaries}
    rows = list(summaries.items())
    fig, axes = plt.subplots(
        len(rows), len(_PANELS), figsize=(4.2 * len(_PANELS), 3.4 * len(rows)), squeeze=False, constrained_layout=True
    )
    for r, (label, s) in enumerate(rows):
        xe, ye = _edges(s["x"]), _edges(s["y"])
        for c, (key, name, cmap, lim) in enumerate(_PANELS):
            ax = axes[r, c]
            val = np.asarray(s[key], np.float64)
            kw = dict(vmin=lim[0], vmax=lim[1]) if lim else {}
            if key.endswith("_deg") or key.endswith("_mm"):
                finite = val[np.isfinite(val) & (val > 0)]
                if finite.size:
                    from matplotlib.colors import LogNorm

                    kw = dict(norm=LogNorm(vmin=max(finite.min(), 1e-4), vmax=max(finite.max(), 1e-3)))
            mesh = ax.pcolormesh(xe, ye, np.ma.masked_invalid(val), cmap=cmap, shading="flat", **kw)
            fig.colorbar(mesh, ax=ax)
            m = np.asarray(s["median_margin"], np.float64)
            if m.shape[0] > 1 and m.shape[1] > 1 and np.nanmin(m) < 0 < np.nanmax(m):
                ax.contour(s["x"], s["y"], m, levels=[0.0], colors="w", linewidths=2.0)
                ax.contour(s["x"], s["y"], m, levels=[0.0], colors="k", linewidths=1.0, linestyles="--")
            ax.set_xlabel(xlabel)
            ax.set_ylabel(ylabel)
            ax.set_title(f"{label}: {name}" if label else name, fontsize=9)
    if title:
        fig.suptitle(title + "   (dashed: median λmin(sym R̃Ã) = 0)")
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def margin_scatter(metrics_by_label: dict, path: str, title: str = "", seed: int = 0) -> str:
    """Write a PNG: Theorem 1 margin (x) against outcome (y, jittered), one panel per label.

    Args:
      metrics_by_label: ``{label: metrics}`` of :func:`jvs.sweep.sweep`.
      path: output PNG file.
    """
    rng = np.random.default_rng(seed)
    items = list(metrics_by_label.items())
    fig, axes = plt.subplots(1, len(items), figsize=(5.0 * len(items), 3.6), squeeze=False, constrained_layout=True)
    for ax, (label, m) in zip(axes[0], items):
        out = np.asarray(m["outcome"])
        margin = np.asarray(m["margin"])
        for code, name in enumerate(outcomes.NAMES):
            sel = out == code
            if not sel.any():
                continue
            y = code + rng.uniform(-0.3, 0.3, sel.sum())
            ax.scatter(margin[sel], y, s=3, alpha=0.4, color=_COLORS[code], label=f"{name} ({sel.sum()})")
        ax.axvline(0.0, color="k", ls="--", lw=1)
        ax.set_yticks(range(len(outcomes.NAMES)), outcomes.NAMES)
        ax.set_xlabel("Theorem 1 margin λmin(sym R̃Ã)")
        ax.set_title(label)
        ax.legend(fontsize=7, loc="best")
    if title:
        fig.suptitle(title)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# --------------------------------------------------------------------------- one run (jvs run / jvs plot)


def _rotation_angle_deg(r_a: np.ndarray, r_b: np.ndarray) -> np.ndarray:
    """Angles (deg) of ``r_aᵀ r_b`` for (T, 3, 3) and (3, 3) rotations."""
    rel = np.einsum("ji,tjk->tik", r_b, r_a)
    c = np.clip((np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    return np.rad2deg(np.arccos(c))


def run_figures(traj: dict, dt: float, out_dir: str, log_scale: bool = True) -> list[str]:
    """The figures of one trial, as ViSP and Machine Vision Toolbox users expect them.

    Args:
      traj: the per-step arrays of :func:`jvs.loop.run_trial` with ``keep_trajectory`` (numpy).
      dt: control period (s).
      out_dir: folder for the PNGs.
      log_scale: log y-axis for errors, d(T) and the Lyapunov function.

    Returns:
      Paths written: ``features.png`` (image trajectories, start ○ and goal ×), ``errors.png``
      (tool rotation/translation error, d(T), estimated θ), ``velocities.png`` (commanded twist),
      ``lyapunov.png`` (eq 12) and ``path3d.png`` (the tool's path).
    """
    os.makedirs(out_dir, exist_ok=True)
    active = np.asarray(traj["active"], bool)
    n = max(int(active.sum()), 1)
    t = np.arange(n) * dt
    sel = lambda k: np.asarray(traj[k])[:n]  # noqa: E731
    paths = []

    def save(fig, name):
        path = os.path.join(out_dir, name)
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)

    corners = sel("corners")
    goal = np.asarray(traj["goal_corners"])
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    for i in range(corners.shape[1]):
        ax.plot(corners[:, i, 0], corners[:, i, 1], "-", lw=0.8, color="tab:blue")
    ax.plot(corners[0, :, 0], corners[0, :, 1], "o", mfc="none", color="tab:blue", label="start")
    ax.plot(goal[:, 0], goal[:, 1], "x", color="tab:red", label="goal")
    ax.set(xlabel="u (px)", ylabel="v (px)", title="Feature trajectories")
    ax.invert_yaxis()
    ax.set_aspect("equal")
    ax.legend()
    save(fig, "features.png")

    rot_err = _rotation_angle_deg(sel("tool_rot"), np.asarray(traj["goal_tool_rot"]))
    trans_err = 1e3 * np.linalg.norm(sel("tool_trans") - np.asarray(traj["goal_tool_trans"]), axis=1)
    fig, axes = plt.subplots(2, 1, figsize=(6.4, 6.0), sharex=True)
    axes[0].plot(t, rot_err, label="tool rotation error (°)")
    axes[0].plot(t, np.rad2deg(sel("theta_est")), "--", label="estimated θ (°)")
    axes[0].plot(t, trans_err, label="tool translation error (mm)")
    axes[1].plot(t, sel("d"), color="tab:purple", label="d(T) (px)")
    for ax in axes:
        if log_scale:
            ax.set_yscale("log")
        ax.legend()
        ax.grid(alpha=0.3)
    axes[1].set_xlabel("time (s)")
    axes[0].set_title("Errors")
    save(fig, "errors.png")

    twist = sel("twist")
    fig, axes = plt.subplots(2, 1, figsize=(6.4, 5.0), sharex=True)
    for j, name in enumerate("xyz"):
        axes[0].plot(t, twist[:, j], label=f"ω{name}")
        axes[1].plot(t, twist[:, 3 + j], label=f"v{name}")
    axes[0].set(ylabel="rad/s", title="Commanded tool twist (eqs 9–10)")
    axes[1].set(ylabel="m/s", xlabel="time (s)")
    for ax in axes:
        ax.legend(ncol=3)
        ax.grid(alpha=0.3)
    save(fig, "velocities.png")

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    ax.plot(t, sel("lyapunov"))
    if log_scale:
        ax.set_yscale("log")
    ax.set(xlabel="time (s)", ylabel="L(R, T)", title="Lyapunov function (eq 12)")
    ax.grid(alpha=0.3)
    save(fig, "lyapunov.png")

    p = 1e3 * sel("tool_trans")
    g = 1e3 * np.asarray(traj["goal_tool_trans"])
    fig = plt.figure(figsize=(5.5, 5.0))
    ax = fig.add_subplot(projection="3d")
    ax.plot(p[:, 0], p[:, 1], p[:, 2])
    ax.scatter(*p[0], marker="o", label="start")
    ax.scatter(*g, marker="x", color="tab:red", label="goal")
    ax.set(xlabel="x (mm)", ylabel="y (mm)", zlabel="z (mm)", title="Tool path (world frame)")
    ax.legend()
    save(fig, "path3d.png")
    return paths


def image_frames(frames: list[tuple[np.ndarray, np.ndarray, str]], path: str) -> str:
    """Rendered frames of an image-mode run with the tracked corners drawn on them.

    Args:
      frames: ``(image, corners, title)`` per panel: (H, W) grey image in [0, 1], (N, 2) tracked
        corners (pixels, centre of pixel (r, c) at (c + 0.5, r + 0.5)), a title.
      path: PNG path.

    Returns:
      ``path``.
    """
    fig, axes = plt.subplots(1, len(frames), figsize=(4.2 * len(frames), 3.4), squeeze=False)
    for ax, (image, corners, title) in zip(axes[0], frames):
        h, w = image.shape
        ax.imshow(image, cmap="gray", vmin=0.0, vmax=1.0, extent=(0, w, h, 0), interpolation="nearest")
        ax.plot(corners[:, 0], corners[:, 1], "+", color="tab:red", ms=7, mew=1.2, label="tracked corners")
        ax.set_title(title)
        ax.set_xlim(0, w)
        ax.set_ylim(h, 0)
        ax.set_xlabel("u (px)")
        ax.set_ylabel("v (px)")
    axes[0][0].legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
