"""Plants: the public API (register_plant, --plant-file, the checks at registration and at
x0), the built-in benchmark plants against the independent reference, and a user's plant
file through the commands."""

import json
import os
import textwrap
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
import reference
from test_reference import _compare

import fxt_jax
from fxt_jax.cli import main
from fxt_jax.params import presets, schema
from fxt_jax.plants import library as plant_library
from fxt_jax.plants import registry as plant_module
from fxt_jax.plants.plant import Plant, PlantError
from fxt_jax.plants.registry import register_plant

DOCS = Path(__file__).resolve().parents[1] / "docs"


@pytest.fixture
def registry():
    """The registry as it was: tests may add plants."""
    saved = dict(plant_module.PLANTS)
    yield plant_module.PLANTS
    plant_module.PLANTS.clear()
    plant_module.PLANTS.update(saved)


def _pendulum(name="test-pendulum", **changes):
    fields = dict(
        name=name,
        n=2,
        constants={"k": 2.0},
        drift=lambda x, c: jnp.stack([jnp.zeros_like(x[0]), -c["k"] * jnp.sin(x[0])]),
    )
    fields.update(changes)
    return Plant(**fields)


# --- the built-in plants against the reference ----------------------------------------------


@pytest.mark.parametrize("name", ["motor-arm", "duffing", "van-der-pol", "chain3"])
def test_builtin_plant_presets_match_reference(name):
    """motor-arm at dt = 1e-4: its current starts with x_3' ~ -2500 (g = 1 / (La D) = 20
    times a u of -134), a transient of a few ms in which RK4 at 5e-4 is off by 1.5e-4
    (1e-4: 1.2e-5); the settling times agree at every step (0.853 s at dt = 1e-3)."""
    p = presets.get(name)
    x0 = {3: [0.4, -0.3, 0.2], 2: [0.6, -0.4]}[p.n]
    dt, tol = (1e-4, 2e-5) if name == "motor-arm" else (5e-4, 1e-5)
    _compare(p.replace(x0=np.array(x0)), t1=4.0, dt=dt, tol_x=tol)


def test_step_gains_and_unseen_constants_match_reference():
    rng = np.random.default_rng(7)
    d = presets.as_dict("motor-arm")
    d.update(
        kappa=rng.uniform(0.5, 3.0, 3).tolist(),
        x0=rng.uniform(-0.3, 0.3, 3).tolist(),
        plant_constants={"B": float(rng.uniform(0.5, 1.5)), "tl_amp": 0.3, "v_omega": 2.0},
    )
    # larger step gains make the first milliseconds stiffer still: dt = 2e-5 (5e-4: 1.2e-2)
    _compare(schema.from_dict(d), t1=1.0, dt=2e-5)


def test_reference_plants_agree_with_the_library_right_hand_sides():
    """f + d and g of every built-in plant at random (t, x), against reference.plant_terms."""
    rng = np.random.default_rng(3)
    for name, plant in plant_module.PLANTS.items():
        if name not in {p.name for p in plant_library.BUILT_IN}:
            continue
        # the reference's arm has the paper's disturbance numbers written in (reference.py)
        fixed = ("d1_amp", "d2_amp", "d2_omega") if name == "one-link-arm" else ()
        c = {
            k: float(v) * (1.0 if k in fixed else float(rng.uniform(0.8, 1.2)))
            for k, v in plant.constants.items()
        }
        for _ in range(5):
            t, x = float(rng.uniform(0, 20)), rng.uniform(-2, 2, plant.n)
            fd, g = reference.plant_terms(name, c, t, x)
            cj = {k: jnp.asarray(v) for k, v in c.items()}
            mine = np.asarray(
                plant.drift(jnp.asarray(x), cj) + plant.disturbance(t, jnp.asarray(x), cj)
            )
            np.testing.assert_allclose(mine, fd, rtol=1e-12, atol=1e-12, err_msg=name)
            assert abs(float(plant.input_gain(cj)) - g) < 1e-12


