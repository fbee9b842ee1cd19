"""Recovery maps: the spec, the thresholds, the files, the engines and the replay."""

import json
import os

import numpy as np
import pytest
import yaml

from balance_mpc.diagrams import cli, map_engines
from balance_mpc.diagrams.outcome import contact_point_motion, foot_moves, loaded_path_m
from balance_mpc.diagrams.map_runs import (GROUP_FIELDS, bisection_round, expand_grid,
                                           perturbation, run_one, scenario_for_run)
from balance_mpc.diagrams.map_spec import (BisectionSpec, MapSpec, PerturbationSpec,
                                           default_map_spec_path, dump_map_spec,
                                           load_map_spec)
from balance_mpc.diagrams.recovery_map import run_map, thresholds
from balance_mpc.diagrams.scenario import load_scenario
from balance_mpc.models.errors import ScenarioError

MAPS = os.path.join(os.path.dirname(default_map_spec_path()))


@pytest.mark.parametrize("text, named", [
    ("directions_deg: [90.0]", "directions_deg"),
    ("models: [humanoid]", "models"),
    ("bisection: {low_mps: 2.0, high_mps: 1.0}", "BisectionSpec.high_mps"),
    ("magnitudes_mps: [0.5]\nbisection: {low_mps: 0.1}", "magnitudes_mps"),
    ("perturbation: {count: 1.5}", "perturbation.count"),
    ("perturbation: {push_scale_fraction: 2.0}", "PerturbationSpec.push_scale_fraction"),
    ("weights: [{alpha3: fast}]", "weights[0].alpha3"),
    ("weights: [{alpha1: -1.0}]", "CostWeights.alpha1"),
    ("criteria: {slip_max_m: -0.01}", "Criteria.slip_max_m"),
    ("onsets: [walking]", "onsets"),
    ("onsets: ['step:1.5']", "onsets"),
    ("first_push: {delta_v_mps: 0.0}", "FirstPushSpec.delta_v_mps"),
    ("strategies: [jump]", "strategies"),
    ("magnitude: [0.5]", "magnitude"),
])
def test_spec_errors_name_the_key(text, named):
    """A bad map spec raises ScenarioError naming the offending key."""
    with pytest.raises(ScenarioError, match=named.replace("[", r"\[").replace("]", r"\]")):
        load_map_spec(data=text)


def test_spec_round_trips_and_shipped_specs_load():
    """dump_map_spec reads back to an equal spec; the shipped specs load."""
    spec = MapSpec(models=["reduced", "whole_body"],
                   bisection=BisectionSpec(0.1, 1.0, 0.05),
                   perturbation=PerturbationSpec(count=2))
    assert load_map_spec(data=dump_map_spec(spec)) == spec
    for name in sorted(os.listdir(MAPS)):
        assert isinstance(load_map_spec(os.path.join(MAPS, name)), MapSpec)


def _rows(outcomes, direction=0.0):
    """Synthetic rows: outcomes is {magnitude: [recovered per seed]}."""
    rows = []
    for m, oks in outcomes.items():
        for seed, ok in enumerate(oks):
            rows.append({"model": "reduced", "strategy": "step", "weights_index": 0,
                         "direction_deg": direction, "onset": "standing",
                         "push_duration_s": 0.05, "delta_v_mps": m, "seed": seed - 1,
                         "recovered": ok, "recovered_verdict": True})
    return rows


