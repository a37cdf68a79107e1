"""Loading configuration files, with errors that name the key path.

Presets live in the repository's ``configs/`` directory (or ``$TURRETD_CONFIG_DIR``):
``configs/motors/<name>.toml`` and ``configs/turrets/<name>.toml``. An axis may name its
motor (``motor = "A"``) or give it inline.
"""

from __future__ import annotations

import math
import os
import re
import tomllib
from pathlib import Path

import msgspec

from ..errors import ConfigError
from .schema import LOOPBACK_HOSTS, UNIT_DEVICE_KINDS, InsConfig, MotorConfig, TurretConfig

_PATH = re.compile(r"at `\$(.*)`")


def config_dir() -> Path:
    """Directory holding the presets."""
    env = os.environ.get("TURRETD_CONFIG_DIR")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2] / "configs"


def available_presets(kind: str) -> list[str]:
    """Names of the presets of one kind (``"motors"``, ``"turrets"``, ``"paper"``)."""
    d = config_dir() / kind
    return sorted(p.stem for p in d.glob("*.toml")) if d.is_dir() else []


def _key_path(message: str) -> tuple[str, str]:
    m = _PATH.search(message)
    if not m:
        return "(root)", message
    path = m.group(1).lstrip(".")
    path = re.sub(r"\[\"([^\]\"]+)\"\]", r".\1", path).lstrip(".") or "(root)"  # keys dotted, [n] kept
    reason = message[: m.start()].rstrip(" -")
    return path, reason


_TOKEN = re.compile(r"\.([^.\[]+)|\[(\d+)\]")


def _name_entries(obj: object, type_: type, message: str) -> str:
    """``message`` with each ``[...]`` (a dictionary entry the validator does not name) replaced
    by ``.<key>`` of the entry that fails: validating it alone gives the same error."""
    import copy
    while "[...]" in message:
        head, _, tail = message.partition("[...]")
        m = _PATH.search(head + "`")
        if not m:
            return message
        node, trial = obj, copy.deepcopy(obj)
        tnode = trial
        for name, index in _TOKEN.findall(m.group(1)):
            key = int(index) if index else name
            try:
                node, tnode = node[key], tnode[key]
            except (KeyError, IndexError, TypeError):
                return message
        if not isinstance(node, dict):
            return message
        for key, value in node.items():
            tnode.clear()
            tnode[key] = copy.deepcopy(value)
            try:
                msgspec.convert(trial, type=type_)
            except msgspec.ValidationError as err:
                if str(err) == message:
                    message = f"{head}.{key}{tail}"
                    break
        else:
            return message
    return message


def convert(obj: object, type_: type, source: str | None, prefix: str = ""):
    """Validate plain data ``obj`` as ``type_``; raise ConfigError naming the key path,
    dictionary entries (``axes.az``, ``serial.gyro_line``) by their key."""
    try:
        return msgspec.convert(obj, type=type_)
    except msgspec.ValidationError as err:
        path, reason = _key_path(_name_entries(obj, type_, str(err)))
        full = f"{prefix}.{path}" if prefix and path != "(root)" else (prefix or path)
        raise ConfigError(full, reason, source) from err


