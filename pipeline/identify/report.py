"""What an identification found, as numbers (:func:`summary`, JSON-able, stable keys) and as a report (:func:`markdown`,
written from the summary alone, so every number in the text is one of the summary's).

Per body the report gives the combined parameters of the body (links rigidly attached included) in its link frame:
mass, centre of mass, and the rotational inertia's diagonal about the centre of mass, prior -> identified with a
standard deviation, and how much of the body's 10-dimensional parameter space the data identify (the rest: not
excited by the motion, hidden by the contacts, or structurally invisible; :mod:`.solve`). A quantity's deviation is
``sqrt(g^T cov g)`` with ``g`` its gradient (central differences) and ``cov`` the solution's posterior covariance (the
identified directions' deviations, the prior's elsewhere), so a quantity the data do not determine shows the prior's
spread; it is marked identified when at least :data:`IDENTIFIED_SHARE` of it (as a function of the metric
coordinates, squared) lies in the identified directions. Deviations are statistical (the jackknife over time blocks):
a model error common to every block (an unmodelled force) is not in them.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import pinocchio as pin

from .bodies import Body, pseudo_inertia
from .collect import EVENT_GUARD_S, FALL_GUARD_S, LIMIT_MARGIN_RAD, SWITCH_GUARD_S
from .run import IdentificationResult
from .solve import PRIOR_STD

__all__ = ["IDENTIFIED_SHARE", "markdown", "summary"]

IDENTIFIED_SHARE = 0.99  # a quantity 1 % outside the identified directions carries 10 % of the prior's error
_QUANTITIES = ("mass_kg", "com_x_m", "com_y_m", "com_z_m", "I_xx_kgm2", "I_yy_kgm2", "I_zz_kgm2")
_REASONS = ("not_excited", "hidden_by_contact", "structural")


def _quantities(body: Body, pi: np.ndarray) -> np.ndarray:
    """``(7,)`` mass, CoM (link frame) and the inertia's diagonal about the CoM (link axes) of parameters ``pi``."""
    inertia = body.placement.actInv(pin.Inertia.FromDynamicParameters(pi))
    c, I = np.asarray(inertia.lever), np.asarray(inertia.inertia)
    return np.array([inertia.mass, *c, I[0, 0], I[1, 1], I[2, 2]])


def _gradient(f: Callable[[np.ndarray], np.ndarray], x: np.ndarray) -> np.ndarray:
    """``(len(f(x)), len(x))`` central-difference Jacobian (steps relative to the entries' scale)."""
    h = 1e-6 * max(float(np.max(np.abs(x))), 1e-12)
    return np.stack([(f(x + h * e) - f(x - h * e)) / (2 * h) for e in np.eye(len(x))], axis=1)


def _body(res: IdentificationResult, i: int) -> dict[str, Any]:
    space, sub = res.space, res.subspaces
    body = space.bodies[i]
    p0, p1 = res.params(space.x0)[i], res.params(res.solution.x)[i]
    old, new = _quantities(body, p0), _quantities(body, p1)
    sl = slice(10 * i, 10 * i + 10)
    g = _gradient(lambda p: _quantities(body, p), p1)  # (7, 10)
    cov = res.solution.cov_x[sl, sl]
    std = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", g, cov, g), 0.0))
    out: dict[str, Any] = {"link": body.name, "identified": body.free, "fixed_links": list(body.fixed_links)}
    for k, name in enumerate(_QUANTITIES):
        gx = np.zeros(space.T.shape[0])
        gx[sl] = g[k]
        share = sub.shares(space.T.T @ gx)
        ident = body.free and share["identified"] >= IDENTIFIED_SHARE
        out[name] = {"prior": float(old[k]), "identified": float(new[k]), "std": float(std[k]), "is_identified": ident,
                     "identified_share": share["identified"]}
    coords = space.body_coords(i)
    dims = sub.dims(coords) if coords.size else dict.fromkeys(("identified", *_REASONS), 0.0)
    out["dimensions"] = {"identified": dims["identified"], "not_excited": dims["unexcited"],
                         "hidden_by_contact": dims["contact"], "structural": dims["structural"]}
    if body.free:
        out["min_pseudo_inertia_eigenvalue"] = float(np.linalg.eigvalsh(pseudo_inertia(p1 - body.fixed))[0])
    return out


