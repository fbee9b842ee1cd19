"""The paper's figures, regenerated: their claims, against the paper's numbers.

Runs in test mode (BALANCE_MPC_TEST_MODE, set by conftest): coarser velocity grids and
looser bisection, the same claims.
"""

import json

import numpy as np
import pytest

from balance_mpc.diagrams import figures as F
from balance_mpc.diagrams import reduced_model as R

PAPER = F.PAPER


@pytest.fixture(scope="module")
def fig1():
    return F.fig1()


@pytest.fixture(scope="module")
def fig2_run():
    """Fig 2, with the lines it reported and the number of Diagrams it built."""
    builds, lines = [], []
    real = R.MakeReducedModelSimulation

    def counting(*args, **kwargs):
        builds.append(1)
        return real(*args, **kwargs)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(R, "MakeReducedModelSimulation", counting)
        mp.setattr(F, "MakeReducedModelSimulation", counting, raising=False)
        f = F.fig2(progress=lines.append)
    return f, lines, len(builds)


@pytest.fixture(scope="module")
def fig2(fig2_run):
    return fig2_run[0]


@pytest.fixture(scope="module")
def fig3():
    return F.fig3()


@pytest.fixture(scope="module")
def fig5():
    return F.fig5()


def test_fig1_no_penalty_prefers_ever_shorter_steps(fig1):
    """Fig 1, no penalty: the optimal cost decreases strictly toward short steps (over
    the feasible durations; only the longest ones, whose first step cannot reach the
    CoM, are infeasible)."""
    c = fig1.costs["none"]
    ok = np.isfinite(c)
    assert ok[:10].all() and np.all(ok[:np.argmin(ok) if not ok.all() else len(ok)])
    assert np.all(np.diff(c[ok]) > 0)
    assert fig1.argmin_s["none"] == fig1.durations_s[0]


def test_fig1_penalty_gives_an_interior_minimum(fig1):
    """Fig 1, with the penalty: an interior minimum, which moves to longer steps as
    alpha3 falls (a stronger penalty); alpha3 = 300 within 0.05 s of the paper's
    0.23 s."""
    d = fig1.durations_s
    for k in ("1000", "300", "100", "10"):
        assert d[0] < fig1.argmin_s[k] < d[-1], k
    order = [fig1.argmin_s[k] for k in ("1000", "300", "100", "10")]
    assert all(a <= b for a, b in zip(order, order[1:])) and order[-1] > order[0]
    assert fig1.argmin_s["300"] == pytest.approx(PAPER["fig1"]["optimal_step_duration_s"],
                                                 abs=0.05)


def test_fig2_limits_match_the_paper(fig2):
    """Fig 2: largest recoverable post-impact CoM velocity without stepping is
    0.37 +- 0.03 m/s with the ankle alone and 0.55 +- 0.07 m/s with ankle and hip."""
    assert fig2.ankle_only_limit_mps == pytest.approx(0.37, abs=0.03)
    assert fig2.ankle_hip_limit_mps == pytest.approx(0.55, abs=0.07)
    assert fig2.ankle_hip_limit_mps > fig2.ankle_only_limit_mps + 0.05


def test_fig2_ankle_saturates_before_the_hip_rises(fig2):
    """Fig 2: the peak ankle torque rises with the push until it saturates at the CoP
    limit (m g times the toe's reach); where it first saturates the hip torque is
    still below 5 % of tau_max; the hip torque then grows with the push."""
    c = fig2.ankle_hip
    rec = np.array(c["recovered"])
    ankle = np.array(c["peak_ankle_Nm"])[rec]
    hip = np.array(c["peak_hip_Nm"])[rec]
    limit = fig2.ankle_torque_limit_Nm
    assert np.all(np.diff(ankle) >= -1e-6) and np.all(ankle <= limit * 1.01)
    sat = int(np.argmax(ankle >= 0.99 * limit))
    assert ankle[sat] >= 0.99 * limit and sat > 0
    assert hip[sat] < 0.05 * 190.0
    assert np.all(np.diff(hip[sat:]) > 0) and hip[-1] > 5 * max(hip[sat], 1.0)
    assert np.all(np.array(fig2.ankle_only["peak_hip_Nm"]) < 1e-6)  # trunk locked


