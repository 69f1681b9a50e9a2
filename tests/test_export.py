"""fxt export: the numpy Controller and the C header reproduce the JAX sampled-data loop.

Fast tier: the numpy Controller against the JAX loop (replayed measurements and closed with
the plant), the header's text, the golden file, and the command line's refusals. Slow tier
(tests/conftest.py SLOW): everything that compiles C -- the CLI export + check that CI runs,
the C controller closed with the plant for every controller kind, gcc/clang warning-free
compiles, two prefixes in one program, and the header driven by ``fxt simulate``'s states.
"""

import json
import os
import re
import shutil
import subprocess

import numpy as np
import pytest

from fxt_jax.cli import main
from fxt_jax.export import Controller, c_code, golden
from fxt_jax.export.closed_loop import close_loop
from fxt_jax.export.writer import write_export
from fxt_jax.params import presets
from fxt_jax.sim.options import SimOptions

TC = 0.01
M = 10  # periods of dt = 1e-3
SHORT = SimOptions(t1=5.0)


def run_cli(argv, capsys):
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def replay(controller, y, runs=None):
    """Controls and states (before each step) of ``controller`` fed the measurements ``y``."""
    runs = np.zeros(len(y), int) if runs is None else runs
    us, states, flags = [], [], []
    for j in range(len(y)):
        if j == 0 or runs[j] != runs[j - 1]:
            controller.reset(y[j])
        states.append(controller.state)
        us.append(controller.step(y[j]))
        flags.append(controller.saturated)
    return np.asarray(us), states, np.asarray(flags)


def max_norm_rel(a, b) -> float:
    """||a - b||_inf / ||b||_inf, the measure of the export's test program."""
    return float(np.max(np.abs(np.asarray(a) - b)) / np.max(np.abs(b)))


@pytest.fixture(scope="module")
def saturating():
    """tuned-case1 from x0 = [2, -2] with |u| <= 5: it saturates from the first periods."""
    p = presets.get("tuned-case1").replace(x0=np.array([2.0, -2.0]))
    (run,) = golden.golden_runs(p, TC, u_max=5.0, options=SHORT)
    traj, m = golden.sampled_run(p, TC, 5.0, options=SHORT)
    return p, run, traj


def test_numpy_controller_replays_the_jax_sampled_loop_to_1e12(saturating):
    p, run, _ = saturating
    assert m_saturated(run) and run.summary["status"] == "settled"
    us, states, flags = replay(Controller(p, TC, u_max=5.0), run.y)
    peak = np.max(np.abs(run.u))
    np.testing.assert_allclose(us, run.u, rtol=1e-12, atol=1e-12 * peak)
    np.testing.assert_array_equal(flags, run.saturated)
    for name in ("psi_hat", "phi", "chi_hat"):
        got = np.asarray([getattr(s, name) for s in states])
        want = getattr(run, name)
        # Psi_hat_1 integrates the small difference y - phi: a few more ulps than u
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12 * np.max(np.abs(want)))
    norms = np.asarray([[np.linalg.norm(t) for t in s.theta_hat] for s in states])
    np.testing.assert_allclose(norms, run.theta_norm, rtol=1e-10, atol=1e-14)
    f32, _, _ = replay(Controller(p, TC, u_max=5.0, dtype=np.float32), run.y)
    assert max_norm_rel(f32, run.u) < 1e-4


def m_saturated(run) -> bool:
    """The run saturates in its first 20 periods."""
    return bool(run.saturated[:20].any())


def test_numpy_controller_closed_with_the_plant_reproduces_the_run(saturating):
    p, run, traj = saturating
    loop = close_loop(Controller(p, TC, u_max=5.0), p, TC, SHORT)
    assert loop.status == run.summary["status"]
    assert abs(loop.settling_time - run.summary["settling_time"]) <= TC
    np.testing.assert_allclose(loop.x, np.asarray(traj.x), rtol=0, atol=1e-9)
    assert max_norm_rel(loop.u, np.asarray(traj.u)) < 1e-9


def test_golden_file_round_trips_every_float64(saturating, tmp_path):
    _, run, _ = saturating
    path = tmp_path / "golden.txt"
    path.write_text(golden.to_text([run, run._replace(label="again")], ["a header line"]))
    back = golden.read_text(path)
    assert len(back["t"]) == 2 * len(run.t) and set(back["run"]) == {0, 1}
    for name in ("t", "y", "u", "saturated", "psi_hat", "phi", "chi_hat", "theta_norm"):
        np.testing.assert_array_equal(back[name][: len(run.t)], getattr(run, name))


