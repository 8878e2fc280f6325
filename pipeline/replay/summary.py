"""The replay summary: running statistics over the replayed batches (bounded memory), a JSON-able dict with stable
keys, and the short text ``fbid replay`` prints."""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..dynamics.checks import JUMP_CLASSES
from ..io.reader import Event
from ..io.source import FrameBatch
from .context import ReplayContext
from .estimators import feasible_base, selected_sources
from .feasibility import LIMIT_CHECKS, check_values, checked_sources
from .result import Feasibility, FeasibilityEvent, FrameResult, JumpEvent, JumpEvents

__all__ = ["ReplayEnd", "SummaryAccumulator", "format_summary", "json_default"]

#: The jump quantities reported as the largest jump with unchanged contacts (summary key -> Jumps attribute).
_SAME_CONTACTS = {"Q_raw": "Q_raw", "Q_canonical": "Q_canonical", "P": "P", "tau_Nm": "tau_Nm"}
#: |tau_id - tau_ff| above this (N m) is kept per frame until the end, to be split by the log's ``id_limited``
#: episodes (frames where the controller left eq 15 to stay within its limits, pipeline.bounded_inverse_dynamics)
_FF_TRACK_NM = 1e-6


def _limited_intervals(events: list[Event], dt_ns: int | None) -> list[tuple[int, int]]:
    """``[start, end)`` stamps (ns) of the log's ``id_limited_start`` / ``id_limited_end`` episodes (the end from
    the episode's ``duration_s`` when the log gives it: an episode closed at the run's end includes its last
    frame; an episode never closed, a truncated log's, lasts to its end)."""
    out, start = [], None
    for e in events:
        if e.kind == "id_limited_start":
            start = e.t_ns
        elif e.kind == "id_limited_end" and start is not None:
            duration = e.detail.get("duration_s")
            end = e.t_ns
            if dt_ns and isinstance(duration, int | float) and math.isfinite(duration):
                end = start + round(duration * 1e9 / dt_ns) * dt_ns
            out.append((start, end))
            start = None
    if start is not None:
        out.append((start, 2**62))
    return out


@dataclass(frozen=True)
class ReplayEnd:
    """What is known once every frame is replayed: the log's events, the jump events, the log's damage."""

    log_events: list[Event] = field(default_factory=list)
    jump_events: Sequence[JumpEvent] = field(default_factory=JumpEvents.empty)
    damage: list[str] = field(default_factory=list)
    feasibility_events: Sequence[FeasibilityEvent] = field(default_factory=list)

    def all_events(self) -> list[tuple[int, str, dict[str, Any]]]:
        """Log events, jump events (``jump:<class>``) and violation episodes (``infeasible:<check>``), in time
        order."""
        events = [(e.t_ns, e.kind, e.detail) for e in self.log_events]
        events += [(t, f"jump:{c}", d) for t, c, d in self.jump_events]
        events += list(self.feasibility_events)
        return sorted(events, key=lambda e: e[0])