def parse_toml(data: bytes, source: str) -> dict:
    """TOML ``data`` as plain data; ConfigError ``(file)`` if it is not TOML."""
    try:
        return tomllib.loads(data.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ConfigError("(file)", f"not valid TOML: {err}", source) from err


def decode(data: bytes, type_: type, source: str):
    """Decode TOML ``data`` into ``type_``; raise ConfigError naming the key path."""
    return convert(parse_toml(data, source), type_, source)


def _read(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as err:
        raise ConfigError("(file)", f"cannot read: {err.strerror}", str(path)) from err


def load_motor(name: str, key_path: str = "motor", source: str | None = None) -> MotorConfig:
    """The motor preset ``configs/motors/<name>.toml``."""
    path = config_dir() / "motors" / f"{name}.toml"
    if not path.is_file():
        raise ConfigError(key_path, f"unknown motor preset {name!r}; available: "
                                    f"{', '.join(available_presets('motors')) or 'none'}", source)
    return decode(_read(path), MotorConfig, str(path))


def physics_rate_for(physics_rate_hz: float, period_s: float) -> float:
    """The physics rate kept when the period changes: the nearest whole number of
    integration steps per period (at least one) at about ``physics_rate_hz``."""
    return max(1, round(physics_rate_hz * period_s)) / period_s


def with_period(cfg: TurretConfig, period_s: float) -> TurretConfig:
    """``cfg`` at control period ``period_s``, its physics rate by :func:`physics_rate_for`.
    The one place a turret's period is derived (HIL: from ``loop.rate_hz``; ``--period``)."""
    if abs(cfg.period_s - period_s) <= 1e-12:
        return cfg
    return msgspec.structs.replace(cfg, period_s=period_s,
                                   physics_rate_hz=physics_rate_for(cfg.physics_rate_hz, period_s))


def _resolve(cfg: TurretConfig, source: str) -> TurretConfig:
    if not cfg.axes:
        raise ConfigError("axes", "a turret needs at least one axis", source)
    axes = {}
    for name, axis in cfg.axes.items():
        if isinstance(axis.motor, str):
            axis = msgspec.structs.replace(axis, motor=load_motor(axis.motor, f"axes.{name}.motor", source))
        axes[name] = axis
    steps = cfg.physics_rate_hz * cfg.period_s
    if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
        raise ConfigError("physics_rate_hz", f"must be a whole multiple of the control rate "
                                             f"1/period_s = {1 / cfg.period_s:g} Hz", source)
    for name, axis in axes.items():
        lim = axis.limits
        if (lim.position_min_rad is not None and lim.position_max_rad is not None
                and lim.position_min_rad >= lim.position_max_rad):
            raise ConfigError(f"axes.{name}.limits.position_min_rad",
                              f"{lim.position_min_rad} is not below position_max_rad {lim.position_max_rad}", source)
        if lim.continuous and (lim.position_min_rad is not None or lim.position_max_rad is not None):
            raise ConfigError(f"axes.{name}.limits.continuous",
                              "a continuous axis has no position limits: remove position_min_rad/"
                              "position_max_rad, or set continuous = false for a cable-wrapped axis", source)
        if lim.continuous and axis.kind != "azimuth":
            raise ConfigError(f"axes.{name}.limits.continuous", "only an azimuth axis can turn without end",
                              source)
        if axis.kind == "elevation":  # one turn at most: an elevation axis cannot pass itself
            for key in ("position_min_rad", "position_max_rad"):
                v = getattr(lim, key)
                if v is not None and abs(v) > math.pi:
                    raise ConfigError(f"axes.{name}.limits.{key}", f"{v} rad is beyond ±π: an elevation "
                                                                   f"axis's limits are within one turn", source)
        if (lim.bus_voltage_min_v is not None and lim.bus_voltage_max_v is not None
                and lim.bus_voltage_min_v >= lim.bus_voltage_max_v):
            raise ConfigError(f"axes.{name}.limits.bus_voltage_min_v",
                              f"{lim.bus_voltage_min_v} is not below bus_voltage_max_v {lim.bus_voltage_max_v}",
                              source)
        if lim.rate_max_rad_s is not None and lim.overspeed_rad_s is not None \
                and lim.overspeed_rad_s <= lim.rate_max_rad_s:
            raise ConfigError(f"axes.{name}.limits.overspeed_rad_s",
                              f"{lim.overspeed_rad_s} must exceed rate_max_rad_s {lim.rate_max_rad_s}", source)
        r = axis.control.rate
        if r.notch_hz is not None:
            if r.notch_hz >= 0.5 / cfg.period_s:
                raise ConfigError(f"axes.{name}.control.rate.notch_hz", f"{r.notch_hz} Hz is not below the "
                                  f"loop's Nyquist frequency {0.5 / cfg.period_s:g} Hz", source)
            if r.notch_width_hz is not None and r.notch_width_hz >= 2 * r.notch_hz:
                raise ConfigError(f"axes.{name}.control.rate.notch_width_hz", f"{r.notch_width_hz} Hz is not "
                                  f"below twice the notch's centre ({2 * r.notch_hz:g} Hz)", source)
        if r.notch_hz is None and r.notch_width_hz is not None:
            raise ConfigError(f"axes.{name}.control.rate.notch_width_hz", "a width without notch_hz: set the "
                              "notch's centre too", source)
        ia = axis.control.inertia_adaptation
        if ia.enabled:
            if ia.filter_hz >= 0.25 / cfg.period_s:
                raise ConfigError(f"axes.{name}.control.inertia_adaptation.filter_hz", f"{ia.filter_hz} Hz is not "
                                  f"below a quarter of the loop rate ({0.25 / cfg.period_s:g} Hz)", source)
            if axis.control.structure != "cascade" or axis.control.controller not in ("pid", "kalman-pi"):
                raise ConfigError(f"axes.{name}.control.inertia_adaptation.enabled", "the inertia adaptation runs "
                                  "on the cascade structure with the pid or kalman-pi law, not "
                                  f"{axis.control.structure}/{axis.control.controller}", source)
        m = axis.mechanics
        if m.stiffness_n_m_rad is None:
            for key in ("shaft_damping_n_m_s_rad", "backlash_rad", "stribeck_n_m"):
                if getattr(m, key):
                    raise ConfigError(f"axes.{name}.mechanics.{key}", "needs stiffness_n_m_rad: the rigid "
                                      "axis has no compliance to put it in", source)
        elif m.load_inertia_kg_m2 <= 0:
            raise ConfigError(f"axes.{name}.mechanics.stiffness_n_m_rad", "a two-mass axis needs a load "
                              "inertia (load_inertia_kg_m2 > 0) beyond the compliance", source)
        a = axis.control.adaptive
        if a.kp_min_ratio > a.kp_max_ratio:
            raise ConfigError(f"axes.{name}.control.adaptive.kp_min_ratio",
                              f"{a.kp_min_ratio} exceeds kp_max_ratio {a.kp_max_ratio}", source)
    if cfg.tracking.coast_after_s > cfg.tracking.max_coast_s:
        raise ConfigError("tracking.coast_after_s", f"{cfg.tracking.coast_after_s} exceeds max_coast_s "
                                                    f"{cfg.tracking.max_coast_s}", source)
    _check_los(cfg, source)
    return msgspec.structs.replace(cfg, axes=axes)


def _check_los(cfg: TurretConfig, source: str) -> None:
    """The LOS estimate's settings against the INS's rate and the loop's period: each pull is
    at most the whole disagreement (crossover × interval ≤ 1), and the crossover for samples
    without rates belongs to the deck_now path, which needs one."""
    los, ins_hz = cfg.los, (cfg.ins or InsConfig()).rate_hz
    if los.deck_rates_pull_hz is not None and los.deck_rates_pull_hz >= ins_hz / 10:
        raise ConfigError("los.deck_rates_pull_hz", f"{los.deck_rates_pull_hz:g} Hz is not below a tenth "
                                                    f"of the INS's rate ({ins_hz:g} Hz)", source)
    if los.slow_path == "deck_now":
        if los.crossover_without_rates_rad_s is None:
            raise ConfigError("los.crossover_without_rates_rad_s", "needed with slow_path = deck_now: the "
                              "crossover of the ins path an INS sample without rates (NMEA 0183) takes", source)
        pulls = (("crossover_rad_s", los.crossover_rad_s, cfg.period_s, "control period"),
                 ("crossover_without_rates_rad_s", los.crossover_without_rates_rad_s, 1.0 / ins_hz, "INS interval"))
    else:
        if los.crossover_without_rates_rad_s is not None:
            raise ConfigError("los.crossover_without_rates_rad_s", "only with slow_path = deck_now (the ins "
                              "path takes every sample at crossover_rad_s)", source)
        pulls = (("crossover_rad_s", los.crossover_rad_s, 1.0 / ins_hz, "INS interval"),)
    for key, k, interval, what in pulls:
        if k * interval > 1.0:
            raise ConfigError(f"los.{key}", f"{k:g} rad/s × the {what} ({interval:g} s) is above 1: each "
                                            f"pull would be more than the whole disagreement", source)


def turret_from_data(raw: dict, source: str) -> TurretConfig:
    """A turret configuration from plain data (a parsed file, overrides applied), checked
    like a file and motors resolved."""
    return _resolve(convert(raw, TurretConfig, source), source)


def load_turret_file(path: str | Path) -> TurretConfig:
    """A turret configuration from a TOML file, motors resolved."""
    path = Path(path)
    return turret_from_data(parse_toml(_read(path), str(path)), str(path))


def turret_path(value: str, base: Path) -> Path:
    """The file a HIL configuration's ``turret = "..."`` names: a preset's, or a ``.toml``
    path relative to the HIL file (``base``: its directory)."""
    p = Path(value)
    if value.endswith(".toml"):
        return p if p.is_absolute() else base / p
    if p.exists():
        return p
    path = config_dir() / "turrets" / f"{value}.toml"
    if not path.is_file():
        raise ConfigError("turret", f"unknown turret preset {value!r}; available: "
                                    f"{', '.join(available_presets('turrets')) or 'none'}")
    return path


def load_turret(name_or_path: str) -> TurretConfig:
    """A turret preset by name (``geared-50kg``) or a path to a TOML file."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return load_turret_file(p)
    path = config_dir() / "turrets" / f"{name_or_path}.toml"
    if not path.is_file():
        raise ConfigError("turret", f"unknown turret preset {name_or_path!r}; available: "
                                    f"{', '.join(available_presets('turrets')) or 'none'}")
    return load_turret_file(path)


def endpoint_host(endpoint: str) -> str:
    """The host of a Zenoh endpoint (``tcp/127.0.0.1:7447``, ``tls/[::1]:7447``)."""
    return endpoint.split("/", 1)[-1].rsplit(":", 1)[0].strip("[]")


def is_loopback(host: str | None) -> bool:
    """``host`` names this machine only (127.0.0.1, ::1, localhost)."""
    return host in LOOPBACK_HOSTS


def check_loopback(cfg, source: str | None) -> None:
    """Every address a HIL/daemon configuration serves on or reaches is loopback, unless
    ``allow_non_loopback``: the simulator's hub and injection endpoint, its serial ends, the
    daemon's remote CAN channel, its Zenoh endpoints. The one place this is checked."""
    from urllib.parse import urlparse
    fox = cfg.foxglove.listen
    if fox is not None:
        host, sep, port = fox.rpartition(":")
        if not sep or not port.isdigit() or not 0 < int(port) < 65536:
            raise ConfigError("foxglove.listen", f"{fox!r}: expected host:port", source)
        if not (cfg.allow_non_loopback or cfg.foxglove.allow_non_loopback) and not is_loopback(host.strip("[]")):
            raise ConfigError("foxglove.listen", f"{host!r} is not a loopback address; set "
                                                 f"foxglove.allow_non_loopback = true to serve beyond this machine",
                              source)
    if cfg.allow_non_loopback:
        return
    hint = "set allow_non_loopback = true to serve beyond this machine"
    if cfg.sim.inject_listen is not None and not is_loopback(cfg.sim.inject_listen.host):
        raise ConfigError("sim.inject_listen.host", f"{cfg.sim.inject_listen.host!r} is not a loopback address; "
                                                    f"{hint}", source)
    if cfg.sim.hub is not None and not is_loopback(cfg.sim.hub.host):
        raise ConfigError("sim.hub.host", f"{cfg.sim.hub.host!r} is not a loopback address; {hint}", source)
    for name, link in cfg.serial.items():
        if link.sim_listen is not None and not is_loopback(link.sim_listen.host):
            raise ConfigError(f"serial.{name}.sim_listen.host", f"{link.sim_listen.host!r} is not a loopback "
                                                                f"address; {hint}", source)
    if cfg.bus.interface == "remote" and not is_loopback(urlparse(cfg.bus.channel).hostname):
        raise ConfigError("bus.channel", f"{cfg.bus.channel!r} is not a loopback URL; "
                                         f"set allow_non_loopback = true to reach another machine", source)
    for key in ("listen", "connect"):
        for ep in getattr(cfg.zenoh, key):
            host = endpoint_host(ep)
            if not is_loopback(host):
                raise ConfigError(f"zenoh.{key}", f"{ep!r} is not a loopback endpoint; set allow_non_loopback = true "
                                                  f"(and see the access-control set-up) to serve beyond this machine",
                                  source)


def _expander(base: Path):
    """Key paths into a preset named by a string (``turret.axes.az.limits.rate_max_rad_s``
    with ``turret = "geared-50kg"``) open it: the preset's table takes the string's place."""
    def expand(parts: tuple[str, ...], value: str) -> dict | None:
        if parts == ("turret",):
            path = turret_path(value, base)
            return parse_toml(_read(path), str(path))
        if len(parts) == 4 and parts[:2] == ("turret", "axes") and parts[3] == "motor":
            path = config_dir() / "motors" / f"{value}.toml"
            return parse_toml(_read(path), str(path)) if path.is_file() else None
        return None
    return expand


def load_hil(path: str | Path, environ: dict | None = None, overrides=()):
    """A HIL/daemon configuration file: turret resolved, moves checked against its axes.

    Precedence: ``overrides`` (the command line's, :class:`~.overrides.Override` key paths)
    > environment (``TURRETD__SECTION__KEY``, see :func:`~.overrides.env_overrides`) > file
    > defaults. Every one is a key path into the file's data, validated with it.
    """
    from .overrides import apply, env_override_list, origins
    path = Path(path)
    raw = parse_toml(_read(path), str(path))
    given = env_override_list(environ) + list(overrides)
    explicit_period = (isinstance(raw.get("turret"), dict) and "period_s" in raw["turret"]) or any(
        o.key == "turret.period_s" for o in given)
    src = f"{path}{origins(given)}"
    apply(raw, given, src, _expander(path.parent))
    return hil_from_data(raw, path.parent, src, given, explicit_period)


def hil_from_data(raw: dict, base: Path, src: str, given=(), explicit_period: bool = False):
    """A HIL/daemon configuration from plain data (a parsed file, overrides applied):
    validated, the turret loaded and at the loop's period, every cross-reference checked.
    An error on a key an override set names that override."""
    from .overrides import naming_origin
    with naming_origin(given):
        return _hil_from_data(raw, base, src, explicit_period)


def _hil_from_data(raw_dict: dict, base: Path, src: str, explicit_period: bool):
    from .schema import HilConfig
    raw = convert(raw_dict, HilConfig, src)
    if isinstance(raw.turret, str):
        turret = load_turret_file(turret_path(raw.turret, base))
    else:
        try:
            turret = _resolve(raw.turret, src)
        except ConfigError as err:  # its key paths are under turret. in this file
            raise ConfigError(f"turret.{err.key_path}", err.reason, err.source) from err
    # The turret's period is the loop's: the simulator ticks once per loop cycle, lock-step
    # and real time alike. A preset's period_s is replaced (the derivation rule, stated in
    # TurretConfig.period_s); one written beside loop.rate_hz must agree with it.
    period = 1.0 / raw.loop.rate_hz
    if explicit_period and abs(turret.period_s - period) > 1e-12:
        raise ConfigError("turret.period_s", f"{turret.period_s:g} s contradicts loop.rate_hz {raw.loop.rate_hz:g} Hz: "
                                             f"in a HIL/daemon set-up the turret's period is the loop's, "
                                             f"{period:g} s; remove period_s or make the two agree", src)
    turret = with_period(turret, period)
    for k, move in enumerate(raw.profile.moves):
        if move.axis not in turret.axes:
            raise ConfigError(f"profile.moves[{k}].axis", f"{move.axis!r} is not an axis of turret "
                                                           f"{turret.name!r} ({', '.join(turret.axes)})", src)
        if move.t_s > raw.profile.duration_s:
            raise ConfigError(f"profile.moves[{k}].t_s", f"{move.t_s} s is after the end of the "
                                                          f"profile ({raw.profile.duration_s} s)", src)
    for key, link in raw.device_links.items():
        if link not in raw.serial:
            raise ConfigError(f"device_links.{key}", f"no serial link {link!r}; defined: "
                                                     f"{', '.join(raw.serial) or 'none'}", src)
        protocol = raw.serial[link].protocol
        if key == "ins":
            if turret.ins is None:
                raise ConfigError("device_links.ins", f"turret {turret.name!r} has no [ins] table", src)
            if protocol != "nmea0183":
                raise ConfigError("device_links.ins", f"the INS on a serial line speaks NMEA 0183: serial.{link}."
                                                      f"protocol must be \"nmea0183\", not {protocol!r}", src)
            continue
        axis, _, device = key.partition(".")
        if axis not in turret.axes or device not in ("encoder", "gyro"):
            raise ConfigError(f"device_links.{key}", "expected ins, or <axis>.encoder or <axis>.gyro with an axis "
                                                     f"of turret {turret.name!r} ({', '.join(turret.axes)})", src)
        if protocol != "framed":
            raise ConfigError(f"device_links.{key}", f"serial.{link} carries {protocol}: an axis's {device} "
                                                     f"needs a framed line", src)
    for k, inj in enumerate(raw.sim.faults):
        if inj.device in UNIT_DEVICE_KINDS and inj.kind not in UNIT_DEVICE_KINDS[inj.device]:
            raise ConfigError(f"sim.faults[{k}].kind", f"{inj.kind!r} does not apply to the {inj.device}; it "
                                                      f"takes {', '.join(UNIT_DEVICE_KINDS[inj.device])}", src)
        if inj.axis is not None and inj.axis not in turret.axes:
            raise ConfigError(f"sim.faults[{k}].axis", f"{inj.axis!r} is not an axis of turret {turret.name!r} "
                                                      f"({', '.join(turret.axes)})", src)
    if raw.sim.ins and turret.ins is None:
        raise ConfigError("sim.ins", f"turret {turret.name!r} has no [ins] table: there is no INS to play", src)
    if raw.sim.target != "none" and raw.sim.tracker.rate_hz > raw.loop.rate_hz:
        raise ConfigError("sim.tracker.rate_hz", f"{raw.sim.tracker.rate_hz:g} Hz is above loop.rate_hz "
                                                 f"{raw.loop.rate_hz:g} Hz: the simulator exposes at most one "
                                                 f"camera frame per device tick", src)
    lo, hi = raw.sim.bus_voltage_range_v
    if lo >= hi:
        raise ConfigError("sim.bus_voltage_range_v", f"({lo:g}, {hi:g}): the low end is not below the high end", src)
    check_loopback(raw, src)
    raw = _check_access(raw, base, src)
    return msgspec.structs.replace(raw, turret=turret)


def _check_access(cfg, base: Path, source: str):
    """The users file exists and names every operator and observer; the roles do not
    overlap. Returns ``cfg`` with the users file's path made absolute."""
    z = cfg.zenoh
    if z.user is not None and z.access is None and z.listen:
        raise ConfigError("zenoh.listen", f"{z.listen[0]!r}: a daemon behind a router (zenoh.user) listens "
                                          f"nowhere: its own endpoint would skip the router's access table; "
                                          f"set listen = []", source)
    z = msgspec.structs.replace(z, password_file=checked_credentials(z.user, z.password_file, base, source, "zenoh"))
    if z.access is not None:
        z = msgspec.structs.replace(z, access=checked_access(z.access, base, source, "zenoh.access"))
    return msgspec.structs.replace(cfg, zenoh=z)


def _path(p: str, base: Path) -> Path:
    return Path(p) if Path(p).is_absolute() else base / p


def checked_credentials(user: str | None, password_file: str | None, base: Path, source: str,
                        key: str) -> str | None:
    """A session's ``user`` and ``password_file`` (at key path ``key``, "" for the top level)
    given together, the file readable and its first line a password: the file's absolute path."""
    at = f"{key}." if key else ""
    if user is not None and password_file is None:
        raise ConfigError(f"{at}password_file", f"user {user!r} without a password_file", source)
    if password_file is None:
        return None
    path = _path(password_file, base)
    if not user:
        raise ConfigError(f"{at}user", "a password_file without a user: name the user it is for", source)
    try:
        first = (path.read_text().splitlines() or [""])[0]
    except OSError as err:
        raise ConfigError(f"{at}password_file", f"cannot read {path}: {err.strerror}", source) from None
    if not first.strip():
        raise ConfigError(f"{at}password_file", f"{path}: its first line (the password) is empty", source)
    return str(path.resolve())


def read_password(path: str | None) -> str | None:
    """The password in a checked ``password_file`` (its first line)."""
    return None if path is None else Path(path).read_text().splitlines()[0].strip()


def checked_access(a, base: Path, source: str, key: str):
    """An AccessConfig checked (at key path ``key``), its users file's path made absolute."""
    users_path = Path(a.users_file) if Path(a.users_file).is_absolute() else base / a.users_file
    try:
        lines = users_path.read_text().splitlines()
    except OSError as err:
        raise ConfigError(f"{key}.users_file", f"cannot read {users_path}: {err.strerror}", source) from None
    users = set()
    for k, line in enumerate(lines, 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        user, sep, password = line.partition(":")
        if not sep or not user or not password:
            raise ConfigError(f"{key}.users_file", f"{users_path} line {k}: expected user:password", source)
        users.add(user)
    for role in ("operators", "observers"):
        for k, name in enumerate(getattr(a, role)):
            if name not in users:
                raise ConfigError(f"{key}.{role}[{k}]", f"{name!r} is not in {users_path}", source)
    for turret, name in a.turrets.items():
        if not turret or any(c in turret for c in "/*$?#"):
            raise ConfigError(f"{key}.turrets.{turret}", f"{turret!r} is not a turret name (turret/<name>/…)", source)
        if name not in users:
            raise ConfigError(f"{key}.turrets.{turret}", f"{name!r} is not in {users_path}", source)
    for turret, names in a.turret_operators.items():
        if not turret or any(c in turret for c in "/*$?#"):
            raise ConfigError(f"{key}.turret_operators.{turret}", f"{turret!r} is not a turret name "
                                                                  f"(turret/<name>/…)", source)
        for k, name in enumerate(names):
            if name not in users:
                raise ConfigError(f"{key}.turret_operators.{turret}[{k}]", f"{name!r} is not in {users_path}", source)
    roles = [("operators", set(a.operators)), ("observers", set(a.observers)), ("turrets", set(a.turrets.values())),
             ("turret_operators", {n for names in a.turret_operators.values() for n in names})]
    for i, (role, names) in enumerate(roles):
        for other, others in roles[:i]:
            both = names & others
            if both:
                raise ConfigError(f"{key}.{role}", f"{', '.join(sorted(both))} listed in {other} too: one role "
                                                   f"a user", source)
    if not (a.operators or a.cert_common_names_operators or any(a.turret_operators.values())):
        raise ConfigError(f"{key}.operators", "nobody could command the turret: name an operator", source)
    return msgspec.structs.replace(a, users_file=str(users_path.resolve()))


def load_router(path: str | Path, listen: list[str] | None = None, connect: list[str] | None = None):
    """A router's file (``turretd router --config``; ``listen``/``connect``: the command line's
    instead of the file's): its endpoints loopback unless ``allow_non_loopback``, its access
    table checked as the daemon's."""
    from .schema import RouterConfig
    path = Path(path)
    src = str(path)
    raw = parse_toml(_read(path), src)
    if listen is not None:
        raw["listen"] = listen
    if connect is not None:
        raw["connect"] = connect
    cfg = convert(raw, RouterConfig, src)
    if not cfg.listen:
        raise ConfigError("listen", "a router that listens nowhere serves nobody: give an endpoint", src)
    beyond = []   # the endpoints that link hosts: allowed, and TLS only
    for key in ("listen", "connect"):
        for k, ep in enumerate(getattr(cfg, key)):
            if is_loopback(endpoint_host(ep)):
                continue
            if not cfg.allow_non_loopback:
                raise ConfigError(f"{key}[{k}]", f"{ep!r} is not a loopback endpoint; set allow_non_loopback = "
                                                 f"true (with access control and TLS) to link hosts", src)
            if not ep.startswith("tls/") or cfg.tls is None:
                raise ConfigError(f"{key}[{k}]", f"{ep!r} leaves this machine: a link between hosts is tls/ "
                                                 f"with the [tls] table (the ship's CA, this router's "
                                                 f"certificate and key)", src)
            beyond.append(ep)
    if cfg.tls is not None:
        tls = {}
        for field_name in ("ca", "certificate", "private_key"):
            p = _path(getattr(cfg.tls, field_name), path.parent)
            if not p.is_file() or not os.access(p, os.R_OK):
                raise ConfigError(f"tls.{field_name}", f"cannot read {p}", src)
            tls[field_name] = str(p.resolve())
        cfg = msgspec.structs.replace(cfg, tls=msgspec.structs.replace(cfg.tls, **tls))
    if beyond and cfg.access is None:
        raise ConfigError("access", f"{beyond[0]!r} links hosts, and the other routers trust this one's link: "
                                    f"without an access table any process on this host could command every "
                                    f"turret; give [access]", src)
    cfg = msgspec.structs.replace(cfg, password_file=checked_credentials(cfg.user, cfg.password_file, path.parent,
                                                                         src, ""))
    if cfg.access is not None:
        cfg = msgspec.structs.replace(cfg, access=checked_access(cfg.access, path.parent, src, "access"))
    return cfg


def with_port(cfg, port: int):
    """``cfg`` with the simulator's hub on ``port`` (see :func:`~.overrides.port_overrides`)."""
    from .overrides import override_hil, port_overrides
    return override_hil(cfg, port_overrides(cfg, port))


def __getattr__(name: str):
    # env_overrides lived here; it is one of the key-path overrides now.
    if name in ("env_overrides", "ENV_PREFIX"):
        from . import overrides
        return getattr(overrides, name)
    raise AttributeError(name)