@pytest.mark.parametrize("controller", ["fixed-time", "finite-time"])
def test_header_is_plain_c99_and_the_prefix_renames_every_symbol(controller):
    p = presets.get("chain3").replace(controller=controller, rules="grid")
    text = c_code.header(p, TC, u_max=20.0, prefix="arm", source="/tmp/fxt_set.json")
    assert re.findall(r"#include\s*\S+", text) == ["#include <math.h>"]
    for word in ("malloc", "free(", "printf", "FILE", "extern"):
        assert word not in text, word
    # no globals: every object with static storage is inside a function (indented)
    assert all(line.startswith("    ") for line in text.splitlines() if "static const" in line)
    code = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    assert not re.search(r"\bfxt_|\bFXT_", code), "a symbol kept the default prefix"
    assert "arm_step(" in code and "ARM_N 3" in code and "ARM_GRID_RULES 1" in code
    assert f"ARM_FIXED_TIME {int(controller == 'fixed-time')}" in code
    assert "/tmp/fxt_set.json" in text  # a value is never renamed
    with pytest.raises(Exception, match="prefix"):
        c_code.header(p, TC, prefix="9lives")


def _fake_export(folder):
    folder.mkdir()
    manifest = {"prefix": "fxt", "real": "double", "files": {}, "n": 2, "rules": [5, 5]}
    (folder / "export.json").write_text(json.dumps(manifest))
    return str(folder)


def test_check_without_a_compiler_exits_2_with_a_clear_message(tmp_path, capsys, monkeypatch):
    folder = _fake_export(tmp_path / "exp")
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    rc, out, err = run_cli(["export", "--check", folder], capsys)
    assert rc == 2 and out == "" and len(err.strip().splitlines()) == 1
    assert "no C compiler found" in err


@pytest.mark.parametrize(
    "argv,message",
    [
        (["--preset", "tuned-case1"], "--control-period TC is required"),
        (["--preset", "tuned-case1", "--control-period", "0.0105"], "--control-period 0.0105"),
        (["--preset", "tuned-case1", "--control-period", "-1"], "--control-period"),
        (["--preset", "tuned-case1", "--control-period", "0.01", "--u-max", "0"], "--u-max"),
        (["--preset", "tuned-case1", "--control-period", "0.01", "--prefix", "9x"], "--prefix"),
        (["--preset", "tuned-case1", "--control-period", "0.01", "--no-anti-windup"], "--u-max"),
        (["--preset", "tuned-case1", "--control-period", "0.01", "--t1", "5.005"], "--t1"),
        (["--control-period", "0.01"], "--preset NAME or --params FILE"),
        (["--preset", "nope", "--control-period", "0.01"], "--preset"),
    ],
)
def test_export_bad_input_one_line_exit_2_nothing_written(tmp_path, capsys, argv, message):
    out = tmp_path / "exp"
    rc, stdout, err = run_cli(["export", *argv, "--out", str(out)], capsys)
    assert rc == 2 and stdout == "" and len(err.strip().splitlines()) == 1, err
    assert message in err and err.startswith("fxt export: error:"), err
    assert not out.exists()


def test_export_refuses_a_full_folder_and_check_refuses_what_is_not_an_export(tmp_path, capsys):
    full = tmp_path / "full"
    full.mkdir()
    (full / "keep.txt").write_text("mine")
    argv = ["export", "--preset", "tuned-case1", "--control-period", "0.01", "--out", str(full)]
    rc, _, err = run_cli(argv, capsys)
    assert rc == 2 and "--force" in err and (full / "keep.txt").read_text() == "mine"
    for argv, message in (
        (["--check", str(full)], "not an fxt export folder"),
        (["--check", str(tmp_path / "none")], "no such folder"),
        (["--check", str(full), "--preset", "tuned-case1"], "takes no --preset"),
        (["--check", str(full), "--steps", "0"], "--steps"),
        # more timed steps than the timing program can hold is bad input naming --steps
        (["--check", str(full), "--steps", str(10**12)], "--steps 1000000000000: must be in [1,"),
        (["--check", str(full), "--prefix", ""], "takes no --prefix"),
    ):
        rc, _, err = run_cli(["export", *argv], capsys)
        assert rc == 2 and message in err and len(err.strip().splitlines()) == 1, err


