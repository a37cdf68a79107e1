"""Issue 13's parts that need no network: the console watch, the console-lost action at the
loop, the access table of a router (per-turret operators, trusted links) and the router's
and daemon's configuration checks."""

import json

import pytest

from turretd.config.load import ConfigError, load_hil, load_router
from turretd.config.schema import AccessConfig
from turretd.daemon import commands as C
from turretd.daemon.lifecycle import ENABLED, IDLE, STOPPING
from turretd.telemetry.console_link import ATTACHED_S, ConsoleWatch
from turretd.telemetry.service import acl_rules


def test_the_watch_acts_once_when_no_console_is_heard_and_rearms_on_the_next():
    w = ConsoleWatch(2.0, "hold")
    assert w.due(100.0) is None                       # nobody ever attached: never acts
    for t in (0.0, 0.1, 0.2):
        w.beat("a", t)
    assert w.status(0.3)["attached"] == 1 and w.due(1.0) is None
    assert w.status(0.2 + ATTACHED_S + 0.01)["attached"] == 0
    assert w.due(2.1) is None                          # 1.9 s unheard
    assert w.due(2.25) == pytest.approx(2.05) and w.actions == 1
    assert w.due(10.0) is None                         # once, not again
    w.beat("b", 11.0)
    w.leave("b", 11.5)                                 # a clean leave starts the time at once
    assert w.due(13.4) is None and w.due(13.5) == pytest.approx(2.0) and w.actions == 2
    never = ConsoleWatch(None, "stop")
    never.beat("a", 0.0)
    assert never.due(1e6) is None


def test_console_lost_holds_or_stops_and_no_client_can_send_it(daemon):
    with pytest.raises(ValueError, match="unknown command 'console_lost'"):
        C.parse("console_lost", json.dumps({"action": "stop", "lost_s": 1.0}).encode())
    assert daemon.handle(C.ConsoleLost(action="stop", lost_s=3.0)) == {"ok": True, "action": "none"}
    assert all(a.lifecycle.state == IDLE for a in daemon.axes)   # nothing enabled: nothing latched
    az = daemon.by_name["az"]
    assert daemon.handle(C.parse("enable", b'{"axis": "az"}'))["ok"]
    assert daemon.handle(C.parse("rate", b'{"axis": "az", "rate_rad_s": 0.5}'))["ok"]
    assert daemon.handle(C.ConsoleLost(action="hold", lost_s=3.0)) == {"ok": True, "action": "hold"}
    assert az.lifecycle.state == ENABLED and az.generator.target_rate == 0.0   # the jog stops, the axis holds
    assert daemon.handle(C.ConsoleLost(action="stop", lost_s=3.0)) == {"ok": True, "action": "stop"}
    assert az.lifecycle.state == STOPPING and az.lifecycle.fault.code == "console_lost"


def _rule_ids(rules, user):
    subjects = {s["id"] for s in rules["subjects"] if user in s.get("usernames", [])}
    return {r for p in rules["policies"] if subjects & set(p["subjects"]) for r in p["rules"]}


