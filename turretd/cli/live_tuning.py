"""``identify`` and ``tune`` against a running daemon: the excitations run in its loop (the
``excite`` verb, :mod:`turretd.daemon.exciting`) on an enabled axis; the fit and the design
run here, with the same code as ``--offline`` (:mod:`turretd.analysis.identify`,
:mod:`turretd.analysis.tune`). Gains reach the daemon only through ``tune --apply``: the
axis disabled (``gains`` changes only an idle axis), the design sent, the axis enabled
again, then a step measured with it."""

from __future__ import annotations

import click
import msgspec
import numpy as np

from ..analysis import identify as I
from ..config.schema import HilConfig, TurretConfig
from ..daemon.commands import STEP_LAG_MAX_S
from ..errors import TurretdError

RESONANCE_SEED = 2   # the resonance search's phases (offline: run_resonance's default)


def daemon_turret(c) -> TurretConfig:
    """The turret configuration the daemon runs: its file's (the ``config`` verb) with the gains
    it runs now (``status``: a ``gains`` or an earlier ``tune --apply`` changes the position law
    and the rate loop, not the file)."""
    r = c.request("config")
    if not r.get("ok"):
        raise TurretdError(f"config: {r.get('reason')}")
    try:
        turret = msgspec.convert(r["config"], HilConfig).turret
    except msgspec.ValidationError as err:
        raise TurretdError(f"the daemon's configuration does not decode here (another version?): {err}") from None
    st = c.request("status")
    if not st.get("ok"):
        raise TurretdError(f"status: {st.get('reason')}")
    axes = dict(turret.axes)
    for name, a in st.get("axes", {}).items():
        if name not in axes or a.get("structure") != "cascade" or not a.get("rate_loop"):
            continue
        cfg = axes[name]
        rl = a["rate_loop"]
        rate = msgspec.structs.replace(cfg.control.rate, bandwidth_hz=rl["bandwidth_hz"],
                                       kp_a_per_rad_s=rl["kp_a_per_rad_s"], ki_a_per_rad=rl["ki_a_per_rad"],
                                       notch_hz=rl["notch_hz"], notch_width_hz=rl["notch_width_hz"],
                                       notch_depth_db=rl["notch_depth_db"] or cfg.control.rate.notch_depth_db)
        cascade = msgspec.structs.replace(cfg.control.cascade, kp=a["kp"], ki=a["ki"])
        axes[name] = msgspec.structs.replace(cfg, control=msgspec.structs.replace(cfg.control, rate=rate,
                                                                                 cascade=cascade))
    return msgspec.structs.replace(turret, axes=axes)


def _excite(c, request: dict, show: bool) -> dict:
    from .client import _with_progress
    duration = request["duration_s"]
    r = _with_progress(lambda: c.request("excite", request, timeout=duration + STEP_LAG_MAX_S + 10.0),
                       f"{request['kind']} excitation of {request['axis']}", duration, show)
    if not r.get("ok"):
        raise click.ClickException(f"excite refused: {r.get('reason')}")
    return r


def _record(r: dict, plan) -> I.ExcitationRecord:
    tr = r["trace"]
    if r["cycles"] != plan.cycles or len(tr["t_s"]) != plan.cycles:
        raise TurretdError(f"the daemon ran {r['cycles']} cycles and sent {len(tr['t_s'])}; the plan here has "
                           f"{plan.cycles} (a daemon of another version?)")
    return I.ExcitationRecord(np.asarray(tr["position_rad"]), np.asarray(tr["rate_rad_s"]), np.asarray(tr["command"]))


def live_identify(c, axis: str, spec: I.IdentifySpec, show: bool) -> tuple[I.IdentifyResult, TurretConfig]:
    """The resonance search (unless ``spec.resonance_s`` is 0), then the sweep, on the daemon's
    axis from where it is; fitted here against the daemon's configuration. Then the axis is
    moved back to where it was."""
    cfg = daemon_turret(c)
    if axis not in cfg.axes:
        raise click.BadParameter(f"turret {cfg.name!r} has no axis {axis!r}; it has {', '.join(cfg.axes)}",
                                 param_hint="--axis")
    st = c.request("status")
    start = st.get("axes", {}).get(axis, {}).get("position_rad") if st.get("ok") else None
    result = _identify(c, cfg, axis, spec, show)
    if start is not None:
        move_back(c, axis, start)
    return result, cfg