class SummaryAccumulator:
    """Running statistics over replayed batches (a sink of arrays), turned into the summary dict."""

    def __init__(self, ctx: ReplayContext) -> None:
        self.ctx = ctx
        self.frames = 0
        self.t_first: int | None = None
        self.t_last: int | None = None
        self.max_ff_error = 0.0  # over the frames with |tau_id - tau_ff| <= _FF_TRACK_NM
        self._ff_large: list[tuple[np.ndarray, np.ndarray]] = []  # (t_ns, error) of the others
        self.sq: dict[str, float] = {}
        self.cnt: dict[str, int] = {}
        self.max: dict[str, float] = {}
        self.jumps: dict[str, int] = dict.fromkeys(JUMP_CLASSES, 0)
        self.max_jump_same_contacts: dict[str, float | None] = dict.fromkeys(_SAME_CONTACTS)
        self.underactuated = 0
        self.max_cond = 0.0
        # per residual (tau_residual, tau_model_residual, tau_internal) and joint: sum of squares, finite count
        self.residual_sq: dict[str, np.ndarray] = {}
        self.residual_n: dict[str, np.ndarray] = {}
        self.contact_frames: np.ndarray | None = None  # per foot: frames in contact (a robot's log)
        self.feasibility = _FeasibilityStats(ctx)
        self.estimator_s: dict[str, float] = {}
        self.t0 = time.perf_counter()

    def _acc(self, key: str, x: np.ndarray) -> None:
        x = np.asarray(x, dtype=float)
        good = x[np.isfinite(x)]
        self.sq[key] = self.sq.get(key, 0.0) + float(np.sum(good**2))
        self.cnt[key] = self.cnt.get(key, 0) + int(good.size)
        if good.size:
            self.max[key] = max(self.max.get(key, 0.0), float(np.max(np.abs(good))))

    def add(self, batch: FrameBatch, r: FrameResult) -> None:
        self.frames += r.n_frames
        if r.n_frames:
            self.t_first = int(r.t_ns[0]) if self.t_first is None else self.t_first
            self.t_last = int(r.t_ns[-1])
        if self.ctx.log.has_feedforward:
            self._add_feedforward(r)
        for source, err in r.force_error_N.items():
            self._acc(f"f_err_{source}", err)
        self._acc("Jv_norm_mps", r.Jv_norm_mps)
        self._acc("constraint_acc_mps2", r.constraint_acc_mps2)
        self.underactuated += int(r.underactuated.sum())
        finite = np.isfinite(r.cond_A)
        if np.any(finite):
            self.max_cond = max(self.max_cond, float(np.max(r.cond_A[finite])))
        if r.jumps is not None:
            self._add_jumps(r)
        if r.tau_residual_Nm is not None and r.tau_model_residual_Nm is not None:
            for key, res in (("tau_residual", r.tau_residual_Nm), ("tau_model_residual", r.tau_model_residual_Nm),
                             ("tau_internal", r.tau_residual_Nm - r.tau_model_residual_Nm)):
                ok = np.isfinite(res)
                self.residual_sq[key] = (np.where(ok, res, 0.0) ** 2).sum(axis=0) + self.residual_sq.get(key, 0.0)
                self.residual_n[key] = ok.sum(axis=0) + self.residual_n.get(key, 0)
        if batch.qdd is not None and batch.contact_active is not None:
            c = batch.contact_active.sum(axis=0)
            self.contact_frames = c if self.contact_frames is None else self.contact_frames + c
        if r.feasibility is not None:
            self.feasibility.add(r.t_ns, r.feasibility)
        for name, seconds in r.estimator_s.items():
            self.estimator_s[name] = self.estimator_s.get(name, 0.0) + seconds
        if "feasible_shift_N" in r.extras:
            self._acc("feasible_shift_N", r.extras["feasible_shift_N"])

    def _add_feedforward(self, r: FrameResult) -> None:
        """The largest ``|tau_id - tau_ff|`` so far; the frames above :data:`_FF_TRACK_NM` kept with their stamps
        (whether the controller left eq 15 there is known only at the end, from the log's episodes)."""
        err = np.nan_to_num(r.tau_ff_error_Nm, nan=0.0)
        large = err > _FF_TRACK_NM
        self.max_ff_error = max(self.max_ff_error, float(np.max(err[~large], initial=0.0)))
        if large.any():
            self._ff_large.append((r.t_ns[large], err[large]))

    def _add_jumps(self, r: FrameResult) -> None:
        assert r.jumps is not None
        classes = r.jumps.classes
        for cls in JUMP_CLASSES:
            self.jumps[cls] += int((classes == cls).sum())
        same = ~np.isin(classes, ["contact_switch", "rank_change"])
        for key, name in _SAME_CONTACTS.items():
            vals = getattr(r.jumps, name)[same]
            vals = vals[np.isfinite(vals)]
            if vals.size:
                old = self.max_jump_same_contacts[key]
                self.max_jump_same_contacts[key] = float(vals.max()) if old is None else max(old, float(vals.max()))

    def rms(self, key: str) -> float | None:
        c = self.cnt.get(key, 0)
        return math.sqrt(self.sq[key] / c) if c else None

    def _feedforward(self, end: ReplayEnd) -> tuple[float | None, dict[str, Any] | None]:
        """``tau_ff_max_error_Nm`` over the frames where the log's controller used eq 15, and the frames where it
        left eq 15 to stay within its limits (the log's ``id_limited`` episodes): their count and the largest
        ``|tau_id - tau_ff|`` there (how far the limits moved the feedforward from eq 15)."""
        if not self.ctx.log.has_feedforward:
            return None, None
        dt = self.ctx.log.control_dt_ns
        intervals = _limited_intervals(end.log_events, dt)
        worst, limited_max = self.max_ff_error, 0.0
        for t, err in self._ff_large:
            inside = np.zeros(t.shape, dtype=bool)
            for a, b in intervals:
                inside |= (t >= a) & (t < b)
            worst = max(worst, float(np.max(err[~inside], initial=0.0)))
            limited_max = max(limited_max, float(np.max(err[inside], initial=0.0)))
        last = self.t_last if self.t_last is not None else 0
        frames = sum(round((min(b, last + dt) - a) / dt) for a, b in intervals) if dt else None
        return worst, {"episodes": len(intervals), "frames": frames, "max_difference_Nm": limited_max}

    def summary(self, end: ReplayEnd) -> dict[str, Any]:
        """The summary dict (stable keys; see the README's Replay section)."""
        wall = time.perf_counter() - self.t0
        log, config = self.ctx.log, self.ctx.config
        done = self.frames and self.t_last is not None and self.t_first is not None
        duration = (self.t_last - self.t_first) * 1e-9 if done else 0.0  # type: ignore[operator]
        sources = selected_sources(config)
        est = sources[1] if len(sources) > 1 else sources[0]
        counts: dict[str, int] = {}
        for event in end.log_events:
            counts[event.kind] = counts.get(event.kind, 0) + 1
        ff_error, ff_limited = self._feedforward(end)
        return {
            "log": log.source, "robot": log.robot_name, "scenario": log.scenario, "controller": log.controller,
            "frames": self.frames,
            "duration_s": duration,
            "replay": {
                "contacts": config.contacts,
                "model_mass_scale": self.ctx.mass_scale,
                "weights": dict(config.weights) if config.weights is not None else "from log",
                "wall_s": wall,
                "frames_per_s": self.frames / wall if wall > 0 else None,
            },
            "tau_ff_max_error_Nm": ff_error,
            "tau_ff_limited": ff_limited,
            "force_estimator": est,
            "contact_force_error_rms_N": {**{src: self.rms(f"f_err_{src}") for src in sources},
                                          "est": self.rms(f"f_err_{est}")},
            "contact_force_error_max_N": {**{src: self.max.get(f"f_err_{src}") for src in sources},
                                          "est": self.max.get(f"f_err_{est}")},
            "estimator_us_per_frame": {src: 1e6 * t / self.frames for src, t in self.estimator_s.items()}
            if self.frames else {},
            "feasible": {"of": feasible_base(config), "shift_rms_N": self.rms("feasible_shift_N"),
                         "shift_max_N": self.max.get("feasible_shift_N")} if "feasible" in sources else None,
            "feasibility": self.feasibility.summary(end) if config.feasibility else None,
            "contact_velocity_rms_mps": self.rms("Jv_norm_mps"),
            "contact_velocity_max_mps": self.max.get("Jv_norm_mps"),
            "constraint_acc_rms_mps2": self.rms("constraint_acc_mps2"),
            "underactuated_frames": self.underactuated,
            "max_cond_A": self.max_cond,
            "jump_events": dict(self.jumps),
            "max_jump_same_contacts": dict(self.max_jump_same_contacts),
            "log_events": counts,
            "jump_event_list": [{"t_ns": t, "class": c, **d} for t, c, d in end.jump_events[:1000]],
            "feasibility_event_list": [{"t_ns": t, "kind": k, **d} for t, k, d in end.feasibility_events[:1000]],
            "log_damage": list(end.damage),  # the LogDamageWarnings: what of the log was lost
            **self._robot_log_keys(),
        }

    def _robot_log_keys(self) -> dict[str, Any]:
        """A robot's log only: per joint the RMS of ``tau - tau_id`` (``tau_residual_rms_Nm``), of its model
        residual (``tau_model_residual_rms_Nm``, :func:`~.steps.torque_residuals`) and of the rest, the internal-force
        part (``tau_internal_rms_Nm``); the frames each foot touched."""
        out: dict[str, Any] = {}
        for key, sq in self.residual_sq.items():
            rms = np.sqrt(sq / np.maximum(self.residual_n[key], 1))
            out[f"{key}_rms_Nm"] = dict(zip(self.ctx.log.joint_names, rms.tolist(), strict=True))
        if self.contact_frames is not None:
            out["contact_frames"] = dict(zip(self.ctx.log.contact_names, self.contact_frames.tolist(), strict=True))
        return out