def test_builtin_plants_have_the_origin_as_equilibrium():
    for plant in plant_library.BUILT_IN:
        assert np.all(plant_module.origin_offsets(plant) == 0.0), plant.name


# --- the registry and its checks -------------------------------------------------------------


def test_register_plant_makes_it_usable_by_name(registry):
    register_plant(_pendulum())
    first = registry["test-pendulum"]
    register_plant(first)  # the same object again: a no-op
    assert registry["test-pendulum"] is first
    d = {**presets.as_dict("paper-case1-damped"), "plant": "test-pendulum", "plant_constants": {}}
    p = schema.from_dict(d)
    traj = fxt_jax.simulate(p, t1=1.0, integrator="rk4")  # the plant is under test, not auto
    assert traj.x.shape == (1001, 2) and np.all(np.isfinite(np.asarray(traj.x)))


def test_a_name_clash_is_refused(registry):
    register_plant(_pendulum())
    with pytest.raises(PlantError, match="already registered"):
        register_plant(_pendulum())
    with pytest.raises(PlantError, match="already registered"):
        register_plant(_pendulum(name="one-link-arm"))


@pytest.mark.parametrize(
    "changes,message",
    [
        (dict(drift=lambda x, c: jnp.stack([x[0]])), r"drift returned shape \(1,\)"),
        (dict(disturbance=lambda t, x, c: jnp.zeros(3)), r"disturbance returned shape \(3,\)"),
        (
            dict(drift=lambda x, c: np.array([float(x[0]), 0.0])),
            "jax.numpy.*(ConcretizationTypeError|TracerArrayConversionError)",
        ),
        (dict(drift=lambda x, c: jnp.stack([x[0], c["missing"]])), "KeyError"),
        (dict(input_gain=lambda c: 0.0), "scalar > 0"),
        (dict(input_gain=lambda c: -1.0), "scalar > 0"),
        (dict(constants={"k": -2.0}, positive=("k",)), "default k = -2.0: > 0"),
        (dict(constants={"u_max": 1.0}), "scenario knobs"),
        (dict(positive="k"), "tuple of names"),
        (dict(n=0), "an integer in 1..16"),
        (dict(constants={"k": float("nan")}), "finite"),
        (dict(positive=("mass",)), "not in its constants"),
        (dict(name=" padded "), "non-empty name"),
    ],
)
def test_bad_plant_definitions_are_refused_naming_the_problem(registry, changes, message):
    with pytest.raises(PlantError, match=message):
        register_plant(_pendulum(**changes))
    assert "test-pendulum" not in registry


def test_a_plant_not_finite_at_x0_is_refused_when_the_set_is_read(registry):
    pole = lambda x, c: jnp.stack([jnp.zeros_like(x[0]), 1.0 / (x[0] - 0.5)])  # noqa: E731
    register_plant(_pendulum(drift=pole))
    d = {**presets.as_dict("paper-case1-damped"), "plant": "test-pendulum", "plant_constants": {}}
    with pytest.raises(fxt_jax.ParamError, match="drift is not finite at x0"):
        schema.from_dict({**d, "x0": [0.5, 0.5]})
    schema.from_dict({**d, "x0": [0.0, 0.5]})


def test_an_origin_that_is_no_equilibrium_warns(registry):
    shifted = _pendulum(disturbance=lambda t, x, c: jnp.stack([0.1 * jnp.sin(t + 1.0), 0.0 * t]))
    with pytest.warns(UserWarning, match="not an equilibrium"):
        register_plant(shifted)


def test_lists_of_another_order_name_the_plant_and_what_to_set():
    d = {**presets.as_dict("paper-case1-damped"), "plant": "motor-arm", "plant_constants": {}}
    with pytest.raises(fxt_jax.ParamError, match=r"plant 'motor-arm' has n = 3.*preset of order 3"):
        schema.from_dict(d)


# --- plant files -------------------------------------------------------------------------------