def move_back(c, axis: str, position: float) -> None:
    from .client import _wait_settled
    _ok(c.request("move", {"axis": axis, "position_rad": position}), "the move back")
    _ok(_wait_settled(c, axis, 60.0, True), "the move back")


def _identify(c, cfg: TurretConfig, axis: str, spec: I.IdentifySpec, show: bool) -> I.IdentifyResult:
    resonance = None
    if spec.resonance_s:
        r = _excite(c, {"axis": axis, "kind": "resonance", "duration_s": spec.resonance_s,
                        "current_a": spec.resonance_current_a, "seed": RESONANCE_SEED}, show)
        plan = I.resonance_plan(cfg, axis, r["start_rad"], spec.resonance_s, spec.resonance_current_a,
                                RESONANCE_SEED, r["direction"])
        resonance = I.fit_resonance(cfg, axis, plan, _record(r, plan))
        from .client import _wait_settled   # the search ends moving: the sweep starts from rest
        _ok(_wait_settled(c, axis, 30.0, True), "settling after the resonance search")
        if resonance.resonance_hz is not None and cfg.axes[axis].control.rate.notch_hz is None and show:
            click.echo(f"a resonance at {resonance.resonance_hz:.1f} Hz and no notch on the rate loop: the sweep "
                       f"runs without one (offline it gets one); if it rings, the envelope or overspeed aborts it",
                       err=True)
    r = _excite(c, {"axis": axis, "kind": "identify", "duration_s": spec.duration_s,
                    "sweep_rate_rad_s": spec.sweep_rate_rad_s, "sweep_hz": spec.sweep_hz,
                    "multisine_rate_rad_s": spec.multisine_rad_s, "seed": spec.seed}, show)
    plan = I.sweep_plan(cfg, spec, r["start_rad"], r["direction"])
    return I.fit_identify(cfg, spec, plan, _record(r, plan), resonance)


def gains_request(axis: str, t) -> dict:
    """The ``gains`` request of a design (:class:`~turretd.analysis.tune.Tuning`)."""
    req = {"axis": axis, "kp": t.kp, "ki": t.ki}
    if not t.rate_kept:   # the design's gains (from the identified inertia), and the bandwidth they give
        req.update(rate_bandwidth_hz=t.rate_bandwidth_hz, rate_kp_a_per_rad_s=t.rate_kp, rate_ki_a_per_rad=t.rate_ki)
    if t.notch is not None:
        req.update(notch_hz=t.notch[0], notch_width_hz=t.notch[1], notch_depth_db=t.notch[2])
    return req


def _ok(r: dict, what: str) -> dict:
    if not r.get("ok"):
        raise click.ClickException(f"{what} refused: {r.get('reason')}")
    return r


def apply(c, axis: str, t) -> dict:
    """Disable the axis, send the design, enable it again: the ``gains`` reply."""
    _ok(c.request("disable", {"axis": axis}), "disable")
    g = c.request("gains", gains_request(axis, t))
    _ok(c.request("enable", {"axis": axis}), "enable")   # enabled again, the design taken or not
    return _ok(g, "gains")


def live_step(c, axis: str, amplitude: float, duration: float, band_rad: float, show: bool) -> dict:
    """A step of the daemon's axis with the gains it runs, then a move back to where it was:
    the metrics of ``measured_step``."""
    from .client import _with_progress
    r = _with_progress(lambda: c.request("step", {"axis": axis, "amplitude_rad": amplitude, "duration_s": duration,
                                                  "settling_band": band_rad / abs(amplitude)},
                                         timeout=duration + STEP_LAG_MAX_S + 10.0),
                       f"stepping {axis} by {amplitude:g} rad", duration, show)
    _ok(r, "step")
    move_back(c, axis, r["from_rad"])
    over = r.get("overshoot_pct")
    sse = r.get("steady_state_error")
    return {"settling_time_s": r.get("settling_time_s"),
            "overshoot_rad": None if over is None else over / 100 * abs(amplitude),
            "rms_effort_increment_a": r.get("rms_effort_increment"),
            "end_error_rad": None if sse is None else abs(sse)}
