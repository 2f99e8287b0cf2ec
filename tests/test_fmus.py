"""The FMU toolchain: builds, validation, third-party master, physics checks, state restore."""

import math

import numpy as np
import pytest
from fmpy.validation import validate_fmu

from ilfas_cosim.fmi.build import discover
from ilfas_cosim.fmi.instance import ModelInstance
from ilfas_cosim.fmi.manoeuvres import STATE, straight_run, turning_circle, zigzag
from ilfas_cosim.fmi.presets import get_preset, load_presets
from ilfas_cosim.fmi.spec import load_spec
from ilfas_cosim.paths import fmus_dir, plugins_dir

from .mmg_reference import turning as reference_turning

HULL = fmus_dir() / "hull_mmg.fmu"
PLUGINS = ["calm", "wind", "tide", "waves"]


def test_every_fmu_is_found_and_passes_fmpy_validation():
    names = {s.name for s in discover()}
    assert names == {"hull_mmg", "autopilot_pid", *PLUGINS}
    for source in discover():
        assert validate_fmu(str(source.fmu_path)) == [], source.name


def _hull(preset="kvlcc2_l7", **overrides):
    inst = ModelInstance(HULL, f"test-{preset}")
    vessel = get_preset(preset)
    inst.set_parameters({**vessel.start_parameters(0.0, 0.0, 0.0), **overrides})
    inst.initialize()
    return inst, vessel


def test_kvlcc2_turning_matches_mmg_standard_method_and_imo():
    vessel = get_preset("kvlcc2_l7")
    result = turning_circle("kvlcc2_l7", rudder_deg=35.0)
    params = {v.name: v.start for v in load_spec(fmus_dir() / "hull_mmg").reals
              if v.causality == "parameter"}
    params.update(vessel.parameters)
    ref_advance, ref_tactical = reference_turning(
        params, vessel.service_speed, vessel.service_revs, math.radians(35.0),
        params["rudder_rate"])
    L = vessel.length
    print(f"\nKVLCC2 35 deg: advance {result.advance / L:.2f} L "
          f"(reference {ref_advance / L:.2f} L),"
          f" tactical diameter {result.tactical_diameter / L:.2f} L "
          f"(reference {ref_tactical / L:.2f} L)")
    assert result.advance == pytest.approx(ref_advance, rel=0.10)
    assert result.tactical_diameter == pytest.approx(ref_tactical, rel=0.10)
    assert result.advance <= 4.5 * L
    assert result.tactical_diameter <= 5.0 * L
    # and not degenerate: a tanker turns in about three lengths, losing speed on the way
    assert 2.5 * L < result.advance and 2.5 * L < result.tactical_diameter
    assert result.steady_speed < 0.7 * vessel.service_speed


def test_port_and_starboard_turns_mirror():
    stbd = turning_circle("kvlcc2_l7", rudder_deg=35.0)
    port = turning_circle("kvlcc2_l7", rudder_deg=-35.0)
    # MMG's asymmetric flow straightening (gamma_R+ != gamma_R-) makes them differ a little
    assert port.advance == pytest.approx(stbd.advance, rel=0.1)
    assert port.tactical_diameter == pytest.approx(stbd.tactical_diameter, rel=0.15)


def test_kvlcc2_zigzag_overshoots_inside_imo_limits():
    z10 = zigzag("kvlcc2_l7", 10.0)
    z20 = zigzag("kvlcc2_l7", 20.0)
    print(f"\nKVLCC2 10/10: {z10.first_overshoot_deg:.1f} / {z10.second_overshoot_deg:.1f} deg;"
          f" 20/20: {z20.first_overshoot_deg:.1f} / {z20.second_overshoot_deg:.1f} deg")
    # L/V is about 40 s at full scale (overshoots are Froude-scale invariant): limits 20/40 deg
    assert 0.0 < z10.first_overshoot_deg <= 20.0
    assert 0.0 < z10.second_overshoot_deg <= 40.0
    assert 0.0 < z20.first_overshoot_deg <= 25.0