PLANT_FILE = textwrap.dedent(
    """
    import jax.numpy as jnp
    from fxt_jax import Plant

    def drift(x, c):
        return jnp.stack([jnp.zeros_like(x[0]), -c["k"] * jnp.sin(x[0]) - c["c"] * x[1]])

    SWING = Plant(name="file-swing", n=2, constants={"k": 3.0, "c": 0.3}, drift=drift,
                  disturbance=lambda t, x, c: jnp.stack([0.0 * t, 0.2 * jnp.sin(t)]))
    """
)


def test_load_plant_file_errors(tmp_path, registry):
    with pytest.raises(PlantError, match="no such file"):
        fxt_jax.load_plant_file(str(tmp_path / "none.py"))
    # a device or a folder exists: it is no Python file, not "no such file"
    with pytest.raises(PlantError, match="not a regular file .*expected a Python file"):
        fxt_jax.load_plant_file(os.devnull)
    with pytest.raises(PlantError, match="a folder; expected a Python file"):
        fxt_jax.load_plant_file(str(tmp_path))
    empty = tmp_path / "empty.py"
    empty.write_text("x = 1\n")
    with pytest.raises(PlantError, match="defines no fxt_jax.Plant"):
        fxt_jax.load_plant_file(str(empty))
    broken = tmp_path / "broken.py"
    broken.write_text("def (:\n")
    with pytest.raises(PlantError, match="importing it failed: SyntaxError"):
        fxt_jax.load_plant_file(str(broken))


def test_a_file_that_calls_register_plant_itself_is_accepted(tmp_path, registry):
    path = tmp_path / "own.py"
    path.write_text(
        "import jax.numpy as jnp\nfrom fxt_jax import Plant, register_plant\n"
        "register_plant(Plant(name='self-registered', n=2, constants={'k': 2.0},\n"
        "    drift=lambda x, c: jnp.stack([0.0 * x[0], -c['k'] * jnp.sin(x[0])])))\n"
    )
    (plant,) = fxt_jax.load_plant_file(str(path))
    assert plant.name == "self-registered" and registry["self-registered"] is plant


def test_step_gains_are_validated():
    d = presets.as_dict("chain3")
    with pytest.raises(fxt_jax.ParamError, match=r"kappa\[1\] = 0.0 is out of range"):
        schema.from_dict({**d, "kappa": [1.0, 0.0, 2.0]})
    with pytest.raises(fxt_jax.ParamError, match="kappa: expected 3 values"):
        schema.from_dict({**d, "kappa": [1.0, 2.0]})
    assert "kappa" not in presets.as_dict("paper-case1")  # optional: default 1, the paper
    np.testing.assert_array_equal(presets.get("paper-case1").kappa, [1.0, 1.0])


def test_set_kappa_from_the_command_line(tmp_path, capsys):
    argv = ["simulate", "--preset", "chain3", "--set", "kappa=1,3,5", "--t1", "1"]
    assert main([*argv, "--out", str(tmp_path / "k")]) == 0
    record = json.loads((tmp_path / "k" / "metrics.json").read_text())
    assert record["params"]["kappa"] == [1.0, 3.0, 5.0]
    # the gains reached the controller: the run is the library's with those gains
    gains = presets.get("chain3").replace(kappa=np.array([1.0, 3.0, 5.0]))
    expected = fxt_jax.summarize(gains, 1.0)
    assert record["metrics"]["effort"] == pytest.approx(float(expected.effort), rel=1e-12)
    assert main([*argv[:4], "kappa=1,-1,5", "--t1", "1", "--out", str(tmp_path / "b")]) == 2
    assert "kappa[1]" in capsys.readouterr().err and not (tmp_path / "b").exists()


def test_the_worked_example_file_registers_and_settles(registry):
    (plant,) = fxt_jax.load_plant_file(str(DOCS / "user-plant.py"))
    assert plant.name == "damped-pendulum"
    d = {**presets.as_dict("paper-case1-damped"), "plant": plant.name, "plant_constants": {}}
    s = fxt_jax.summarize(schema.from_dict(d), t1=10.0, integrator="rk4")
    assert int(s.status) == int(fxt_jax.Status.SETTLED)