def _friction(res: IdentificationResult) -> dict[str, Any]:
    space = res.space
    if not space.friction:
        return {}
    n = len(space.joints)
    x, cov = res.solution.x[space.n_pi :], res.solution.cov_x[space.n_pi :, space.n_pi :]
    out: dict[str, Any] = {}
    for j, name in enumerate(space.joints):
        entry = {}
        for kind, k in (("coulomb_Nm", j), ("viscous_Nms_per_rad", n + j)):
            c = space.friction_coord(k)
            share = 0.0 if c is None else res.subspaces.shares(np.eye(space.n_z)[c])["identified"]
            entry[kind] = {"identified_value": float(x[k]), "std": float(np.sqrt(max(cov[k, k], 0.0))),
                           "is_identified": share >= IDENTIFIED_SHARE, "identified_share": share,
                           "held_at_zero": c is None}
        out[name] = entry
    return out


def summary(res: IdentificationResult) -> dict[str, Any]:
    """Every number of the identification (module docstring), JSON-able."""
    d, sub, sol = res.directions, res.subspaces, res.solution
    resid = res.residuals()
    test = resid["test"]
    return {
        "logs": [{"source": lr.source, "frames": dict(lr.frames),
                  "held_out_from_s": None if lr.t_split_ns is None else lr.t_split_ns * 1e-9} for lr in res.logs],
        "prior": res.prior.origin,
        "holdout": res.config.holdout,
        "friction": res.space.friction,
        "parameters": {"bodies": len(res.space.bodies), "identified_bodies": len(res.space.free),
                       "coordinates": res.space.n_z},
        "identifiability": {
            "identified": int(d.identified.sum()), "not_excited": int(sub.unexcited.shape[1]),
            "hidden_by_contact": int(sub.contact.shape[1]), "structural": int(sub.structural.shape[1]),
            "condition": d.condition, "row_sigma_Nm": d.sigma, "identified_std": res.config.identified_std,
            "prior_std": PRIOR_STD},
        "guards": {"contact_switch_s": SWITCH_GUARD_S, "push_stumble_s": EVENT_GUARD_S, "fall_s": FALL_GUARD_S,
                   "joint_limit_margin": LIMIT_MARGIN_RAD, "stiction_radps": res.config.stick_radps},
        "residual_Nm": resid,
        "held_out_reduction": (test["prior"] / test["identified"]) if test["rows"] and test["identified"] > 0
        else None,
        "joint_residual_Nm": res.joint_residuals(),
        "bodies": [_body(res, i) for i in range(len(res.space.bodies))],
        "friction_parameters": _friction(res),
        "solver": {"message": sol.message, "constrained": sol.constrained, "data_misfit": sol.data_misfit},
    }


def _f(x: float | None, spec: str = ".4g") -> str:
    return "-" if x is None or (isinstance(x, float) and not np.isfinite(x)) else format(x, spec)


def _change(q: Mapping[str, Any], scale: float = 1.0, spec: str = ".4g") -> str:
    """``old -> new +- std``, in bold where identified."""
    s = f"{_f(q['prior'] * scale, spec)} -> {_f(q['identified'] * scale, spec)} +- {_f(q['std'] * scale, '.2g')}"
    return f"**{s}**" if q["is_identified"] else s


def _data_md(s: Mapping[str, Any]) -> list[str]:
    L = ["## Data", "", "| log | frames | training | held out (from) | left out: switch / limit / push / stumble / "
         "fall / no acceleration |", "|---|---|---|---|---|"]
    for lg in s["logs"]:
        fr = lg["frames"]
        left = " / ".join(str(fr[k]) for k in ("contact_switch", "joint_limit", "push", "stumble", "fall",
                                                "no_acceleration"))
        L.append(f"| {lg['source']} | {fr['total']} | {fr['train']} | {fr['test']} ({_f(lg['held_out_from_s'], '.2f')}"
                 f" s) | {left} |")
    g = s["guards"]
    return [*L, "", f"Left out: frames within {g['contact_switch_s']} s of a contact switch or of a joint within "
            f"{g['joint_limit_margin']} of a limit, within {g['push_stumble_s']} s of a push or a stumble, from "
            f"{g['fall_s']} s before a fall."
            + (f" Joints slower than {g['stiction_radps']} rad/s were taken as held by stiction: their torque is "
               "left out of that frame's equations, like a contact force." if g["stiction_radps"] else ""), ""]


