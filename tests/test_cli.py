"""Every CLI command and each bad-input path (one line on stderr, exit 2, nothing written)."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

import fxt_jax
from fxt_jax import Status
from fxt_jax.cli import build_parser, main
from fxt_jax.params import presets


def run(argv, capsys):
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def test_help_texts_explain_themselves(capsys):
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    for argv in (["--help"], ["simulate", "--help"], ["reproduce", "--help"], ["bound", "--help"]):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 0
        out = capsys.readouterr().out
        assert out.startswith(f"usage: fxt {argv[0] if len(argv) == 2 else ''}".rstrip())
        if len(argv) == 1:  # every command is listed with its one-line summary
            for command in sub._choices_actions:
                assert command.dest in out and command.help, command.dest
        else:  # every option of the command is listed, and each one says what it does
            for action in sub.choices[argv[0]]._actions:
                assert action.help, (argv[0], action.option_strings)
                assert all(opt in out for opt in action.option_strings), action.option_strings


def test_simulate_writes_npz_metrics_and_plot(tmp_path, capsys):
    out = tmp_path / "sim"
    rc, stdout, _ = run(
        [
            "simulate",
            "--preset",
            "paper-case1",
            "--set",
            "observer_damping=2.8284,2.8284",
            "--t1",
            "5",
            "--out",
            str(out),
        ],
        capsys,
    )
    assert rc == 0 and "settled" in stdout
    data = np.load(out / "trajectory.npz")
    assert data["x"].shape == (5001, 2) and {"t", "u", "chi_hat", "psi_hat"} <= set(data.files)
    m = json.loads((out / "metrics.json").read_text())
    assert m["metrics"]["status"] == "settled" and m["metrics"]["settling_time"] < 4.0
    assert set(m["metrics"]) >= {
        "settling_time",
        "effort",
        "peak_u",
        "status",
        "final_abs",
        "tail_max",
    }
    assert (out / "trajectory.png").stat().st_size > 10_000


def test_simulate_params_file_and_controller_override(tmp_path, capsys):
    from fxt_jax.params.files import save_json

    f = tmp_path / "p.json"
    save_json(presets.get("paper-case2-damped"), f, provenance={"note": "test"})
    rc, stdout, _ = run(
        [
            "simulate",
            "--params",
            str(f),
            "--controller",
            "finite-time",
            "--t1",
            "2",
            "--out",
            str(tmp_path / "o"),
        ],
        capsys,
    )
    assert rc == 0
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    # the run is case 2's parameter set under the finite-time controller, as the library gives
    expected = fxt_jax.summarize(
        presets.get("paper-case2-damped").replace(controller="finite-time"), t1=2.0
    )
    assert m["metrics"]["status"] == Status(int(expected.status)).label
    assert m["metrics"]["effort"] == pytest.approx(float(expected.effort), rel=1e-12)
    assert m["metrics"]["peak_u"] == pytest.approx(float(expected.peak_u), rel=1e-12)
    np.testing.assert_array_equal(np.load(tmp_path / "o" / "trajectory.npz")["x"][0], [-0.5, 1.5])


def test_simulate_float32_in_a_subprocess(tmp_path):
    out = tmp_path / "f32"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "fxt_jax.cli",
            "simulate",
            "--preset",
            "paper-case1-damped",
            "--t1",
            "1",
            "--dtype",
            "float32",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    assert np.load(out / "trajectory.npz")["x"].dtype == np.float32


def test_bound_text_and_json(capsys):
    rc, out, _ = run(["bound", "--preset", "paper-case1"], capsys)
    assert rc == 0 and "No settling-time bound" in out
    rc, out, _ = run(["bound", "--preset", "paper-case1", "--set", "gamma=6,6", "--json"], capsys)
    assert rc == 0 and json.loads(out)["T"] > 0


def test_reproduce_writes_report_and_figures(tmp_path, capsys):
    out = tmp_path / "rep"
    rc, stdout, _ = run(["reproduce", "--t1", "6", "--out", str(out)], capsys)
    assert rc == 0
    report = (out / "REPORT.md").read_text()
    assert "Paper's claims" in report and "damped observer" in report and "| 2 |" in report
    pngs = sorted(p.name for p in out.glob("fig*.png"))
    assert len(pngs) == 10 and pngs[0].startswith("fig02") and pngs[-1].startswith("fig11")
    m = json.loads((out / "metrics.json").read_text())["results"]
    assert m["case1/fixed-time, damped observer"]["settling_time"] < 4.0


BAD_INPUTS = [
    (["simulate", "--preset", "nope"], "unknown preset 'nope'"),
    (["simulate", "--params", "/no/such/file.json"], "cannot read parameter file"),
    (["simulate", "--preset", "paper-case1", "--set", "b=-0.7"], "b = -0.7 is out of range"),
    (["simulate", "--preset", "paper-case1", "--set", "psi=-1"], "psi = -1.0 is out of range"),
    (["simulate", "--preset", "paper-case1", "--set", "beta"], "expected KEY=VALUE"),
    (["simulate", "--preset", "paper-case1", "--set", "zeta=1"], "unknown key"),
    (["simulate", "--preset", "paper-case1", "--set", "gamma=1"], "expected 2 values"),
    (["simulate", "--preset", "paper-case1", "--dt", "0.3"], "does not divide"),
    (["simulate", "--preset", "paper-case1", "--eps", "0"], "--eps"),
    (["bound", "--preset", "paper-case1", "--eta0", "1.5"], "--eta0"),
]


@pytest.mark.parametrize("argv,message", BAD_INPUTS)
def test_bad_input_one_line_exit_2_no_output(tmp_path, capsys, argv, message):
    out = tmp_path / "never"
    rc, stdout, err = run(argv + (["--out", str(out)] if argv[0] == "simulate" else []), capsys)
    assert rc == 2
    assert message in err and err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()
    assert not [p for p in os.listdir(tmp_path) if p.startswith(".fxt-")]


def test_invalid_json_file(tmp_path, capsys):
    f = tmp_path / "bad.json"
    f.write_text("{oops")
    rc, _, err = run(["simulate", "--params", str(f), "--out", str(tmp_path / "o")], capsys)
    assert rc == 2 and "not valid JSON" in err and not (tmp_path / "o").exists()


def test_argparse_errors_exit_2(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["simulate"])
    assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "--preset", "paper-case1", "--controller", "lqr"])
    assert exc.value.code == 2
