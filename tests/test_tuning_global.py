"""The tuner from its defaults: the cost's direction where nothing settles, the global phase,
and the curricula (tuning.global_phase, tuning.curriculum)."""

import numpy as np
import pytest

from fxt_jax.analysis.initial_states import Sampling, sample_initial_states
from fxt_jax.params import presets
from fxt_jax.params.schema import from_dict, to_dict
from fxt_jax.plants.registry import get_plant
from fxt_jax.sim.metrics import Status
from fxt_jax.sim.options import SimOptions
from fxt_jax.sim.scenario import load_spec
from tuning import curriculum, global_phase, selection, textbook
from tuning.config import TuneConfig
from tuning.gradient import value_and_forward_grad
from tuning.objective import Objective, loss
from tuning.space import PAPER_TUNE, from_unconstrained, keys_for, to_unconstrained


def _duffing():
    d = presets.as_dict("paper-case1-damped") | {"plant": "duffing", "plant_constants": {}}
    return from_dict(d)


STATES = sample_initial_states(Sampling("box", 3.0), 2, 8, 0)


def test_latin_hypercube_has_one_point_per_stratum_and_the_start_comes_first():
    u = global_phase.latin_hypercube(16, 5, seed=3)
    assert u.shape == (16, 5) and np.all((u >= 0) & (u < 1))
    for column in u.T:  # every axis: exactly one point in each of the 16 strata
        assert sorted(np.floor(column * 16).astype(int)) == list(range(16))
    base = presets.get("paper-case1-damped")
    zs, grid = global_phase.candidates(base, PAPER_TUNE, 16, seed=3)
    assert grid == ()  # the paper's laws have no textbook family
    start = to_unconstrained(base, PAPER_TUNE)
    for k in PAPER_TUNE:
        assert zs[k].shape[0] == 16
        np.testing.assert_array_equal(zs[k][0], start[k])
    psi = np.exp(zs["psi"][1:])
    assert np.all((psi >= 1e-3) & (psi <= 1e2)) and psi.max() / psi.min() > 100
    b = -1 / (1 + np.exp(-zs["b"][1:])) / base.n
    assert np.all((b > -1 / base.n) & (b < 0))


def test_a_baseline_population_holds_its_textbook_grid_after_the_start():
    from fxt_jax.params.baseline_sets import default_gains, textbook_gains

    base = presets.get("pid")
    names = keys_for(base, None)
    zs, grid = global_phase.candidates(base, names, 8, seed=3)
    assert len(grid) == 32 and grid[0] == "textbook w=3, r=0.5"
    assert all(v.shape[0] == 1 + 32 + 7 for v in zs.values())
    g = float(get_plant(base.plant).input_gain(base.plant_constants))
    # (s + 7)^2 (s + 14) on the arm, y'' = g u: kp = 245/g, kd = 28/g, ki = 686/g
    want = textbook_gains("pid", 2, g, w=7.0, r=2.0)
    np.testing.assert_allclose([want["kp"], want["kd"], want["ki"]], np.array([245, 28, 686]) / g)
    i = 1 + grid.index("textbook w=7, r=2")
    got = from_unconstrained(base, {k: v[i] for k, v in zs.items()})
    for k in names:
        assert float(got.gains[k]) == pytest.approx(want[k], rel=1e-12), k
    # at r = 1 (PID) and L = 4 w^2 (super-twisting) the family is the default gains, any order
    for n in (1, 3, 4):
        pid, sta = default_gains("pid", n, 2.0), default_gains("sta", n, 2.0)
        assert textbook_gains("pid", n, 2.0, w=5.0, r=1.0) == pytest.approx(pid)
        assert textbook_gains("sta", n, 2.0, w=5.0, L=100.0) == pytest.approx(sta)
    # super-twisting: k1 = 1.5 sqrt(L)/g, k2 = 1.1 L/g over its Lipschitz bound L
    sta = textbook_gains("sta", 2, 2.0, w=5.0, L=100.0)
    assert sta == pytest.approx({"c1": 5.0, "k1": 7.5, "k2": 55.0})
    assert textbook.candidates(presets.get("paper-case1"), PAPER_TUNE) == (None, ())