def test_threshold_band_and_holes_on_synthetic_rows():
    """T is the largest magnitude up to which every run recovers; the band reaches the
    largest magnitude any run recovers at; no holes means a band of at most 0.05 m/s."""
    clean = thresholds(_rows({0.2: [True], 0.4: [True], 0.6: [False], 0.8: [False]}))
    assert clean[0]["threshold_mps"] == 0.4 and clean[0]["band_mps"] == 0.0
    assert clean[0]["no_holes"] and not clean[0]["above_grid"]
    holes = thresholds(_rows({0.2: [True, True], 0.4: [True, False], 0.5: [False, False],
                              0.6: [True, False], 0.8: [False, False]}, 180.0))
    assert holes[0]["threshold_mps"] == 0.2 and holes[0]["upper_mps"] == 0.6
    assert abs(holes[0]["band_mps"] - 0.4) < 1e-12 and not holes[0]["no_holes"]
    none = thresholds(_rows({0.2: [False], 0.4: [False]}))
    assert none[0]["threshold_mps"] is None and none[0]["no_holes"]
    narrow = thresholds(_rows({0.40: [True], 0.42: [False], 0.44: [True], 0.46: [False]}))
    assert narrow[0]["no_holes"] and abs(narrow[0]["band_mps"] - 0.04) < 1e-12
    assert thresholds(_rows({0.2: [True], 0.4: [True]}))[0]["above_grid"]


def test_bisection_finds_a_step_threshold_to_its_tolerance():
    """On outcomes that recover below 0.537 m/s, the bisection's rounds bracket 0.537
    within the tolerance, with every seed run at every magnitude it tries, and stop."""
    spec = MapSpec(directions_deg=[0.0, 180.0], bisection=BisectionSpec(0.1, 1.5, 0.02),
                   perturbation=PerturbationSpec(count=1))
    limit = {0.0: 0.537, 180.0: 0.3}
    rows, state, points = [], None, None
    state, points = bisection_round(spec, None, rows)
    rounds = 0
    while points:
        for g, m in points:
            for seed in (-1, 0):
                rows.append({**dict(zip(GROUP_FIELDS, g)), "delta_v_mps": m, "seed": seed,
                             "recovered": m < limit[g[3]], "recovered_verdict": True})
        state, points = bisection_round(spec, state, rows)
        rounds += 1
    assert rounds < 12
    for t in thresholds(rows):
        lim = limit[t["direction_deg"]]
        assert t["threshold_mps"] < lim and lim - t["threshold_mps"] <= 0.02
        assert t["band_mps"] == 0.0


def test_perturbations_are_seeded_and_within_their_ranges():
    """Perturbation k is the same on every call and stays within the spec's ranges."""
    p = PerturbationSpec(seed=3, count=20)
    draws = [perturbation(p, k) for k in range(20)]
    assert draws == [perturbation(p, k) for k in range(20)]
    assert all(abs(d["push_scale"] - 1) <= p.push_scale_fraction for d in draws)
    assert all(abs(d["push_start_offset_s"]) <= p.push_start_s for d in draws)
    assert len({d["push_scale"] for d in draws}) == 20
    runs = expand_grid(MapSpec(magnitudes_mps=[0.5], directions_deg=[0.0], perturbation=p))
    assert len(runs) == 21 and runs[0].seed == -1 and runs[0].push_scale == 1.0
    sc = scenario_for_run(runs[1])
    assert abs(sc.push.start_time_s - (0.1 + draws[0]["push_start_offset_s"])) < 1e-12
    assert all(abs(d["mass_fraction"]) <= 0.1 and abs(d["trunk_com_fraction"]) <= 0.1
               and d["sensing_delay_ticks"] in (0, 1, 2)
               and abs(d["ground_friction"] - 1) <= 0.3 for d in draws)
    assert {d["sensing_delay_ticks"] for d in draws} == {0, 1, 2}
    # The reduced model has no plant to perturb; the whole body gets the draws.
    assert sc.plant_perturbation.is_nominal()
    whole = expand_grid(MapSpec(models=["whole_body"], magnitudes_mps=[0.5],
                                directions_deg=[0.0], perturbation=p))
    pp = scenario_for_run(whole[1]).plant_perturbation
    assert (pp.mass_fraction, pp.trunk_com_fraction, pp.sensing_delay_ticks,
            pp.ground_friction) == tuple(draws[0][k] for k in (
                "mass_fraction", "trunk_com_fraction", "sensing_delay_ticks",
                "ground_friction"))