# --- slow: compiling C ----------------------------------------------------------------------


def compilers():
    found = [shutil.which(c) for c in ("gcc", "clang")]
    return [c for c in found if c] or [shutil.which("cc")]


def test_cli_export_and_check_tuned_case1_double_and_float(tmp_path, capsys):
    out = str(tmp_path / "tuned-case1")
    argv = ["export", "--preset", "tuned-case1", "--control-period", "0.01", "--u-max", "20"]
    rc, stdout, err = run_cli([*argv, "--out", out], capsys)
    assert rc == 0, err
    files = sorted(os.listdir(out))
    assert files == sorted(
        [
            "README.md",
            "export.json",
            "fxt_controller.h",
            "golden.txt",
            "test_fxt_controller.c",
            "time_fxt_controller.c",
        ]
    )
    manifest = json.loads(open(os.path.join(out, "export.json")).read())
    assert any(r["saturated_periods"] > 0 for r in manifest["runs"]), "no saturation episode"
    for real, tolerance in (("double", 1e-9), ("float", 1e-4)):
        rc, stdout, err = run_cli(["export", "--check", out, "--real", real], capsys)
        assert rc == 0, err
        found = re.search(r"max relative difference (\S+) \(u\), (\S+) \(state\)", stdout)
        assert found and max(float(found[1]), float(found[2])) <= tolerance, stdout
        assert re.search(r"ns per step min \d+ / median \d+ / max \d+ over 100000", stdout)
        assert "fraction of the period" in stdout and "no warnings" in stdout
    # a golden control off by 1e-6 of the peak fails the test: exit 1, one line
    path = os.path.join(out, "golden.txt")
    lines = open(path).read().splitlines()
    row = next(i for i, line in enumerate(lines) if line.startswith("1 ") and " 20 1 " in line)
    cells = lines[row].split()
    cells[4] = repr(float(cells[4]) * (1 + 1e-6))  # u of order n = 2: run t y1 y2 u
    lines[row] = " ".join(cells)
    open(path, "w").write("\n".join(lines) + "\n")
    rc, stdout, err = run_cli(["export", "--check", out], capsys)
    assert rc == 1 and "golden test failed" in err and len(err.strip().splitlines()) == 1, err
    # a header that does not compile: exit 1 naming the compiler's first complaint
    header = os.path.join(out, "fxt_controller.h")
    open(header, "a").write("static void unused_function(void) {}\n")  # -Wunused-function
    rc, stdout, err = run_cli(["export", "--check", out], capsys)
    assert rc == 1 and "refused test_fxt_controller.c" in err, err


KINDS = {
    "tuned-case1": ("tuned-case1", {}, [2.0, -2.0], 5.0, True),
    "tuned-robust-arm": ("tuned-robust-arm", {}, None, 20.0, True),
    "finite-time": ("tuned-case1", {"controller": "finite-time"}, [2.0, -2.0], 5.0, True),
    "chain3": ("chain3", {}, None, 20.0, True),
    "grid-rules": ("paper-case1-damped", {"rules": "grid"}, [1.0, -1.0], 8.0, True),
    "no-anti-windup": ("tuned-case1", {}, [2.0, -2.0], 5.0, False),
    "no-limit": ("tuned-case1", {}, None, None, True),
}


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_c_controller_closed_with_the_plant_reproduces_the_jax_run(kind, tmp_path):
    from fxt_jax.export.check import CController, check_export

    name, changes, x0, u_max, anti_windup = KINDS[kind]
    p = presets.get(name).replace(**changes)
    if x0 is not None:
        p = p.replace(x0=np.asarray(x0))
    done = write_export(tmp_path / kind, p, TC, u_max=u_max, anti_windup=anti_windup, options=SHORT)
    first = done.runs[0]
    if u_max is not None:
        assert any(r.saturated.any() for r in done.runs), "the golden runs never saturate"
    traj, _ = golden.sampled_run(p, TC, u_max, anti_windup, options=SHORT)
    numpy_u, _, _ = replay(Controller(p, TC, u_max, anti_windup), first.y)
    assert max_norm_rel(numpy_u, first.u) < 1e-12
    for real, tolerance in (("double", 1e-9), ("float", 1e-4)):
        result = check_export(tmp_path / kind, real, timing=False)
        assert result.test.passed and result.test.max_rel_u <= tolerance, result.test.line
        loop = close_loop(CController(tmp_path / kind, real), p, TC, SHORT)
        assert loop.status == first.summary["status"], (real, loop.status)
        assert abs(loop.settling_time - first.summary["settling_time"]) <= TC
        assert max_norm_rel(loop.u, np.asarray(traj.u)) <= tolerance, real