def test_curriculum_plans_a_growing_box_and_a_hardening_world():
    assert curriculum.radii(3.0) == [3.0] and curriculum.radii(100.0) == [3.0, 9.0, 27.0, 100.0]
    assert curriculum.stages(TuneConfig()) == [curriculum.Stage(3.0)]
    assert curriculum.stages(TuneConfig(curriculum=False, sampling=Sampling("box", 100.0))) == [
        curriculum.Stage(None)
    ]
    spec = load_spec("robust-arm")
    plan = curriculum.stages(TuneConfig(scenario=spec))
    assert [s.strength for s in plan] == [0.5, 1.0]
    nominal = presets.get("tuned-case1").plant_constants
    half = curriculum.ramped(spec, 0.5, nominal).knobs
    assert curriculum.ramped(spec, 1.0, nominal) is spec
    assert half["m"] == {"scale": [0.85, 1.15]}
    assert half["disturbance_scale"] == {"uniform": [0.5, 2.0]}
    lo, hi = half["d2_omega"]["log_uniform"]  # around the paper's 0.01, in logarithms
    assert lo == pytest.approx(0.01) and hi == pytest.approx(np.sqrt(0.01 * 2.0))
    assert half["u_max"] == 20.0 and half["control_period"] == 0.01


@pytest.mark.slow
def test_the_cost_points_towards_the_band_where_nothing_settles():
    """The paper's case-1 gains neither settle nor lose these Duffing states in 4 s: the
    settling surrogate sits at t1 and its gradient is nearly flat; the log-distance term's
    gradient is not, and it raises the observer gain of the actuated channel, the one that
    must cancel Duffing's forcing."""
    base = _duffing()
    z = to_unconstrained(base, PAPER_TUNE)
    states = sample_initial_states(Sampling("box", 1.0), 2, 8, 0)
    sim = SimOptions(t1=4.0, dt=2e-3)
    grads = {}
    for w in (0.0, 1.0):
        # without the effort term: only the settling surrogate (and the blow-up penalty) is left
        obj = Objective(sim=sim, distance_weight=w, effort_weight=0.0, checkpoint="none")

        def cost(zz, x, o=obj):
            return loss(zz, base, x, o)

        (value, (summary, _)), g = value_and_forward_grad(cost)(z, states)
        assert np.all(np.asarray(summary.status) == Status.NOT_SETTLED)
        assert np.isfinite(float(value))
        grads[w] = g
    flat = lambda g: np.concatenate([np.ravel(np.asarray(v)) for v in g.values()])  # noqa: E731
    g0, g1 = flat(grads[0.0]), flat(grads[1.0])
    assert np.all(np.isfinite(g1))
    direction = {k: np.asarray(grads[1.0][k]) - np.asarray(grads[0.0][k]) for k in PAPER_TUNE}
    assert np.linalg.norm(g1 - g0) > 2 * np.linalg.norm(g0)  # not flat
    # descent raises the observer gain of the actuated channel, where Duffing's forcing acts
    assert direction["delta"][1] < 0


@pytest.mark.slow
def test_the_global_phase_finds_a_settling_start_where_the_default_settles_nothing():
    base = _duffing()
    obj = Objective(sim=SimOptions(t1=4.0, dt=2e-3))
    phase = global_phase.search(base, PAPER_TUNE, obj, STATES, None, 16, seed=0)
    record = phase.record(len(STATES))
    assert record["start_settled"] == "0/8"  # the paper's gains settle none of them
    best = phase.final_index
    assert phase.best_index != 0 and phase.settled[best] == phase.settled.max() >= 6
    assert record["best_settled"] == f"{phase.settled[best]}/8"
    # 3 rounds of 16 candidates on 4 states (at least 4) over half the horizon, then 4
    # finalists on all 8, in whole-horizon equivalents
    assert phase.evaluations == round(3 * 16 * 4 * 0.5) + 4 * 8


TINY = TuneConfig(
    sampling=Sampling("box", 5.0),
    n=4,
    steps=2,
    holdout_n=4,
    holdout=SimOptions(t1=2.0),
    objective=Objective(sim=SimOptions(t1=1.0, dt=2e-3)),
    population=4,
)