def test_a_run_delta_v_is_impulse_over_mass():
    """The scenario of a run pushes with impulse / mass = Delta-v, along the direction."""
    run = expand_grid(MapSpec(magnitudes_mps=[0.6], directions_deg=[180.0]))[0]
    sc = scenario_for_run(run)
    f = sc.push.force_N(sc.body.mass_kg, sc.body.gravity_mps2)
    assert abs(f[0] * sc.push.duration_s / sc.body.mass_kg + 0.6) < 1e-12
    assert f[1] == 0.0 and f[2] == 0.0


def test_foot_moves_and_loaded_path_on_synthetic_feet():
    """An unloaded foot's 1.6 cm slide is a step whatever its height, a 5 mm one is not;
    the loaded path sums |dx| only while the foot carries load."""
    t = np.arange(8) * 0.01
    x = np.zeros((8, 2))
    x[:, 1] = [0, 0, 0.005, 0.005, 0.02, 0.02, 0.021, 0.023]
    loads = np.full((8, 2), 400.0)
    loads[2:4, 1] = 0.0   # unloaded while it moves 5 mm: not a step
    loads[4:6, 1] = 10.0  # unloaded again (10 N < 37 N): from x = 0.005 to 0.021, a step
    loads[3, 1] = 400.0
    moves = foot_moves(t, x, loads, None, 37.0, 0.01)
    assert len(moves) == 1 and moves[0]["foot"] == 1
    assert abs(moves[0]["length_m"] - 0.016) < 1e-12
    assert abs(loaded_path_m(np.diff(x, axis=0), loads, 37.0) - 0.002) < 1e-12


def test_a_foot_rolling_onto_its_toe_does_not_slip():
    """A loaded foot whose heel rises about a toe at rest moves its ankle but not its
    contact point: no slip; the same foot sliding flat 1.5 cm slips 1.5 cm."""
    k = 6
    heel, toe = np.zeros((k, 2, 2)), np.zeros((k, 2, 2))
    toe[:, :, 0] = 0.2
    heel[:, 0, 1] = np.linspace(0.0, 0.05, k)  # left heel rises, toe stays
    heel[:, 0, 0] = 0.2 - np.sqrt(0.268**2 - heel[:, 0, 1]**2)
    slide = np.linspace(0.0, 0.015, k)
    heel[:, 1, 0] += slide
    toe[:, 1, 0] += slide
    loads = np.full((k, 2), 400.0)
    dx = contact_point_motion(heel, toe)
    assert np.sum(np.abs(dx[:, 0])) < 1e-12
    assert abs(loaded_path_m(dx, loads, 37.0) - 0.015) < 1e-12


def test_one_vs_two_workers_give_byte_identical_files(tmp_path, monkeypatch):
    """A small reduced-model map's rows.csv, rows.json and thresholds.json are the same
    bytes run in this process and on two spawned worker processes, each replaced after
    every run (the memory bound, RUNS_PER_WORKER, at 1)."""
    spec = load_map_spec(os.path.join(MAPS, "ci_reduced.yaml"))
    run_map(spec, output_dir=str(tmp_path / "w1"), workers=1, progress=None)
    monkeypatch.setattr(map_engines, "RUNS_PER_WORKER", 1)
    run_map(spec, output_dir=str(tmp_path / "w2"), workers=2, progress=None)
    for name in ("rows.csv", "rows.json", "thresholds.json"):
        assert (tmp_path / "w1" / name).read_bytes() == \
            (tmp_path / "w2" / name).read_bytes()
    rows = json.loads((tmp_path / "w1" / "rows.json").read_text())
    assert [r["index"] for r in rows] == list(range(4))
    assert {r["delta_v_mps"]: r["recovered"] for r in rows if r["direction_deg"] == 0} \
        == {0.4: True, 1.8: False}
    # The reduced model's feet are the plan's: contact criteria do not apply.
    assert rows[0]["ok_slip"] is None and rows[0]["slip_m"] is None


