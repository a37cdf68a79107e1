"""The configuration schema is complete (every leaf described with its unit and range), its
ranges are enforced with the key path, the turret's period in a HIL set-up is derived by a
stated rule (never silently), and every override is a key path: environment, --set and the
dedicated command-line options alike."""

import json
import types
import typing

import msgspec
import pytest
from click.testing import CliRunner

from turretd.cli.main import cli
from turretd.config import schema as S
from turretd.config.load import config_dir, load_hil, load_turret, load_turret_file, with_port
from turretd.config.overrides import (Override, override_hil, parse_set, port_overrides, turret_option_overrides,
                                      with_overrides)
from turretd.errors import ConfigError

_NUMBERS = (int, float)


def _members(tp):
    """The alternatives of a union (``X | None``), else ``tp`` itself."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return [a for a in typing.get_args(tp) if a is not type(None)]
    return [tp]


def _struct_only(tp) -> bool:
    """A field holding only tables (a struct, a dict or list of structs): not a leaf."""
    def struct(a):
        if typing.get_origin(a) in (dict, list):
            return struct(typing.get_args(a)[-1])
        return isinstance(a, type) and issubclass(a, msgspec.Struct)
    return all(struct(a) for a in _members(tp))


def _meta(tp) -> msgspec.Meta | None:
    for a in [tp, *_members(tp)]:
        if typing.get_origin(a) is typing.Annotated:
            for m in a.__metadata__:
                if isinstance(m, msgspec.Meta) and m.description:
                    return m
    return None


def _bare(tp):
    for a in _members(tp):
        return typing.get_args(a)[0] if typing.get_origin(a) is typing.Annotated else a


def _leaves():
    for cls in vars(S).values():
        if isinstance(cls, type) and issubclass(cls, msgspec.Struct) and cls.__module__ == S.__name__ \
                and not cls.__name__.startswith("_"):
            hints = typing.get_type_hints(cls, include_extras=True)
            for name in cls.__struct_fields__:
                if not _struct_only(hints[name]):
                    yield f"{cls.__name__}.{name}", hints[name]


def test_every_leaf_field_is_described_with_its_unit_and_range():
    leaves = list(_leaves())
    assert len(leaves) > 150
    missing = [name for name, tp in leaves if _meta(tp) is None]
    assert not missing, f"{len(missing)} configuration fields without a description: {', '.join(missing)}"
    no_unit = [name for name, tp in leaves if "[" not in _meta(tp).description]
    assert not no_unit, f"descriptions without a [unit]: {', '.join(no_unit)}"
    numbers = [(name, tp) for name, tp in leaves if _bare(tp) in _NUMBERS]
    assert len(numbers) > 100
    no_range = [name for name, tp in numbers
                if "range " not in _meta(tp).description and "any value" not in _meta(tp).description]
    assert not no_range, f"numeric fields whose description states no range: {', '.join(no_range)}"


def test_the_range_in_a_description_is_the_one_enforced():
    meta = _meta(typing.get_type_hints(S.TurretConfig, include_extras=True)["period_s"])
    assert meta.gt == 0 and meta.le == 0.1 and meta.description.endswith("; range (0, 0.1]")
    assert S.range_text(ge=0) == "range >= 0" and S.range_text(gt=0) == "range > 0"
    assert S.range_text(ge=-1, lt=1) == "range [-1, 1)" and S.range_text() == "any value"
    lim = typing.get_type_hints(S.LimitsConfig, include_extras=True)["position_min_rad"]
    assert "range [-50, 50]" in _meta(lim).description


GOOD = """
name = "t"
[axes.az]
kind = "azimuth"
motor = "A"
[axes.az.control]
paper = { kp = 1.0 }
cascade = { kp = 10.0 }
kalman = { process_psd = 1.0, measurement_std = 1e-4 }
[axes.az.control.adaptive]
rate_kalman = { process_psd = 1.0, measurement_std = 1e-2 }
[axes.el]
kind = "elevation"
motor = "A"
[axes.el.control]
paper = { kp = 1.0 }
cascade = { kp = 10.0 }
kalman = { process_psd = 1.0, measurement_std = 1e-4 }
[axes.el.control.adaptive]
rate_kalman = { process_psd = 1.0, measurement_std = 1e-2 }
"""


@pytest.mark.parametrize("limits, key, reason", [
    ("position_min_rad = 1.0\nposition_max_rad = 0.5", "axes.el.limits.position_min_rad", "is not below"),
    ("position_min_rad = 0.5\nposition_max_rad = 0.5", "axes.el.limits.position_min_rad", "is not below"),
    ("position_min_rad = -60.0", "axes.el.limits.position_min_rad", "Expected `float` >= -50"),
    ("position_max_rad = 1e9", "axes.el.limits.position_max_rad", "Expected `float` <= 50"),
    ("position_max_rad = 3.5", "axes.el.limits.position_max_rad", "beyond ±π"),
    ("position_min_rad = -3.2", "axes.el.limits.position_min_rad", "beyond ±π"),
    ("continuous = true", "axes.el.limits.continuous", "only an azimuth"),
])
def test_position_limits_are_range_checked_with_the_key_path(tmp_path, limits, key, reason):
    p = tmp_path / "t.toml"
    p.write_text(GOOD + "[axes.el.limits]\n" + limits + "\n")
    with pytest.raises(ConfigError) as err:
        load_turret_file(p)
    assert err.value.key_path == key and reason in err.value.reason, str(err.value)
    assert str(p) in str(err.value)


def test_valid_position_limits_load(tmp_path):
    p = tmp_path / "t.toml"
    # A cable-wrapped azimuth may span turns; an elevation stays within one.
    p.write_text(GOOD.replace('motor = "A"\n', 'motor = "A"\nlimits = { position_min_rad = -9.0, '
                                               'position_max_rad = 9.0 }\n', 1)
                 + "[axes.el.limits]\nposition_min_rad = -0.3\nposition_max_rad = 3.1\n")
    cfg = load_turret_file(p)
    assert cfg.axes["az"].limits.position_max_rad == 9.0 and cfg.axes["el"].limits.position_max_rad == 3.1
    p.write_text(GOOD.replace('motor = "A"\n', 'motor = "A"\nlimits = { continuous = true, '
                                               'position_max_rad = 1.0 }\n', 1))
    with pytest.raises(ConfigError) as err:
        load_turret_file(p)
    assert err.value.key_path == "axes.az.limits.continuous"


def _hil(tmp_path, text: str):
    p = tmp_path / "h.toml"
    p.write_text(text)
    return p


def test_an_inline_turret_is_checked_with_its_key_paths(tmp_path):
    inline = "\n".join(f"[turret.{line[1:]}" if line.startswith("[") else line
                       for line in GOOD.strip().splitlines())
    text = '[bus]\ninterface = "virtual"\nchannel = "x"\n[turret]\n' + inline.replace('name = "t"', 'name = "t"', 1)
    assert load_hil(_hil(tmp_path, text)).turret.axes["el"].kind == "elevation"
    with pytest.raises(ConfigError) as err:
        load_hil(_hil(tmp_path, text.replace('kind = "elevation"', 'kind = "roll"')))
    assert err.value.key_path == "turret.axes.el.kind"
    with pytest.raises(ConfigError) as err:
        load_hil(_hil(tmp_path, text + "\n[turret.axes.el.limits]\nposition_max_rad = 4.0\n"))
    assert err.value.key_path == "turret.axes.el.limits.position_max_rad"


def test_sim_bus_voltage_range_must_be_ordered(tmp_path):
    text = (config_dir() / "hil.toml").read_text().replace("[sim]", "[sim]\nbus_voltage_range_v = [30.0, 18.0]")
    with pytest.raises(ConfigError) as err:
        load_hil(_hil(tmp_path, text))
    assert err.value.key_path == "sim.bus_voltage_range_v"


# -- the turret's period in a HIL set-up ------------------------------------------------------

def test_the_hil_period_is_derived_from_the_loop_rate_and_reported():
    path = config_dir() / "hil.toml"
    cfg = load_hil(path, overrides=[Override("loop.rate_hz", 2000.0, "--set")])
    assert cfg.turret.period_s == pytest.approx(5e-4) and cfg.turret.physics_rate_hz == pytest.approx(1e4)
    res = CliRunner().invoke(cli, ["config", "check", str(path), "--set", "loop.rate_hz=2000", "--json"])
    t = json.loads(res.stdout)["timing"]
    assert t == {"period_s": 5e-4, "physics_rate_hz": 1e4, "physics_steps_per_period": 5,
                 "period_from": "loop.rate_hz", "preset_period_s": 1e-3}
    res = CliRunner().invoke(cli, ["config", "check", str(path)])
    assert "timing   period 1 ms = 1/loop.rate_hz (derived); physics 10000 Hz (10 steps a period)" in res.stdout
    # The shipped file: nothing replaced.
    assert load_hil(path).turret == load_turret("geared-50kg")


def test_a_period_written_beside_the_loop_rate_must_agree(tmp_path):
    turret = (config_dir() / "turrets" / "geared-50kg.toml").read_text()
    inline = "\n".join(f"[turret.{line[1:]}" if line.startswith("[") else line for line in turret.splitlines())
    head = '[bus]\ninterface = "virtual"\nchannel = "x"\n[loop]\nrate_hz = 500.0\n[turret]\n'
    with pytest.raises(ConfigError) as err:
        load_hil(_hil(tmp_path, head + inline))   # period_s = 1e-3 against 500 Hz
    assert err.value.key_path == "turret.period_s" and "contradicts loop.rate_hz 500 Hz" in err.value.reason
    cfg = load_hil(_hil(tmp_path, head + inline.replace("period_s = 1e-3", "period_s = 2e-3")))
    assert cfg.turret.period_s == 2e-3
    cfg = load_hil(_hil(tmp_path, head + inline.replace("period_s = 1e-3", "")))   # unstated: derived
    assert cfg.turret.period_s == 2e-3 and cfg.turret.physics_rate_hz == pytest.approx(1e4)
    with pytest.raises(ConfigError) as err:
        load_hil(config_dir() / "hil.toml", overrides=[Override("turret.period_s", 2e-3, "--set turret.period_s")])
    assert err.value.key_path == "turret.period_s" and "(set by --set turret.period_s)" in err.value.reason


# -- one override mechanism -------------------------------------------------------------------

def test_set_reads_values_as_toml_and_refuses_a_malformed_item():
    assert parse_set("loop.rate_hz=2000") == Override("loop.rate_hz", 2000, "--set loop.rate_hz")
    assert parse_set("bus.channel = vcan0").value == "vcan0"
    assert parse_set('zenoh.listen=["tcp/127.0.0.1:1"]').value == ["tcp/127.0.0.1:1"]
    for bad in ("loop.rate_hz", "=3", "loop..rate_hz=3"):
        with pytest.raises(ConfigError, match="expected KEY.PATH=VALUE"):
            parse_set(bad)


def test_key_paths_reach_into_a_named_preset_and_errors_name_their_origin():
    path = config_dir() / "hil.toml"
    cfg = load_hil(path, overrides=[parse_set("turret.axes.el.limits.position_max_rad=1.2"),
                                    parse_set("turret.axes.az.motor.inertia_kg_m2=1e-5")])
    assert cfg.turret.axes["el"].limits.position_max_rad == 1.2
    assert cfg.turret.axes["az"].motor.inertia_kg_m2 == 1e-5 and cfg.turret.axes["az"].motor.name == "A"
    with pytest.raises(ConfigError) as err:
        load_hil(path, {"TURRETD__LOOP__PRIORITY": "0"})
    assert err.value.key_path == "loop.priority" and "(set by TURRETD__LOOP__PRIORITY)" in err.value.reason
    assert "environment" in str(err.value)
    with pytest.raises(ConfigError) as err:
        load_hil(path, overrides=[parse_set("turret.axes.el.limits.position_min_rad=2.0")])
    assert err.value.key_path == "turret.axes.el.limits.position_min_rad" and "--set" in err.value.reason
    with pytest.raises(ConfigError) as err:
        load_hil(path, overrides=[parse_set("loop.rate_hz.x=1")])
    assert err.value.key_path == "loop.rate_hz" and "not a table" in err.value.reason


def test_the_turret_options_are_key_paths():
    cfg = load_turret("paper-bare")
    assert turret_option_overrides(cfg, period_s=5e-4, seed=3) == [
        Override("period_s", 5e-4, "--period"), Override("physics_rate_hz", 1e4, "--period"),
        Override("seed", 3, "--seed")]
    ship = turret_option_overrides(cfg, sea_state=4.0)
    assert ship[0].key == "ship" and ship[1] == Override("ship.sea_state", 4.0, "--sea-state")
    c = with_overrides(cfg, sea_state=4.0, coupling="measurement")
    assert (c.ship.sea_state, c.ship.speed_kn, c.ship.heading_deg, c.ship.coupling) == (4.0, 18.0, 135.0, "measurement")
    with pytest.raises(ConfigError) as err:
        with_overrides(cfg, seed=-1)
    assert err.value.key_path == "seed" and "--seed" in str(err.value)


def test_port_is_key_paths_and_matches_the_old_rewrite():
    cfg = load_hil(config_dir() / "hil.toml")
    assert port_overrides(cfg, 40000) == [Override("sim.hub.port", 40000, "--port"),
                                          Override("sim.inject_listen.port", 40001, "--port"),
                                          Override("bus.channel", "ws://127.0.0.1:40000/", "--port")]
    moved = with_port(cfg, 65535)
    assert (moved.sim.hub.port, moved.sim.inject_listen.port, moved.bus.channel) == (65535, 65534, "ws://127.0.0.1:65535/")
    assert msgspec.structs.replace(moved, sim=cfg.sim, bus=cfg.bus) == cfg
    with pytest.raises(ConfigError, match="--port"):
        port_overrides(cfg, 0)
    assert override_hil(cfg, []) is cfg


def test_run_options_are_key_paths_checked_like_the_file(monkeypatch):
    seen = []

    def fake_run_daemon(cfg, lockstep=None, **kw):
        seen.append((cfg, lockstep))
        raise ConfigError("(test)", "reached the daemon")

    import turretd.process.daemon as runner
    monkeypatch.setattr(runner, "run_daemon", fake_run_daemon)
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    path = str(config_dir() / "hil.toml")
    res = CliRunner().invoke(cli, ["run", "--config", path, "--port", "40000", "--lockstep", "--record-dir", "/tmp/r",
                                   "--zenoh-listen", "tcp/127.0.0.1:7500", "--set", "loop.priority=50"])
    assert "reached the daemon" in res.output, res.output
    cfg, lockstep = seen[-1]
    assert lockstep is True and cfg.loop.lockstep is True and cfg.loop.priority == 50
    assert (cfg.recording.enabled, cfg.recording.directory) == (True, "/tmp/r")
    assert (cfg.zenoh.enabled, cfg.zenoh.listen) == (True, ["tcp/127.0.0.1:7500"])
    assert cfg.sim.hub.port == 40000 and cfg.profile.moves == []
    res = CliRunner().invoke(cli, ["run", "--config", path, "--no-zenoh", "--no-record"])
    cfg, lockstep = seen[-1]
    assert lockstep is False and not cfg.zenoh.enabled and not cfg.recording.enabled
    # --zenoh-listen goes through the one loopback check, with the key path and the option.
    res = CliRunner().invoke(cli, ["run", "--config", path, "--zenoh-listen", "tcp/10.1.2.3:7447"])
    assert res.exit_code == 2 and "zenoh.listen: 'tcp/10.1.2.3:7447' is not a loopback endpoint" in res.output
    assert "(set by --zenoh-listen)" in res.output


def test_config_is_defined_once_and_used_by_every_command_that_loads_one():
    def commands(group, prefix=()):
        for name, c in group.commands.items():
            yield (*prefix, name), c
            if hasattr(c, "commands"):
                yield from commands(c, (*prefix, name))
    users = {}
    for name, c in commands(cli):
        for p in c.params:
            if "--config" in getattr(p, "opts", ()):
                users[" ".join(name)] = p
    assert {"sim", "run", "inject", "demo", "soak", "campaign", "config check"} <= set(users)
    router = users.pop("router")   # a router's own file (turretd.config.load.load_router), not a daemon's
    assert router.name == "config_path"
    for name, p in users.items():
        assert p.name == "config_path" and p.callback.__qualname__.startswith("config_option"), name
    res = CliRunner().invoke(cli, ["config", "check", "--config", str(config_dir() / "turret.toml")])
    assert res.exit_code == 0 and "valid" in res.stdout