def test_a_user_plant_file_runs_through_simulate_montecarlo_and_tune(tmp_path, capsys, registry):
    path = tmp_path / "swing.py"
    path.write_text(PLANT_FILE)
    common = [
        "--plant-file",
        str(path),
        "--preset",
        "paper-case1-damped",
        "--set",
        "plant=file-swing",
    ]
    assert main(["simulate", *common, "--t1", "2", "--out", str(tmp_path / "sim")]) == 0
    assert (tmp_path / "sim" / "metrics.json").exists()
    argv = [
        "montecarlo",
        *common,
        "--box",
        "1",
        "--n",
        "8",
        "--t1",
        "2",
        "--out",
        str(tmp_path / "mc"),
    ]
    assert main(argv) == 0
    summary = json.loads((tmp_path / "mc" / "summary.json").read_text())
    assert summary["fixed-time"]["count"] == 8
    out = tmp_path / "tuned.json"
    argv = ["tune", *common, "--box", "1", "--n", "4", "--steps", "2", "--t1", "2"]
    argv += ["--population", "0", "--selection", "0"]  # every run here at t1 = 2: one program
    # a 2-step run may settle none of its 4 held-out states: it is the file's plant name that
    # is checked here, so the set is accepted whatever the held-out check says
    rc = main([*argv, "--holdout-n", "4", "--out", str(out), "--accept-rejected"])
    assert rc == 0 and json.loads(out.read_text())["plant"] == "file-swing"
    capsys.readouterr()
    # the tuned set names its plant: without the file it is refused, with it accepted
    plant_module.PLANTS.pop("file-swing")
    assert main(["simulate", "--params", str(out), "--t1", "2", "--out", str(tmp_path / "s2")]) == 2
    assert "--plant-file" in capsys.readouterr().err
    argv = ["simulate", "--plant-file", str(path), "--params", str(out), "--t1", "2"]
    assert main([*argv, "--out", str(tmp_path / "s3")]) == 0


def test_plant_file_errors_exit_2_in_one_line(tmp_path, capsys, registry):
    bad = tmp_path / "bad.py"
    bad.write_text(
        "import numpy as np\nfrom fxt_jax import Plant\n"
        "P = Plant(name='np-plant', n=2, constants={}, drift=lambda x, c: np.sin(x))\n"
    )
    argv = ["simulate", "--plant-file", str(bad), "--preset", "paper-case1-damped"]
    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "np-plant" in err and "jax.numpy" in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_switching_plant_drops_the_old_plants_constants(tmp_path, capsys):
    """tuned-case1 carries the arm's constants (N, M, m, g, L): they must not reach duffing."""
    assert "N" in presets.as_dict("tuned-case1")["plant_constants"]
    argv = ["simulate", "--preset", "tuned-case1", "--set", "plant=duffing", "--t1", "1"]
    argv += ["--integrator", "rk4"]  # (what reaches the plant is under test, not auto)
    assert main([*argv, "--set", "plant_constants.F=0", "--out", str(tmp_path / "d")]) == 0
    constants = json.loads((tmp_path / "d" / "metrics.json").read_text())["params"][
        "plant_constants"
    ]
    assert constants["F"] == 0.0 and set(constants) == set(plant_module.PLANTS["duffing"].constants)


def test_montecarlo_and_falsifier_for_order_three(tmp_path, capsys):
    argv = ["montecarlo", "--preset", "motor-arm", "--box", "0.5", "--n", "6", "--t1", "3"]
    assert main([*argv, "--out", str(tmp_path / "mc")]) == 0
    assert (tmp_path / "mc" / "region.png").exists()
    argv = ["falsify", "--preset", "motor-arm", "--box", "0.5", "--budget", "32", "--t1", "3"]
    argv += ["--starts", "4"]
    assert main([*argv, "--out", str(tmp_path / "f")]) == 0
    assert "worst:" in capsys.readouterr().out
    found = json.loads((tmp_path / "f" / "falsify.json").read_text())
    assert found["evaluations"] <= 32
    worst = np.asarray(found["worst"]["x0"])
    assert worst.shape == (3,) and np.all(np.abs(worst) <= 0.5 + 1e-12)