@pytest.mark.parametrize("compiler", compilers(), ids=os.path.basename)
def test_header_compiles_warning_free_and_two_prefixes_share_a_program(compiler, tmp_path):
    from fxt_jax.export.check import CFLAGS

    strict = ("-Wshadow", "-Wconversion", "-Wdouble-promotion", "-Wfloat-equal", "-Wundef")
    p_arm = presets.get("tuned-case1")
    p_chain = presets.get("chain3").replace(controller="finite-time")
    (tmp_path / "fxt_controller.h").write_text(c_code.header(p_arm, TC, u_max=20.0))
    (tmp_path / "chain_controller.h").write_text(
        c_code.header(p_chain, 0.005, real="float", prefix="chain")
    )
    (tmp_path / "main.c").write_text(
        """#include <stdio.h>
#include "fxt_controller.h"
#include "chain_controller.h"
int main(void) {
    fxt_controller a; chain_controller b;
    FXT_REAL ya[FXT_N] = {0.5, -1.5}; CHAIN_REAL yb[CHAIN_N] = {0.1f, 0.0f, 0.0f};
    fxt_init(&a, ya); chain_init(&b, yb);
    printf("%.17g %.9g\\n", (double)fxt_step(&a, ya), (double)chain_step(&b, yb));
    return 0;
}
"""
    )
    for use_float in (0, 1):
        cmd = [compiler, *CFLAGS, *strict, f"-DFXT_USE_FLOAT={use_float}", "-I", str(tmp_path)]
        exe = tmp_path / f"main{use_float}"
        done = subprocess.run(
            [*cmd, str(tmp_path / "main.c"), "-o", str(exe), "-lm"], capture_output=True, text=True
        )
        assert done.returncode == 0 and done.stderr == "", done.stderr
        values = [float(v) for v in subprocess.check_output([str(exe)], text=True).split()]
        first_u = Controller(p_arm, TC, 20.0)
        first_u.reset([0.5, -1.5])
        chain = Controller(p_chain, 0.005, dtype=np.float32)
        chain.reset([0.1, 0.0, 0.0])
        assert values[0] == pytest.approx(
            first_u.step([0.5, -1.5]), rel=1e-12 if not use_float else 1e-5
        )
        assert values[1] == pytest.approx(chain.step([0.1, 0.0, 0.0]), rel=1e-5)


def test_driving_the_header_with_fxt_simulate_states_reproduces_its_controls(tmp_path, capsys):
    from fxt_jax.export.check import CController

    common = ["--preset", "tuned-case1", "--set", "x0=2,-2", "--control-period", "0.01"]
    rc, _, err = run_cli(
        ["simulate", *common, "--u-max", "5", "--t1", "5", "--out", str(tmp_path / "sim")], capsys
    )
    assert rc == 0, err
    rc, _, err = run_cli(
        ["export", *common, "--u-max", "5", "--t1", "5", "--out", str(tmp_path / "exp")], capsys
    )
    assert rc == 0, err
    data = np.load(tmp_path / "sim" / "trajectory.npz")
    y, u = data["x"][::M], data["u"][::M]  # at the period starts: the sample and its control
    assert np.any(np.abs(u) == 5.0)
    for real, tolerance in (("double", 1e-9), ("float", 1e-4)):
        got, _, _ = replay(CController(tmp_path / "exp", real), y)
        assert max_norm_rel(got, u) <= tolerance, real


def test_a_set_that_diverges_at_the_period_is_refused_and_nothing_written(tmp_path, capsys):
    out = tmp_path / "exp"
    argv = ["export", "--preset", "chain3", "--set", "x0=0.6,0,0", "--control-period", "0.01"]
    rc, stdout, err = run_cli([*argv, "--u-max", "20", "--out", str(out)], capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "diverges at" in err, err
    assert not out.exists()