@pytest.mark.parametrize("preset", sorted(load_presets()))
def test_straight_run_settles_where_thrust_balances_resistance(preset):
    vessel = get_preset(preset)
    speeds = straight_run(preset, start_speed=0.0)
    tail = speeds[-len(speeds) // 10:]
    assert tail.max() - tail.min() < 0.005 * vessel.service_speed  # settled
    assert tail[-1] == pytest.approx(vessel.service_speed, rel=0.01)  # at the balance point
    assert speeds[0] < 0.5 * vessel.service_speed  # and it really accelerated to get there


def test_more_revolutions_settle_faster():
    vessel = get_preset("autonomous_ship")
    slow = straight_run("autonomous_ship", revs=0.8 * vessel.service_revs)[-1]
    fast = straight_run("autonomous_ship", revs=1.2 * vessel.service_revs)[-1]
    assert slow < vessel.service_speed < fast


def test_current_drifts_a_ship_at_rest_with_the_water():
    inst, _ = _hull("autonomous_ship", u0=0.0, propeller0=0.0)
    with inst:
        inst.port(["rudder_cmd", "propeller_cmd", "current_north", "current_east"]).write(
            [0.0, 0.0, 0.5, 0.0])
        out = inst.port(["north", "east", "u", "v", "r"])
        for _ in range(600):
            inst.do_step(0.1)
        north, east, u, v, r = out.read()
    assert north / 60.0 == pytest.approx(0.5, rel=1e-9)
    assert abs(east) < 1e-9 and abs(u) < 1e-9 and abs(v) < 1e-9 and abs(r) < 1e-12


def test_wind_and_waves_push_a_drifting_ship_downwind():
    inst, _ = _hull("ferry", u0=0.0, propeller0=0.0)
    with inst:
        # wind and waves from the east (pi/2) on a ship heading north: pushed west
        inst.port(["wind_speed", "wind_from", "wave_height", "wave_period", "wave_from"]).write(
            [15.0, math.pi / 2, 1.5, 6.0, math.pi / 2])
        out = inst.port(["east", "v"])
        for _ in range(600):
            inst.do_step(0.1)
        east, v = out.read()
    assert east < -1.0 and v < 0.0


def test_rate_limits_hold_actuators_back():
    inst, vessel = _hull("autonomous_ship")
    with inst:
        inst.port(["rudder_cmd", "propeller_cmd"]).write([0.6, 0.0])
        inst.do_step(1.0)
        rudder, prop = inst.get(["rudder", "propeller"])
    p = vessel.parameters
    assert rudder == pytest.approx(p["rudder_rate"] * 1.0, rel=1e-9)
    assert prop == pytest.approx(vessel.service_revs - p["propeller_rate"] * 1.0, rel=1e-9)


def test_restore_state_reproduces_the_trajectory_bit_for_bit():
    inst, vessel = _hull("fishing_boat")
    with inst:
        cmd = inst.port(["rudder_cmd", "propeller_cmd"])
        out = inst.port(STATE)

        def run(n):
            rows = []
            for k in range(n):
                cmd.write([0.3 * math.sin(0.05 * k), vessel.service_revs * (1 + 0.1 * math.cos(k))])
                inst.do_step(0.1)
                rows.append(out.read().copy())
            return np.array(rows)

        run(50)
        saved = inst.save_state()
        first = run(300)
        inst.restore_state(saved)
        second = run(300)
        inst.free_state(saved)
    assert first.tobytes() == second.tobytes()


def test_reset_then_new_start_is_a_fresh_episode():
    inst, vessel = _hull("yacht")
    with inst:
        inst.do_step(5.0)
        inst.reset()
        inst.set_parameters(vessel.start_parameters(100.0, -50.0, 1.0))
        inst.initialize()
        north, east, heading, u = inst.get(["north", "east", "heading", "u"])
    assert (north, east, heading, u) == (100.0, -50.0, 1.0, vessel.service_speed)


# --- environment plug-ins -----------------------------------------------------------------

def _plugin(name, **params):
    inst = ModelInstance(plugins_dir() / f"{name}.fmu", f"test-{name}")
    inst.set_parameters(params)
    inst.initialize()
    return inst


def _series(inst, names, n, h=1.0):
    out = inst.port(names)
    rows = []
    for _ in range(n):
        inst.do_step(h)
        rows.append(out.read().copy())
    return np.array(rows)


def test_calm_is_zero():
    with _plugin("calm") as calm:
        names = ["current_north", "current_east", "wind_speed", "wave_height"]
        assert not _series(calm, names, 10).any()


def test_wind_gusts_are_seeded_and_have_the_set_statistics():
    with _plugin("wind", seed=7, mean_speed=10.0, gust_std=2.0, gust_time=5.0) as a, \
         _plugin("wind", seed=7, mean_speed=10.0, gust_std=2.0, gust_time=5.0) as b, \
         _plugin("wind", seed=8, mean_speed=10.0, gust_std=2.0, gust_time=5.0) as c:
        sa, sb, sc = (_series(x, ["wind_speed"], 20000)[:, 0] for x in (a, b, c))
    assert sa.tobytes() == sb.tobytes()
    assert sa.tobytes() != sc.tobytes()
    assert sa.mean() == pytest.approx(10.0, abs=0.2)
    assert sa.std() == pytest.approx(2.0, rel=0.1)
    # correlation time: lag-5 s autocorrelation near exp(-1)
    x = sa - sa.mean()
    assert np.dot(x[:-5], x[5:]) / np.dot(x, x) == pytest.approx(math.exp(-1), abs=0.06)


def test_tide_follows_the_m2_harmonic_along_the_flood_axis():
    with _plugin("tide", amplitude=0.8, flood_towards=math.pi / 2, phase=0.0) as tide:
        period = 44714.16
        rows = _series(tide, ["current_north", "current_east"], 4, h=period / 4)
    # t = T/4 peak flood (towards east), T/2 slack, 3T/4 peak ebb, T slack
    assert rows[0] == pytest.approx([0.0, 0.8], abs=1e-9)
    assert rows[1] == pytest.approx([0.0, 0.0], abs=1e-9)
    assert rows[2] == pytest.approx([0.0, -0.8], abs=1e-9)


def test_waves_vary_slowly_around_the_sea_state():
    with _plugin("waves", seed=3, significant_height=2.0, peak_period=7.0,
                 variation=0.1, variation_time=1800.0) as waves:
        rows = _series(waves, ["wave_height", "wave_period", "wave_from"], 3600, h=10.0)
    h = rows[:, 0]
    assert h.mean() == pytest.approx(2.0, rel=0.1)
    assert 0.05 < h.std() / h.mean() < 0.2
    assert np.diff(h).std() < 0.15 * h.std()  # slowly: 10 s changes are small next to the spread


# --- libcosim, a third-party master ---------------------------------------------------------

def test_hull_and_every_plugin_step_in_libcosim():
    libcosim = pytest.importorskip("libcosimpy.CosimExecution")
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.ERROR)
    execution = libcosim.CosimExecution.from_step_size(step_size=int(0.1e9))
    hull = execution.add_local_slave(CosimLocalSlave(fmu_path=str(HULL), instance_name="hull"))
    env_idx = {}
    for name in PLUGINS:
        env_idx[name] = execution.add_local_slave(
            CosimLocalSlave(fmu_path=str(plugins_dir() / f"{name}.fmu"), instance_name=name))
    hull_vars = {v.name: v.value_reference for v in load_spec(fmus_dir() / "hull_mmg").variables}
    tide_vars = {v.name: v.value_reference for v in load_spec(plugins_dir() / "tide").variables}
    # the tide drives the hull through libcosim's own connections
    execution.connect_real_variables(env_idx["tide"], tide_vars["current_north"], hull,
                                     hull_vars["current_north"])
    execution.real_initial_value(hull, hull_vars["u0"], 1.0)
    execution.real_initial_value(hull, hull_vars["propeller0"], 12.0)
    execution.real_initial_value(hull, hull_vars["rudder_cmd"], 0.2)
    execution.real_initial_value(hull, hull_vars["propeller_cmd"], 12.0)
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    execution.step(step_count=200)
    north, east, heading, rudder = observer.last_real_values(
        hull, [hull_vars[n] for n in ("north", "east", "heading", "rudder")])
    assert north > 1.0 and east > 0.1 and heading > 0.1 and rudder == pytest.approx(0.2)
    for name, outputs in (("wind", ["wind_speed"]), ("tide", ["current_north"]),
                          ("waves", ["wave_height"]), ("calm", ["wind_speed"])):
        spec = {v.name: v.value_reference for v in load_spec(plugins_dir() / name).variables}
        values = observer.last_real_values(env_idx[name], [spec[o] for o in outputs])
        if name == "calm":
            assert values == [0.0]
        else:
            assert values[0] != 0.0, name