def test_a_router_s_access_table_gives_each_user_its_turrets():
    a = AccessConfig(users_file="u", operators=["alice"], observers=["bob"], turrets={"t1": "turret-t1"},
                     turret_operators={"t1": ["carol"]}, cert_common_names_routers=["router-h1"])
    rules = acl_rules(a)
    by_id = {r["id"]: r for r in rules["rules"]}

    def may_query(user, key):
        import fnmatch
        return any("query" in by_id[r]["messages"] and "ingress" in by_id[r]["flows"] and
                   any(fnmatch.fnmatch(key, k.replace("**", "*")) for k in by_id[r]["key_exprs"])
                   for r in _rule_ids(rules, user))
    assert may_query("alice", "turret/t2/cmd/enable") and may_query("carol", "turret/t1/cmd/enable")
    assert not may_query("carol", "turret/t2/cmd/enable") and may_query("carol", "turret/t2/cmd/status")
    assert not may_query("bob", "turret/t1/cmd/enable") and may_query("bob", "turret/t1/cmd/status")
    daemon_rules = _rule_ids(rules, "turret-t1")   # its own keys only: it cannot answer for another turret
    assert [by_id[r]["key_exprs"] for r in daemon_rules] == [["turret/t1/**"]]
    assert rules["default_permission"] == "deny"
    assert not any("put" in by_id[r]["messages"] and any("/cmd/" in k for k in by_id[r]["key_exprs"])
                   for r in _rule_ids(rules, "alice"))
    routers = [s for s in rules["subjects"] if s.get("cert_common_names") == ["router-h1"]]
    assert routers and any(routers[0]["id"] in p["subjects"] and p["rules"] == ["trusted"]
                           for p in rules["policies"])


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_router_and_daemon_credentials_and_tls_are_checked_with_their_key_paths(tmp_path):
    _write(tmp_path, "users.txt", "alice:a\nbob:b\n")
    _write(tmp_path, "pw", "secret\n")
    bad = [('listen = ["tcp/127.0.0.1:7446", "tcp/10.0.0.5:7447"]\nallow_non_loopback = true\n', r"listen\[1\].*tls/"),
           ('listen = ["tls/10.0.0.5:7447"]\nallow_non_loopback = true\n', r"listen\[0\].*\[tls\]"),
           ('listen = ["tls/10.0.0.5:7447"]\nallow_non_loopback = true\n[tls]\nca = "ca.crt"\n'
            'certificate = "c.crt"\nprivate_key = "k.key"\n', r"tls\.ca.*cannot read"),
           ('user = "r1"\n', "password_file"),
           ('password_file = "pw"\n', r"^[^:]*: user"),
           ('user = "r1"\npassword_file = "nope"\n', r"password_file.*cannot read"),
           ('[access]\nusers_file = "users.txt"\nturret_operators = { t1 = ["zed"] }\n',
            r"access\.turret_operators\.t1\[0\].*'zed' is not in"),
           ('[access]\nusers_file = "users.txt"\noperators = ["alice"]\nturret_operators = { t1 = ["alice"] }\n',
            r"access\.turret_operators.*operators too"),
           ('[access]\nusers_file = "users.txt"\nturret_operators = { "t/1" = ["bob"] }\n', "not a turret name"),
           ('listen = ["tcp/127.0.0.1:7446", "tls/10.0.0.5:7447"]\nallow_non_loopback = true\n'
            'tls = { ca = "pw", certificate = "pw", private_key = "pw" }\n', r"^[^:]*: access: .*without an access table"),
           ('[access]\nusers_file = "users.txt"\noperators = ["alice"]\nturrets = { t1 = "zed" }\n',
            r"access\.turrets\.t1.*'zed' is not in")]
    for text, needle in bad:
        with pytest.raises(ConfigError, match=needle):
            load_router(_write(tmp_path, "r.toml", text))
    ok = load_router(_write(tmp_path, "r.toml", 'user = "r1"\npassword_file = "pw"\n[access]\nusers_file = '
                            '"users.txt"\nturret_operators = { t1 = ["bob"] }\n'))
    assert ok.password_file == str((tmp_path / "pw").resolve()) and ok.access.turret_operators == {"t1": ["bob"]}
    from turretd.config.load import config_dir
    hil = (config_dir() / "hil.toml").read_text().replace(
        'turret = "geared-50kg"', f'turret = "{config_dir() / "turrets" / "geared-50kg.toml"}"')
    with pytest.raises(ConfigError, match=r"zenoh\.password_file"):
        load_hil(_write(tmp_path, "d.toml", hil + '\n[zenoh]\nuser = "turret-t1"\nlisten = []\n'))
    with pytest.raises(ConfigError, match=r"zenoh\.listen.*listens nowhere"):   # it would skip the router's table
        load_hil(_write(tmp_path, "d.toml", hil + '\n[zenoh]\nuser = "turret-t1"\npassword_file = "pw"\n'))
    with pytest.raises(ConfigError, match=r"zenoh\.console_link\.lost_after_s"):
        load_hil(_write(tmp_path, "d.toml", hil + '\n[zenoh.console_link]\nlost_after_s = 0.2\n'))
    cfg = load_hil(_write(tmp_path, "d.toml", hil + '\n[zenoh]\nuser = "turret-t1"\npassword_file = "pw"\n'
                          'listen = []\n[zenoh.console_link]\nlost_after_s = 5\naction = "stop"\n'))
    assert cfg.zenoh.console_link.action == "stop" and cfg.zenoh.password_file.endswith("pw")


