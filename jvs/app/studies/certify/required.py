"""The required calibration: how far each part of the calibration may be off before the
certificate fails.

A scale point s of a parameter group runs the recommended law on the first draws of the scale-1
standard normals with that group's deviations × s (:func:`jvs.app.studies.certify.draws.group_draws`);
it is *certified* when the 95 % Wilson lower bound of its share within tolerance is at least the
99 % target. :func:`bisect` brackets the crossing: from s = 1 it steps ×4 (or ÷4) until a point
on the other side is found, then halves the bracket in log s until its ratio is at most the
resolution, each point run once.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from jvs.app.studies.certify.schema import GROUPS, TARGET_SHARE, Study

#: the factor of each step from s = 1 before the target is crossed
STEP = 4.0


def groups_of(study: Study) -> list[str]:
    """The parameter groups of ``study`` whose uncertainty is stated non-zero (distortion only
    where its coefficients' uncertainty is drawn)."""
    c, h = study.camera, study.hand_eye
    out = []
    if np.any(c.cov != 0) or (c.joint_cov is not None and np.any(c.joint_cov[:4, :4] != 0)):
        out.append("intrinsics")
    if np.any(h.rot_std_rad != 0):
        out.append("hand_eye_rotation")
    if np.any(h.trans_std_m != 0):
        out.append("hand_eye_translation")
    if c.lens_names() and np.any(c.lens_cov != 0):
        out.append("distortion")
    assert set(out) <= set(GROUPS)
    return out


def certified(share: dict) -> bool:
    """A scale point passes: the 95 % Wilson lower bound of its share is at least the target."""
    return share["wilson_low"] >= TARGET_SHARE


def bracket(tried: dict[float, dict]) -> tuple[float | None, float | None]:
    """(low, high): the smallest failing scale tried and the largest certified one below it
    (None where there is none)."""
    bad = [s for s, v in tried.items() if not certified(v)]
    high = min(bad) if bad else None
    ok = [s for s, v in tried.items() if certified(v) and (high is None or s < high)]
    return (max(ok) if ok else None), high


def bisection(known: dict[float, dict], points: int, resolution: float, scale_range: tuple[float, float]):
    """The crossing of the target by geometric bisection, as a generator: it yields each scale s
    to run and is sent that scale's share (a :func:`jvs.app.studies.certify.run.share` dict:
    ``k``, ``n``, ``share``, ``wilson_low``, ``wilson_high``); its return value is the result
    (:func:`bisect`). Several bisections can so run side by side, their points of one round in one
    sweep (:func:`lockstep`).

    Args:
      known: scale -> share already run (at least s = 1).
      points: the most new scale points to run.
      resolution: stop when high / low is at most this.
      scale_range: (smallest, largest) scale to try.
    """
    tried = dict(known)
    lo_lim, hi_lim = scale_range
    runs = 0
    while runs < points:
        lo, hi = bracket(tried)
        if lo is not None and hi is not None:
            if hi / lo <= resolution:
                break
            s = math.sqrt(lo * hi)
        elif hi is None:  # every scale tried passes: step up
            top = max(tried)
            if top >= hi_lim:
                break
            s = min(top * STEP, hi_lim)
        else:  # every scale tried fails: step down
            bottom = min(tried)
            if bottom <= lo_lim:
                break
            s = max(bottom / STEP, lo_lim)
        tried[s] = yield s
        runs += 1
    lo, hi = bracket(tried)
    return dict(
        low=lo,
        high=hi,
        resolved=lo is not None and hi is not None and hi / lo <= resolution,
        resolution=resolution,
        points=[dict(scale=s, **tried[s]) for s in sorted(tried)],
        new_points=runs,
    )


def lockstep(searches: dict, evaluate: Callable[[dict], dict], done: Callable | None = None) -> dict:
    """Run generators of :func:`bisection` side by side: each round, ``evaluate({key: s, ...})``
    gets the next scale of every search still running and returns ``{key: share, ...}``;
    ``done(key, result)`` is called as each search ends. Returns ``{key: result}`` in the order
    of ``searches``."""
    results, pending = {}, {}

    def advance(key, value=None, first=False):
        try:
            pending[key] = next(searches[key]) if first else searches[key].send(value)
        except StopIteration as stop:
            results[key] = stop.value
            if done is not None:
                done(key, stop.value)

    for key in searches:
        advance(key, first=True)
    while pending:
        asked, shares = dict(pending), evaluate(dict(pending))
        pending.clear()
        for key in asked:
            advance(key, shares[key])
    return {key: results[key] for key in searches}


def bisect(
    evaluate: Callable[[float], dict],
    known: dict[float, dict],
    points: int,
    resolution: float,
    scale_range: tuple[float, float],
) -> dict:
    """The crossing of the target by geometric bisection (:func:`bisection`), one point at a time.

    Args:
      evaluate: ``evaluate(s) -> share`` of scale s.
      known, points, resolution, scale_range: as for :func:`bisection`.

    Returns:
      ``low`` (the largest certified scale below ``high``; None: not even the smallest tried),
      ``high`` (the smallest failing scale; None: every scale tried passes), ``resolved`` (the
      bracket's ratio is within ``resolution``), ``points`` (every scale tried, sorted, with its
      share) and ``new_points`` (how many were run here).
    """
    search = bisection(known, points, resolution, scale_range)
    return lockstep({0: search}, lambda asked: {0: evaluate(asked[0])})[0]


def stated_sigmas(study: Study, group: str | None) -> dict[str, tuple[float, str]]:
    """The stated σ of each parameter of ``group`` (None: every group) with its unit."""
    c, h = study.camera, study.hand_eye
    out: dict[str, tuple[float, str]] = {}
    if group in (None, "intrinsics"):
        out.update({k: (float(v), "px") for k, v in zip(("fx", "fy", "cx", "cy"), c.std)})
    if group in (None, "hand_eye_rotation"):
        out.update({f"rot_{a}": (float(v), "°") for a, v in zip("xyz", np.rad2deg(h.rot_std_rad))})
    if group in (None, "hand_eye_translation"):
        out.update({f"trans_{a}": (float(v), "mm") for a, v in zip("xyz", 1e3 * h.trans_std_m)})
    if group in (None, "distortion") and c.lens_names():
        out.update({k: (float(v), "") for k, v in zip(c.lens_names(), np.sqrt(np.diag(c.lens_cov)))})
    return out
