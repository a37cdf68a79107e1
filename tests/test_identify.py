"""``turretd identify --offline``: the axis's mechanics from an excitation under its rate
loop, on the simulator (simulated time), against the turret file's values (the truth there)."""

import json
import tomllib

import msgspec
import pytest
from click.testing import CliRunner

from turretd.analysis.identify import IdentifySpec, run_identify
from turretd.cli.main import cli
from turretd.config.overrides import override_turret, parse_set


@pytest.mark.parametrize("axis", ["az", "el"])
def test_the_identified_mechanics_are_the_configured_ones(geared, axis):
    d = run_identify(geared, IdentifySpec(axis)).as_dict()
    err = d["relative_error"]
    print(axis, {k: None if v is None else round(v, 4) for k, v in err.items()})   # pytest -s
    assert abs(err["inertia_kg_m2"]) < 0.05                 # issue 12: inertia within 5 %
    assert abs(err["coulomb_n_m"]) < 0.2 and abs(err["viscous_n_m_s_rad"]) < 0.2   # friction within 20 %
    if axis == "el":
        assert abs(err["unbalance_n_m"]) < 0.2
    else:
        assert abs(d["unbalance_n_m"]) < 0.05              # none configured, none found
    assert d["resonance_hz"] is None                        # a rigid plant
    assert d["coherence_min"] > 0.8
    lo, hi = geared.axes[axis].limits.position_min_rad, geared.axes[axis].limits.position_max_rad
    if lo is not None:
        assert lo < d["travel_rad"][0] and d["travel_rad"][1] < hi   # inside the travel


def test_a_heavier_payload_is_found_heavier(geared):
    heavy = override_turret(geared, [parse_set("axes.az.mechanics.load_inertia_kg_m2=4.5")])
    nominal = run_identify(geared, IdentifySpec("az")).inertia_kg_m2
    found = run_identify(heavy, IdentifySpec("az"))
    assert found.truth["inertia_kg_m2"] == pytest.approx(4.566)
    assert abs(found.inertia_kg_m2 / found.truth["inertia_kg_m2"] - 1) < 0.05
    assert found.inertia_kg_m2 > 1.3 * nominal


def test_the_cli_prints_json_writes_the_model_and_the_plot(tmp_path, geared):
    res = CliRunner().invoke(cli, ["identify", "--offline", "--turret", "geared-50kg", "--axis", "el", "--json",
                                   "--duration", "6s", "--model", str(tmp_path / "el.toml"),
                                   "--plot", str(tmp_path / "bode.png")], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    d = json.loads(res.output)
    assert {"inertia_kg_m2", "viscous_n_m_s_rad", "coulomb_n_m", "resonance_hz", "coherence_min"} <= set(d)
    assert (tmp_path / "bode.png").stat().st_size > 1000
    model = tomllib.loads((tmp_path / "el.toml").read_text())["axes"]["el"]["mechanics"]
    # the file's keys are the turret file's: it applies as they are
    applied = override_turret(geared, [parse_set(f"axes.el.mechanics.{k}={v}") for k, v in model.items()])
    m = msgspec.structs.asdict(applied.axes["el"].mechanics)
    assert m["load_inertia_kg_m2"] == pytest.approx(geared.axes["el"].mechanics.load_inertia_kg_m2, rel=0.05)
    assert m["coulomb_friction_n_m"] == pytest.approx(1.0, rel=0.2)


@pytest.mark.parametrize("args,needle", [
    (["--axis", "az", "--endpoint", "tcp/127.0.0.1:9"], "cannot reach a daemon"),
    (["--axis", "az", "--set", "period_s=0.002"], "the live daemon runs its own configuration"),
    (["--offline", "--axis", "az", "--endpoint", "tcp/127.0.0.1:9"], "are for the live daemon"),
    (["--offline", "--axis", "roll"], "has no axis 'roll'"),
    (["--offline", "--axis", "el", "--sweep-rate", "5"], "el: the sweep's path does not fit in the travel"),
    (["--offline", "--axis", "az", "--duration", "1s"], "at least 4 s of motion"),
    (["--offline", "--axis", "az", "--duration", "4s", "--model", "/nonexistent/az.toml"], "cannot write"),
])
def test_bad_requests_get_a_clear_error(args, needle):
    res = CliRunner().invoke(cli, ["identify", *args])
    assert res.exit_code != 0 and needle in res.output, res.output


def _compliant(geared, axis, damping):
    return override_turret(geared, [parse_set(f"axes.{axis}.mechanics.stiffness_n_m_rad=54000"),
                                    parse_set(f"axes.{axis}.mechanics.shaft_damping_n_m_s_rad={damping}")])


@pytest.mark.parametrize("axis,damping", [("az", 6.0), ("el", 3.0)])
def test_a_compliant_axis_has_its_resonance_found_and_its_inertia_still(geared, axis, damping):
    from turretd.analysis.identify import two_mass_resonance
    cfg = _compliant(geared, axis, damping)
    r = run_identify(cfg, IdentifySpec(axis))
    truth = two_mass_resonance(cfg, axis)
    print(axis, r.resonance_hz, r.resonance.damping_ratio, truth)   # pytest -s
    assert r.resonance_hz == pytest.approx(truth["resonance_hz"], rel=0.03)        # issue 12: within 3 %
    assert r.resonance.damping_ratio == pytest.approx(truth["damping_ratio"], rel=0.5)
    assert abs(r.inertia_kg_m2 / r.truth["inertia_kg_m2"] - 1) < 0.05
    # el at 0.026 rings under its full rate loop: the main excitation ran with a notch at it
    assert r.coherence_min > 0.8


def test_the_resonance_search_finds_none_on_a_rigid_axis_and_can_be_left_out(geared):
    from turretd.analysis.identify import run_resonance
    for axis in ("az", "el"):
        q = run_resonance(geared, axis)
        assert q.resonance_hz is None and q.peak_ratio < 2.0
    d = run_identify(geared, IdentifySpec("el", resonance_s=0.0)).as_dict()
    assert d["resonance"] is None and d["resonance_hz"] is None
    with pytest.raises(ValueError, match="resonance search"):
        IdentifySpec("el", resonance_s=1.0)


def test_a_slow_loop_searches_below_its_nyquist_frequency(geared):
    from turretd.analysis.identify import run_resonance
    slow = override_turret(geared, [parse_set("period_s=0.002")])    # 500 Hz: the band stops at 200 Hz
    q = run_resonance(slow, "el")
    assert q.band_hz[1] <= 0.4 / 0.002 and q.freq_hz.max() < 0.45 / 0.002   # lines snap to the bins
    assert q.resonance_hz is None