def test_fig3_stepping_onsets(fig3, fig2):
    """Fig 3 (steps of 0.3 s, every planned step taken): without penalty a step is
    taken even for the smallest push; alpha3 = 1000 starts stepping (>= 1 cm) below
    the ankle-only limit; alpha3 = 10 only near the ankle+hip limit (within 0.07 m/s);
    onsets are ordered none < 1000 <= 300 < 10."""
    o = fig3.onset_mps
    assert fig3.step_length_m["none"][0] > 0.002      # at the smallest push
    assert np.all(np.diff(fig3.step_length_m["none"]) > 0)
    assert o["1000"] < fig2.ankle_only_limit_mps
    assert abs(o["10"] - fig2.ankle_hip_limit_mps) < 0.07
    assert o["none"] < o["1000"] <= o["300"] < o["10"]


def test_fig3_lengths_are_ordered(fig3):
    """Fig 3: at every velocity, step lengths are ordered none >= 1000 >= 300 >= 10
    (to 5 mm)."""
    L = {k: np.array(v) for k, v in fig3.step_length_m.items()}
    for a, b in (("none", "1000"), ("1000", "300"), ("300", "10")):
        assert np.all(L[a] >= L[b] - 0.005), (a, b, L[a], L[b])


def test_fig5_recovery(fig5):
    """Fig 5: the push of 1.5 m g for 0.05 s is recovered; the trunk stays within its
    bounds and ends bent forward; the CoP sits at the toes most of the braking phase;
    the feet end grouped side by side."""
    assert fig5.result.recovered, fig5.result.verdict
    assert fig5.final_trunk_angle_rad > 0.3
    assert fig5.cop_at_toes_fraction > 0.5
    assert fig5.feet_grouped and fig5.grouping[-1]


def test_figures_json(tmp_path, fig1, fig2, fig3, fig5):
    """figures.json carries our headline numbers and the paper's under "paper"."""
    data = F.headline(fig1, fig2, fig3, fig5)
    path = tmp_path / "figures.json"
    path.write_text(json.dumps(data))
    back = json.loads(path.read_text())
    assert back["fig1"]["alpha3"] == 300 and back["fig1"]["optimal_step_duration_s"] > 0
    assert set(back["fig3"]["onset_mps"]) == {"none", "10", "300", "1000"}
    assert back["fig5"]["recovered"] is True
    assert back["paper"]["fig2"] == {"ankle_only_limit_mps": 0.37,
                                     "ankle_hip_limit_mps": 0.55}
    for k in ("fig1", "fig2", "fig3", "fig5"):
        assert k in back["paper"]


def test_fig2_reports_each_run_and_builds_one_diagram_per_curve(fig2_run):
    """Fig 2 reports its progress run by run (a line per velocity of the scan, k/n,
    then per bisection run), and its closed-loop runs of each curve share one Diagram:
    2 built for 2 curves (a Diagram of Python systems is never freed, so one per run
    held 4.3 GB by the end of `balance-mpc figures`)."""
    f, lines, builds = fig2_run
    n = len(f.velocities_mps)
    for curve in ("ankle only", "ankle hip"):
        mine = [line for line in lines if f"fig2: {curve}: v = " in line]
        assert [line.split("(")[-1] for line in mine[:n]] == [f"{k}/{n})"
                                                              for k in range(1, n + 1)]
        assert len(mine) > n and all("bisection, run" in line for line in mine[n:])
    assert builds == 2


def test_plots_leave_the_backend_alone_and_name_the_step_lines(fig5):
    """Plotting keeps pyplot's backend (a notebook's inline stays inline): after
    plot_fig5 it is still the one set before. Fig 5's lift-off (solid) and touch-down
    (dashed) lines are in its legend, once per foot and kind."""
    import matplotlib
    before = matplotlib.get_backend()
    matplotlib.use("svg")
    try:
        fig = F.plot_fig5(fig5)
        assert matplotlib.get_backend() == "svg"
    finally:
        matplotlib.use(before)
    names = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    feet = {"left" if s.foot == 0 else "right" for s in fig5.result.steps}
    for foot in feet:
        assert names.count(f"{foot} foot lift-off") == 1
        assert names.count(f"{foot} foot touch-down") == 1