def _replay(tmp_path, row, scenario_file):
    out = tmp_path / f"replay_{row['index']}"
    cli.main(["push", "--scenario", str(scenario_file), "--out", str(out), "--quiet"])
    return json.loads((out / "summary.json").read_text())


def test_map_command_and_replay_of_a_reduced_row(tmp_path, capsys):
    """`balance-mpc map` on the CI spec writes its files; a row's scenario file replays
    under `balance-mpc push --scenario` to the same verdict and the same steps."""
    out = tmp_path / "map"
    assert cli.main(["map", "--out", str(out), "--spec",
                     os.path.join(MAPS, "ci_reduced.yaml"), "--quiet"]) == 0
    for name in ("rows.csv", "rows.json", "thresholds.json", "map.png", "spec.yaml",
                 "timing.json", "scenarios/run_0003.yaml"):
        assert (out / name).is_file()
    rows = json.loads((out / "rows.json").read_text())
    for row in (rows[0], rows[1]):
        f = out / "scenarios" / f"run_{row['index']:04d}.yaml"
        assert load_scenario(str(f)).model == "reduced"
        summary = _replay(tmp_path, row, f)
        assert summary["recovered"] == row["recovered_verdict"]
        assert summary["verdict"] == row["verdict"]
        assert len(summary["steps"]) == row["planned_steps"]