def test_every_command_has_each_option_once_and_names_its_turret():
    """``--turret`` names the turret of a live command, except where it is the offline preset
    (identify, tune, track, stabilise): there ``--name`` does. No option is declared twice
    (click would take one silently)."""
    import click

    from turretd.cli.main import cli
    ctx = click.Context(cli)
    live = 0
    for name in cli.list_commands(ctx):
        cmd = cli.get_command(ctx, name)
        opts = [o for p in cmd.params for o in getattr(p, "opts", [])]
        assert len(opts) == len(set(opts)), (name, sorted(o for o in opts if opts.count(o) > 1))
        if "--endpoint" in opts and "--offline" not in opts and name not in ("list", "router"):
            live += 1
            assert "--name" in opts, name
            named = next(p for p in cmd.params if "--name" in getattr(p, "opts", []))
            assert "--turret" in named.opts or "--turret" in opts, name
    assert live >= 10


def test_a_router_linking_hosts_says_when_tcp_may_be_slow_to_resume_a_cut_link(tmp_path):
    from turretd.cli.router import link_recovery_note
    knob = tmp_path / "tcp_rto_max_ms"
    ship = ["tcp/127.0.0.1:7446", "tls/10.77.0.1:7447"]
    knob.write_text("120000\n")
    note = link_recovery_note(ship, knob)
    assert "120000" in note and "60-turretd.conf" in note
    assert link_recovery_note(["tcp/127.0.0.1:7446", "tcp/[::1]:7447"], knob) is None   # this host only
    assert link_recovery_note(["tcp/127.0.0.1:7446", "udp/10.77.0.1:7447"], knob) is None   # no TCP beyond it
    knob.write_text("1000\n")
    assert link_recovery_note(ship, knob) is None
    assert "no net.ipv4.tcp_rto_max_ms" in link_recovery_note(ship, tmp_path / "absent")


def test_the_shipped_sysctl_file_sets_what_the_router_checks():
    from pathlib import Path

    from turretd.cli.router import RTO_MAX_WANTED_MS
    text = (Path(__file__).parent.parent / "systemd" / "sysctl.d" / "60-turretd.conf").read_text()
    settings = [line for line in text.splitlines() if line.strip() and not line.lstrip().startswith("#")]
    assert settings == [f"-net.ipv4.tcp_rto_max_ms = {RTO_MAX_WANTED_MS}"]


def test_turretd_router_prints_the_note_at_start(tmp_path, monkeypatch):
    import zenoh
    from click.testing import CliRunner

    import turretd.cli.router as router
    _write(tmp_path, "users.txt", "alice:a\n")
    _write(tmp_path, "pw", "secret\n")
    knob = _write(tmp_path, "tcp_rto_max_ms", "120000\n")
    monkeypatch.setattr(router, "RTO_MAX_PATH", knob)

    def refuse(cfg):
        raise RuntimeError("not opened in this test")
    monkeypatch.setattr(zenoh, "open", refuse)
    linked = _write(tmp_path, "r.toml", 'listen = ["tcp/127.0.0.1:7446", "tls/10.0.0.5:7447"]\n'
                    'allow_non_loopback = true\ntls = { ca = "pw", certificate = "pw", private_key = "pw" }\n'
                    '[access]\nusers_file = "users.txt"\noperators = ["alice"]\n')
    result = CliRunner().invoke(router.router_cmd, ["--config", str(linked)])
    assert result.exit_code == 2 and "note: net.ipv4.tcp_rto_max_ms is 120000" in result.output
    local = _write(tmp_path, "l.toml", 'listen = ["tcp/127.0.0.1:7446"]\n')
    result = CliRunner().invoke(router.router_cmd, ["--config", str(local)])
    assert result.exit_code == 2 and "note:" not in result.output and "could not open" in result.output