@pytest.mark.slow
def test_a_curriculum_is_reproducible_resumes_by_stage_and_adds_up_its_budget(tmp_path):
    base = presets.get("paper-case1-damped")
    quiet = lambda line: None  # noqa: E731
    straight = curriculum.tune_curriculum(base, TINY, progress=quiet)
    assert [s["radius"] for s in straight.stages] == [3.0, 5.0]
    # budgets: the global phase in stage 1 only, every gradient step counted twice
    assert straight.budget["global_phase"] == straight.stages[0]["budget"]["global_phase"] > 0
    assert straight.stages[1]["budget"]["global_phase"] == 0
    assert straight.budget["gradient_phase"] == sum(
        s["budget"]["gradient_phase"] for s in straight.stages
    )
    assert straight.stages[1]["budget"]["gradient_phase"] == 2 * TINY.steps * TINY.n
    # the selection phase in every stage: its candidates on as many states as are held out
    assert straight.budget["selection_phase"] == 2 * TINY.selection * TINY.holdout_n
    assert straight.selection == straight.stages[1]["selection"]

    ckpt = str(tmp_path / "t.json.ckpt.npz")
    lines = []

    def stop_at_stage_two(line):
        lines.append(line)
        if line.startswith("curriculum stage 2/2"):
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        curriculum.tune_curriculum(base, TINY, checkpoint_path=ckpt, progress=stop_at_stage_two)
    assert curriculum.stage_files(ckpt) == [f"{ckpt}.stage1.json"]
    lines = []
    resumed = curriculum.tune_curriculum(
        base, TINY, checkpoint_path=ckpt, resume=True, progress=lines.append
    )
    assert any("stage 1 was finished before" in line for line in lines)
    assert not any(line.startswith("global phase") for line in lines)  # not run again
    assert to_dict(resumed.params) == to_dict(straight.params)  # the same seed, the same set


@pytest.mark.slow
def test_the_global_phase_scores_candidates_under_a_scenario():
    """Each state meets its own robust-arm draw (the scenario's structure stays static)."""
    import jax.numpy as jnp

    from fxt_jax.sim.scenario import draw, worlds

    base = presets.get("paper-case1-damped")
    spec = load_spec("robust-arm")
    values = draw(spec, get_plant(base.plant), base.plant_constants, len(STATES), 5)
    consts = {k: jnp.asarray(v) for k, v in values["constants"].items()}
    world = (spec, consts, worlds(values, 5, "float64"))
    obj = Objective(sim=SimOptions(t1=1.0, dt=2e-3))
    phase = global_phase.search(base, PAPER_TUNE, obj, STATES, world, 8, seed=1, rounds=1)
    assert phase.scores.size == 2 and np.all(np.isfinite(phase.scores))
    assert phase.scores[0] == pytest.approx(
        global_phase.search(base, PAPER_TUNE, obj, STATES, world, 1, seed=1).scores[0]
    )


def test_the_selection_phase_ranks_by_settled_states_first_and_keeps_the_gradient_best_on_ties():
    base = presets.get("adrc")  # the default gains settle the arm's states in about 1.5 s
    names = ("w_c", "w_o", "b0")
    start = to_unconstrained(base, names)
    slow = dict(start, w_c=start["w_c"] - np.log(10.0))  # a tenth of the bandwidth: too slow
    zs, labels = selection.candidates(slow, slow, start, 5, seed=0)
    assert labels == (*selection.FIXED, "perturbation 1", "perturbation 2")
    np.testing.assert_array_equal(zs["w_c"][2], start["w_c"])
    assert np.all(np.abs(zs["w_c"][3:] - slow["w_c"]) < 5 * selection.SPREAD)
    obj = Objective(sim=SimOptions(t1=3.0, dt=2e-3))
    out = selection.select(base, obj, zs, labels, STATES / 3, None, True)
    assert out.labels[out.index] == "the stage's start" and out.settled[out.index] == len(STATES)
    assert out.settled[0] < len(STATES) and out.evaluations == 5 * len(STATES)
    assert out.record()["chosen_settled"] == f"{len(STATES)}/{len(STATES)}"
    # identical candidates: the gradient phase's best (index 0) is kept
    same = {k: np.repeat(np.asarray(v)[None], 3, axis=0) for k, v in start.items()}
    tie = selection.select(base, obj, same, selection.FIXED, STATES / 3, None, True)
    assert tie.index == 0
    # a baseline's textbook grid joins whole: from a start that settles too slowly, its best
    # point wins (most settled, then the lowest cost of those)
    grid = textbook.candidates(base, names)
    zs, labels = selection.candidates(slow, slow, slow, 3, seed=0, grid=grid)
    assert labels[3:] == grid[1] and len(labels) == 3 + 30
    out = selection.select(base, obj, zs, labels, STATES / 3, None, True)
    assert out.labels[out.index].startswith("textbook w_c=")
    best = out.settled == out.settled.max()
    assert out.settled[out.index] == len(STATES) and out.scores[out.index] == out.scores[best].min()