def test_bad_spec_exits_2_with_one_line(tmp_path, capsys):
    """A bad spec file: exit status 2 and one error line naming the key."""
    f = tmp_path / "bad.yaml"
    f.write_text("directions_deg: [45.0]\n")
    assert cli.main(["map", "--out", str(tmp_path / "o"), "--spec", str(f)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "directions_deg" in err[0]


def test_whole_body_row_outcome_and_replay(tmp_path):
    """A whole-body run at the Fig 4 push (0.736 m/s forward) does not fall, reports
    every criterion and tracking errors below a few cm (CoM RMS 0.13 cm on Python 3.11,
    1.006 cm on 3.12: no margin to assert the 1 cm criterion on), and its scenario file
    replays to the same verdict and steps."""
    spec = MapSpec(models=["whole_body"], directions_deg=[0.0], magnitudes_mps=[0.736])
    result = run_map(spec, output_dir=str(tmp_path / "map"), progress=None)
    row = result.rows[0]
    assert not row["fell"] and row["recovered_verdict"]
    assert all(row[f"ok_{c}"] is not None for c in ("lift", "slip", "soles_only",
                                                     "tracking", "cop", "controller"))
    assert 0 < row["com_rms_m"] < 0.03 and 0 < row["trunk_rms_rad"] < 0.1
    summary = _replay(tmp_path, row, tmp_path / "map" / "scenarios" / "run_0000.yaml")
    assert summary["recovered"] == row["recovered_verdict"]
    assert summary["verdict"] == row["verdict"]
    assert len(summary["steps"]) == row["planned_steps"]
    assert yaml.safe_load((tmp_path / "map" / "scenarios" / "run_0000.yaml")
                          .read_text())["model"] == "whole_body"


def test_run_one_is_plain_data():
    """A row holds only plain values (what a worker process sends back)."""
    row = run_one(expand_grid(MapSpec(magnitudes_mps=[0.3], directions_deg=[0.0]))[0])
    assert all(v is None or isinstance(v, (bool, int, float, str)) for v in row.values())


def test_two_pushes_back_to_back_act_as_one_push_of_both_durations():
    """Scenario.extra_pushes add their forces: 1 m g for 0.05 s from 0.1 s and again
    from 0.15 s move the reduced model's CoM as 1 m g for 0.1 s does (within 1 um)."""
    from balance_mpc.diagrams.reduced_model import simulate_reduced
    from balance_mpc.diagrams.scenario import Scenario
    from balance_mpc.models.parameters import PushParameters
    one = simulate_reduced(Scenario(duration_s=1.0, push=PushParameters(
        magnitude_body_weights=1.0, duration_s=0.1)))
    two = simulate_reduced(Scenario(duration_s=1.0, push=PushParameters(
        magnitude_body_weights=1.0, duration_s=0.05), extra_pushes=[PushParameters(
            magnitude_body_weights=1.0, duration_s=0.05, start_time_s=0.15)]))
    assert np.array_equal(one.times_s, two.times_s)
    np.testing.assert_allclose(two.com[:, :2], one.com[:, :2], atol=1e-6)
    assert np.max(two.push_force) > 0 and len(two.steps) == len(one.steps) > 0


def test_a_step_onset_pushes_again_during_the_first_step_and_replays(tmp_path):
    """An onset "step:0.5" gives a run two pushes: the first push, and the map's push
    at the middle of the first step that the first push alone makes the body take; its
    scenario file replays to the same verdict. A first push that takes no step is
    refused naming first_push."""
    from balance_mpc.diagrams.map_runs import simulate
    from balance_mpc.diagrams.recovery_map import scenario_yaml
    spec = load_map_spec(data="directions_deg: [0.0]\nmagnitudes_mps: [0.6]\n"
                              "onsets: ['step:0.5']\nfirst_push: {delta_v_mps: 0.5}")
    run = expand_grid(spec)[0]
    sc = scenario_for_run(run)
    assert len(sc.pushes()) == 2 and sc.push.start_time_s == 0.1
    alone = simulate(scenario_for_run(expand_grid(MapSpec(
        directions_deg=[0.0], magnitudes_mps=[0.5]))[0]))
    step = alone.steps[0]
    assert abs(sc.extra_pushes[0].start_time_s
               - (step.liftoff_time_s + 0.5 * step.duration_s)) < 1e-6
    assert step.liftoff_time_s < sc.extra_pushes[0].start_time_s < step.touchdown_time_s
    row = run_one(run)
    f = tmp_path / "run.yaml"
    f.write_text(scenario_yaml(run))
    assert simulate(load_scenario(str(f))).verdict == row["verdict"]
    assert row["map_push_start_s"] == sc.extra_pushes[0].start_time_s
    still = load_map_spec(data="directions_deg: [0.0]\nmagnitudes_mps: [0.6]\n"
                               "onsets: ['step:0.5']\nfirst_push: {delta_v_mps: 0.1}")
    with pytest.raises(Exception, match="first_push.delta_v_mps"):
        scenario_for_run(expand_grid(still)[0])


def test_perturbations_concentrate_near_the_nominal_threshold():
    """With near_threshold_mps the perturbed runs go to the magnitudes within that
    distance of each group's nominal threshold only (the lowest magnitude when none
    recovers), and run_map runs them after the nominal map."""
    from balance_mpc.diagrams.map_runs import near_threshold_points
    spec = MapSpec(directions_deg=[0.0, 180.0], magnitudes_mps=[0.2, 0.4, 0.5, 0.6, 0.8],
                   perturbation=PerturbationSpec(count=2, near_threshold_mps=0.1))
    rows = _rows({0.2: [True], 0.4: [True], 0.5: [True], 0.6: [False], 0.8: [True]}) + \
        _rows({0.2: [False], 0.4: [False], 0.5: [False], 0.6: [False], 0.8: [False]}, 180.0)
    points = near_threshold_points(spec, rows)
    assert [(g[3], m) for g, m in points] == [(0.0, 0.4), (0.0, 0.5), (0.0, 0.6),
                                              (180.0, 0.2)]
    small = MapSpec(directions_deg=[0.0], magnitudes_mps=[0.3, 0.6, 1.8],
                    perturbation=PerturbationSpec(count=1, near_threshold_mps=0.0))
    result = run_map(small, progress=None)
    assert [(r["seed"], r["delta_v_mps"]) for r in result.rows] == [
        (-1, 0.3), (-1, 0.6), (-1, 1.8), (0, 0.6)]