class _FeasibilityStats:
    """Per check: frames violated, and the worst value (smallest margin, largest limit ratio) with where and
    when."""

    def __init__(self, ctx: ReplayContext) -> None:
        self.ctx = ctx
        self.frames: dict[str, int] = {}
        self.checked: dict[str, int] = {}
        self.worst: dict[str, tuple[float, int, str]] = {}

    def add(self, t_ns: np.ndarray, f: Feasibility) -> None:
        for key, bad in f.violated.items():
            values, where, names, larger = check_values(self.ctx, f, key)
            sign = 1.0 if larger else -1.0
            finite = np.isfinite(values)
            self.frames[key] = self.frames.get(key, 0) + int(bad.sum())
            self.checked[key] = self.checked.get(key, 0) + int(finite.sum())
            if not finite.any():
                continue
            i = int(np.argmax(np.where(finite, sign * values, -np.inf)))
            old = self.worst.get(key)
            if old is None or sign * values[i] > sign * old[0]:
                self.worst[key] = (float(values[i]), int(t_ns[i]), names[int(where[i])])

    def summary(self, end: ReplayEnd) -> dict[str, Any]:
        episodes: dict[str, int] = {}
        for _, kind, detail in end.feasibility_events:
            key = kind.removeprefix("infeasible:") + (f":{detail['source']}" if "source" in detail else "")
            episodes[key] = episodes.get(key, 0) + 1
        checks: dict[str, Any] = {}
        for key, frames in self.frames.items():
            check = key.split(":", 1)[0]
            value, t, where = self.worst.get(key, (None, None, None))
            unit = {"unilateral": "N", "cone": "N", "cop": "m"}.get(check, "ratio")
            worst = f"worst_margin_{unit}" if unit != "ratio" else "worst_ratio"
            checks[key] = {"frames_violated": frames, "frames_checked": self.checked.get(key, 0),
                           "episodes": episodes.get(key, 0), worst: value,
                           "worst_t_ns": t, "joint" if check in LIMIT_CHECKS else "foot": where}
        mu = self.ctx.mu
        tol = self.ctx.tolerances
        return {
            "sources": list(checked_sources(self.ctx)),
            "mu": mu,
            "mu_from": "--mu" if self.ctx.config.mu is not None else (self.ctx.profile.source if mu is not None
                                                                       else None),
            "cone_checked": mu is not None,
            "tolerances": {"force_N": tol.force_N, "cop_m": tol.cop_m, "min_load_N": tol.min_load_N,
                           "limit_ratio": tol.limit_ratio},
            "checks": checks,
        }