def _residual_md(s: Mapping[str, Any]) -> list[str]:
    r, red = s["residual_Nm"], s["held_out_reduction"]
    L = ["## Torque residual, prior -> identified", "",
         "Constraint-free residual `S_u Q^T (Y pi + S^T tau_f - S^T tau)`, RMS per row (N m); held out: the last "
         f"{s['holdout']:.0%} of each log's frames (a split by time).", "",
         "| frames | prior | identified | prior / identified |", "|---|---|---|---|"]
    for name in ("train", "test"):
        q = r[name]
        ratio = q["prior"] / q["identified"] if q["rows"] and q["identified"] > 0 else None
        L.append(f"| {'training' if name == 'train' else 'held out'} ({int(q['rows'])} rows) | {_f(q['prior'])} | "
                 f"{_f(q['identified'])} | {_f(ratio, '.3g')} |")
    L += ["", f"Held-out reduction: **{_f(red, '.3g')}x**.", "",
          "Per joint, held out: RMS of the joint torque error `(S_u Q^T S^T)^# r` (N m; the part of the torque a "
          "model determines):", "", "| joint | prior | identified |", "|---|---|---|"]
    L += [f"| {j} | {_f(v['prior'])} | {_f(v['identified'])} |" for j, v in s["joint_residual_Nm"].items()]
    return [*L, ""]


def _identifiability_md(s: Mapping[str, Any]) -> list[str]:
    i = s["identifiability"]
    n = s["parameters"]["coordinates"]
    L = ["## What the data identify", "",
         f"Of {n} parameters ({s['parameters']['identified_bodies']} bodies x 10 inertial"
         + (f", {n - 10 * s['parameters']['identified_bodies']} friction" if s["friction"] else "") +
         f"): **{i['identified']} identified** combinations (the log's base parameters; condition "
         f"{_f(i['condition'], '.3g')} in metric coordinates, row noise {_f(i['row_sigma_Nm'], '.3g')} N m), "
         f"{i['not_excited']} not excited by this motion (their estimate's deviation above {i['identified_std']}, "
         f"1/{i['prior_std'] / i['identified_std']:.0f} of the prior's {i['prior_std']}: the prior is kept), "
         f"{i['hidden_by_contact']} hidden by the contacts "
         f"(a foot in contact in every frame: its wrench is a contact force), {i['structural']} structural (no motion "
         "shows them). Per body, dimensions of its 10:", "",
         "| link | identified | not excited | hidden by contact | structural |", "|---|---|---|---|---|"]
    for b in s["bodies"]:
        dm = b["dimensions"]
        L.append(f"| {b['link']} | {dm['identified']:.1f} | {dm['not_excited']:.1f} | {dm['hidden_by_contact']:.1f} | "
                 f"{dm['structural']:.1f} |" if b["identified"]
                 else f"| {b['link']} | massless in the prior: kept | | | |")
    return [*L, ""]


def _parameters_md(s: Mapping[str, Any]) -> list[str]:
    L = ["## Parameters, prior -> identified +- standard deviation", "",
         "Each body with the links rigidly attached to it, in its link frame; **bold**: identified (at least "
         f"{IDENTIFIED_SHARE:.0%} in the identified directions), otherwise the prior's spread shows in the deviation.",
         "",
         "| link | mass (kg) | CoM x / y / z (mm) | I_xx / I_yy / I_zz about the CoM (kg m^2) |", "|---|---|---|---|"]
    for b in s["bodies"]:
        com = " / ".join(_change(b[k], 1000.0, ".1f") for k in ("com_x_m", "com_y_m", "com_z_m"))
        inertia = " / ".join(_change(b[k], 1.0, ".3g") for k in ("I_xx_kgm2", "I_yy_kgm2", "I_zz_kgm2"))
        L.append(f"| {b['link']} | {_change(b['mass_kg'])} | {com} | {inertia} |")
    fr = s["friction_parameters"]
    if fr:
        L += ["", "Joint friction (`tau_f = F_c tanh(qd / 0.02) + F_v qd`, both >= 0):", "",
              "| joint | Coulomb F_c (N m) | viscous F_v (N m s/rad) |", "|---|---|---|"]
        for j, v in fr.items():
            cells = [("0 (held: the data asked for a negative value)" if q["held_at_zero"] else
                      f"**{_f(q['identified_value'])} +- {_f(q['std'], '.2g')}**" if q["is_identified"] else
                      f"{_f(q['identified_value'])} +- {_f(q['std'], '.2g')}") for q in v.values()]
            L.append(f"| {j} | {cells[0]} | {cells[1]} |")
    so = s["solver"]
    return [*L, "", f"Solution: {so['message']} (misfit of the identified directions {_f(so['data_misfit'], '.3g')} "
            "of their standard deviations, RMS).", ""]


def markdown(s: Mapping[str, Any], urdf: str | None = None) -> str:
    """The report of :func:`summary` ``s`` (``urdf``: where the calibrated URDF was written)."""
    head = ["# Inertial parameters identified in the constraint-free space", "",
            f"Prior: {s['prior']}." + (f" Calibrated URDF: `{urdf}`." if urdf else ""), ""]
    return "\n".join(head + _data_md(s) + _residual_md(s) + _identifiability_md(s) + _parameters_md(s))