def json_default(x: Any) -> Any:
    """``json.dumps(default=...)`` for numpy scalars."""
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"not JSON serializable: {type(x).__name__}")


def _num(x: Any, fmt: str = ".3g") -> str:
    return "n/a" if x is None else format(x, fmt)


def format_summary(s: Mapping[str, Any]) -> str:
    """The short human-readable summary ``fbid replay`` prints."""
    lines = [
        f"{s['log']}: {s['robot']} / {s['scenario']} / {s['controller']}: {s['frames']} frames, "
        f"{s['duration_s']:.2f} s, replayed at {_num(s['replay']['frames_per_s'], '.0f')} frames/s",
    ]
    if s["tau_ff_max_error_Nm"] is not None:
        lines.append(f"  feedforward reproduced: max |tau_id - tau_ff| = {s['tau_ff_max_error_Nm']:.2e} N m")
    err = {k: v for k, v in s["contact_force_error_rms_N"].items() if k != "est"}
    lines.append(f"  force estimate (est): {s.get('force_estimator')}; time per frame (us): "
                 + "  ".join(f"{k} {v:.0f}" for k, v in (s.get("estimator_us_per_frame") or {}).items()))
    if any(v is not None for v in err.values()):
        lines.append("  contact force error vs ground truth, per-foot RMS (N): "
                     + "  ".join(f"{k} {_num(v)}" for k, v in err.items()))
    feas = s.get("feasibility")
    if feas:
        bad = {k: c["frames_violated"] for k, c in feas["checks"].items() if c["frames_violated"]}
        cone = "" if feas["cone_checked"] else " (no friction coefficient: cone not checked)"
        lines.append("  feasibility, frames violating: " + (", ".join(f"{k} {v}" for k, v in bad.items()) or "none")
                     + cone)
    lines.append(f"  contacts: |J_C v| rms {_num(s['contact_velocity_rms_mps'])} m/s, "
                 f"|J_C qdd_des + Jdot v| rms {_num(s['constraint_acc_rms_mps2'])} m/s^2")
    lines.append(f"  numerics: max cond(S_u Q^T S^T) {_num(s['max_cond_A'])}, "
                 f"underactuated frames {s['underactuated_frames']}")
    j = s["jump_events"]
    mj = s["max_jump_same_contacts"]
    lines.append(f"  jumps: contact_switch {j['contact_switch']}, rank_change {j['rank_change']}, "
                 f"q_only {j['q_only']} (harmless), unexplained {j['unexplained']}; with unchanged contacts "
                 f"max jump raw Q {_num(mj['Q_raw'], '.2g')}, canonical Q {_num(mj['Q_canonical'], '.2g')}, "
                 f"P {_num(mj['P'], '.2g')}, tau {_num(mj['tau_Nm'], '.2g')} N m")
    for key, what in (("tau_residual_rms_Nm", "measured - ID torque"),
                      ("tau_model_residual_rms_Nm", "of it, inconsistent with the dynamics (model error)")):
        if s.get(key):
            worst = sorted(s[key].items(), key=lambda kv: -kv[1])[:3]
            lines.append(f"  {what}, RMS (N m), largest: " + ", ".join(f"{j} {v:.3g}" for j, v in worst))
    rl = s.get("robot_log")
    if rl:
        base = rl["base"]
        contacts = ", ".join(f"{f} {src}" for f, src in rl["contacts"].items())
        lines.append(f"  robot log ({rl['format']}): base orientation from the {base['orientation']}, velocity from "
                     f"the {base['linear_velocity']}, acceleration from the {base.get('linear_acceleration', 'n/a')}; "
                     f"contacts: {contacts}")
        if rl["locked_joints"]:
            lines.append(f"  locked joints (not in the log): {', '.join(rl['locked_joints'])}")
    if s.get("log_damage"):
        lines.append(f"  log damaged: {len(s['log_damage'])} problem(s), the intact part was replayed (see the "
                     "warnings above and 'log_damage' in the summary)")
    if s["log_events"]:
        lines.append("  log events: " + ", ".join(f"{k} {v}" for k, v in sorted(s["log_events"].items())))
    return "\n".join(lines)
