"""The contract with a user who types something wrong: exit 0 or 2, one line, no traceback,
no NaN or Infinity in any JSON written, nothing written on exit 2, nothing lost."""

import argparse
import json
import os
import signal
import stat
import subprocess
import sys
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from test_tuning import TUNE_FAILS  # a start whose tuned set is rejected

from fxt_jax.cli import main
from fxt_jax.params import presets


def strict_json(path):
    """Parse ``path`` refusing NaN/Infinity (what a strict JSON reader does)."""

    def refuse(name):
        raise ValueError(f"{path}: {name} is not JSON")

    return json.loads(open(path, encoding="utf-8").read(), parse_constant=refuse)


def call(argv, capsys):
    """(exit status, stdout, stderr) of one in-process command; argparse errors included."""
    try:
        rc = main(argv)
    except SystemExit as exc:
        rc = exc.code
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return rc, out, err


def refused(argv, capsys, tmp_path, needle):
    rc, _, err = call(argv, capsys)
    assert rc == 2, err
    assert needle in err and err.count("\n") == 1, err
    assert not [p for p in os.listdir(tmp_path) if p not in ("params.json", "block")], os.listdir(
        tmp_path
    )


# --- 1. decoding -------------------------------------------------------------------------------

HOSTILE_FILES = {
    "latin1": '{"plant": "bras articul\xe9"}'.encode("latin-1"),
    "deep": b"[" * 100_000 + b"]" * 100_000,
    "huge_int": json.dumps({**presets.as_dict("paper-case1"), "psi": 0})
    .replace('"psi": 0', '"psi": ' + "9" * 400)
    .encode(),
    "nan": json.dumps(presets.as_dict("paper-case1"))
    .replace('"psi": 0.0625', '"psi": NaN')
    .encode(),
    "empty": b"",
    "binary": bytes(range(256)) * 4,
    "array": b"[1, 2, 3]",
    "schema_true": json.dumps({**presets.as_dict("paper-case1"), "schema": True}).encode(),
    "duplicate_key": json.dumps(presets.as_dict("paper-case1"))
    .replace('"psi": 0.0625', '"psi": 0.0625, "psi": 5.0')
    .encode(),
}


@pytest.mark.parametrize("name", sorted(HOSTILE_FILES))
def test_any_bytes_as_a_parameter_file_give_one_line(tmp_path, capsys, name):
    f = tmp_path / "params.json"
    f.write_bytes(HOSTILE_FILES[name])
    refused(
        ["simulate", "--params", str(f), "--t1", "0.1", "--out", str(tmp_path / "o")],
        capsys,
        tmp_path,
        "params.json",
    )


# --- 2. sizes and horizons, 3. every flag ------------------------------------------------------

BAD_FLAGS = [
    (["simulate", "--preset", "paper-case1", "--t1", "inf"], "--t1"),
    (["simulate", "--preset", "paper-case1", "--dt", "1e-300"], "--dt"),
    (["simulate", "--preset", "paper-case1", "--t1", "1e9"], "--t1 1e9: must be in"),
    (["simulate", "--preset", "paper-case1", "--t1", "1e9", "--dt", "1e-3"], "--dt"),
    (["simulate", "--preset", "paper-case1", "--eps", "nan"], "--eps"),
    (["simulate", "--preset", "paper-case1", "--set", "x0=1,,2"], "x0"),
    (["simulate", "--preset", "paper-case1", "--set", "psi=1", "--set", "psi=2"], "twice"),
    (["simulate", "--preset", "paper-case1", "--set", "plant_constants.m=-1"], "m > 0"),
    (["simulate", "--preset", "paper-case1", "--set", "plant_constants.L=0"], "L > 0"),
    (["montecarlo", "--preset", "paper-case1", "--n", "1000000000"], "--n"),
    (["montecarlo", "--preset", "paper-case1", "--grid", "3,100000"], "--grid 100000: N = "),
    (["montecarlo", "--preset", "paper-case1", "--box", "inf"], "--box"),
    (["montecarlo", "--preset", "paper-case1", "--bins", "-3"], "--bins"),
    (["montecarlo", "--preset", "paper-case1", "--chunk", "0"], "--chunk"),
    (["montecarlo", "--preset", "paper-case1", "--seed=-1"], "--seed"),
    (["montecarlo", "--preset", "paper-case1", "--perturb", "m=0.2,m=0.5"], "twice"),
    (["montecarlo", "--preset", "paper-case1", "--ball", "2,nan"], "--ball"),
    (["reproduce", "--t1", "0"], "--t1"),
    (["reproduce", "--dt", "-1"], "--dt"),
    (["tune", "--lr", "inf"], "--lr"),
    (["tune", "--effort-weight", "inf"], "--effort-weight"),
    (["tune", "--patience", "-1"], "--patience"),
    (["tune", "--temperature", "0"], "--temperature"),
    (["tune", "--cvar-alpha", "2"], "--cvar-alpha"),
    (["tune", "--seed=-1"], "--seed"),
    (["tune", "--gradient", "reverse", "--n", "100000", "--t1", "100"], "memory"),
    (["tune", "--out", "t.png"], ".json"),
    (["tune", "--sweep", "1e-3,0.001"], "repeated"),
    (["tune", "--holdout-integrator", "adaptive", "--dtype", "float32"], "--holdout-integrator"),
    (["bound", "--preset", "paper-case1", "--eta0", "nan"], "--eta0"),
    # the second pass: the flag that was typed, the rule that applies
    (["region", "--preset", "paper-case1", "--r-max", "inf"], "--r-max inf: must be finite"),
    (["region", "--preset", "paper-case1", "--tol", "0"], "--tol 0: must be > 0"),
    (["region", "--preset", "paper-case1", "--r-max", "1e300", "--tol", "1"], "bisection"),
    (["region", "--preset", "paper-case1", "--tol", "10"], "--tol 10: must be < r_max = 10"),
    (["tune", "--sweep", "1e-3,nan"], "--sweep 1e-3,nan: weight nan"),
    (["tune", "--sweep", "1e-3,-1"], "--sweep 1e-3,-1: weight -1"),
    (["tune", "--sweep", "1e-3,1e-2", "--effort-weight", "1"], "give one"),
    (["simulate", "--preset", "paper-case1", "--control-period", "0"], "--control-period 0: must"),
    (["simulate", "--preset", "paper-case1", "--no-anti-windup"], "--no-anti-windup: has no"),
    (["simulate", "--preset", "paper-case1", "--u-max", "-1"], "--u-max -1: must be > 0"),
    (
        ["montecarlo", "--preset", "paper-case1", "--scenario", "robust-arm", "--u-max", "0"],
        "--u-max",
    ),
    (["falsify", "--preset", "paper-case1", "--budget", "10", "--starts", "4"], "[16, 10000000]"),
    (["falsify", "--preset", "paper-case1", "--budget", "0"], "[64, 10000000] for 16 starts"),
    (["compare", "tuned-case1", "tuned-case1"], "SET 'tuned-case1' is named twice"),
    (["compare", "tuned-case1", "duffing"], "SET duffing: is for plant 'duffing'"),
    # no prefix matching: --set is not --settle, --bud is not --budget
    (["compare", "--set", "psi=1", "tuned-case1"], "unknown flag --set"),
    (
        ["falsify", "--preset", "paper-case1", "--bud", "64"],
        "unknown flag --bud; did you mean --budget?",
    ),
    # an unknown flag is named, also before the command and when a value follows it
    (
        ["montecarlo", "--preset", "paper-case1", "--pre", "x"],
        "unknown flag --pre; did you mean --preset?",
    ),
    (["--coord", "x", "simulate"], "unknown flag --coord; did you mean --coordinator?"),
    (["--vers"], "unknown flag --vers; did you mean --version?"),
    # a single-valued flag given twice is refused (--set stays repeatable)
    (["montecarlo", "--preset", "paper-case1", "--n", "5", "--n", "6"], "--n given twice"),
    (["simulate", "--preset", "paper-case1", "--preset", "paper-case2"], "--preset given twice"),
    # the third pass
    (["tune", "--sweep", ""], "--sweep '': expected comma-separated effort weights"),
    (["tune", "--temperature", "0.5"], "--temperature: only with --aggregate softmax"),
    (["tune", "--aggregate", "softmax", "--cvar-alpha", "0.5"], "--cvar-alpha: only with"),
    (
        ["tune", "--free-damping", "--tune", "psi,ell"],
        "--free-damping: applies only to the paper's laws with delta tuned (delta is not among",
    ),
    (
        ["montecarlo", "--preset", "paper-case1", "--controller", "finite-time"]
        + ["--compare-finite-time"],
        "--compare-finite-time: runs the finite-time law beside the fixed-time one; with "
        "--controller finite-time",
    ),
    (
        ["montecarlo", "--preset", "pid", "--compare-finite-time"],
        "--compare-finite-time: runs the finite-time law beside the fixed-time one; this set "
        "is pid",
    ),
    (
        ["montecarlo", "--preset", "paper-case1", "--set", "controller=finite-time"]
        + ["--compare-finite-time"],
        "this set is finite-time",
    ),
    (["montecarlo", "--preset", "paper-case1", "--grid", "1,3", "--n", "5"], "--n with --grid"),
    (
        ["montecarlo", "--preset", "paper-case1", "--x0-file", "x.csv", "--n", "5"],
        "--n with --x0-file: give one",
    ),
    (
        ["export", "--preset", "tuned-case1", "--control-period", "0.01", "--prefix", ""],
        "--prefix ''",
    ),
    (
        ["export", "--preset", "tuned-case1", "--control-period", "0.01", "--steps", "5"],
        "--steps: only",
    ),
    (["simulate", "--preset", "paper-case1", "--t1", "1e300"], "--t1 1e300: must be in (0, "),
    (
        ["simulate", "--preset", "paper-case1", "--control-period", "1e300"],
        "--control-period 1e300: must be in (0, t1 = 20] s",
    ),
    (["region", "--preset", "paper-case1", "--r-max", "1e300"], "--r-max 1e300: must be in"),
    (
        ["simulate", "--preset", "paper-case1", "--dtype", "float32", "--set", "x0=1e39,0"],
        "--set x0=1e39,0: x0 holds 1e+39, beyond float32's range",
    ),
    (["simulate", "--preset", "paper-case1", "--set", "psi=-1"], "--set psi=-1: psi = -1.0"),
    (
        ["simulate", "--preset", "paper-case1", "--dtype", "float32", "--u-max", "1e39"],
        "--u-max 1e39: beyond float32's range",
    ),
    (
        ["simulate", "--preset", "paper-case1", "--set", "controller=finite-time"]
        + ["--controller", "fixed-time"],
        "--controller fixed-time with --set controller=finite-time: give one",
    ),
    (["tune", "--preset", "pid", "--tune", "kb"], "kb (back-calculation) acts only with"),
    (
        ["tune", "--preset", "pid", "--free-damping"],
        "fxt tune: error: --free-damping: applies only to the paper's laws with delta tuned (this "
        "set is pid, whose gains have no delta)\n",
    ),
    (
        ["tune", "--scenario", "robust-arm", "--temperature", "0.3"],
        "--temperature: only with --aggregate softmax (a no-op with --aggregate auto, here cvar)",
    ),
    (["bound", "--preset", "tuned-finite-time"], "bounds the paper's fixed-time law only"),
    (["tune", "--x0-file", "x.csv", "--holdout-n", "8"], "--holdout-n with --x0-file: give one"),
    # the fourth pass: numbers that mean nothing, and rules that relate values to each other
    (
        ["montecarlo", "--preset", "paper-case1", "--integrator", "adaptive", "--rtol", "1e300"],
        "--rtol 1e300: must be in [",
    ),
    (["montecarlo", "--preset", "paper-case1", "--atol", "1"], "--atol 1: must be in (0, 1)"),
    (
        ["simulate", "--preset", "paper-case1", "--eps", "1e300"],
        "--eps 1e300: must be < the blow-up level 1e+06 (eps < blowup)",
    ),
    (
        ["montecarlo", "--preset", "paper-case1", "--ball", "1e200"],
        "--ball 1e200: must be < the blow-up level 1e+06",
    ),
    (["falsify", "--preset", "paper-case1", "--box", "2e6"], "--box 2e6: must be < the"),
    (["region", "--preset", "paper-case1", "--r-max", "1e7"], "--r-max 1e7: must be <"),
    (["compare", "tuned-case1", "--box", "1e6"], "--box 1e6: must be < the blow-up"),
    (["tune", "--box", "1e9"], "--box 1e9: must be < the blow-up level"),
    # the fourth pass's hostile pass
    (["montecarlo", "--preset", "paper-case1", "--grid", "3,inf"], "--grid 3,inf: expected 2"),
    (["montecarlo", "--preset", "paper-case1", "--ball", ""], "--ball '': expected 1 or 2"),
    (["montecarlo", "--preset", "paper-case1", "--perturb", ""], "--perturb '': expected NAME"),
    (["montecarlo", "--preset", "paper-case1", "--perturb", "m=nan"], "--perturb m=nan: must be"),
    (
        ["simulate", "--preset", "paper-case1", "--controller", "pid", "--set", "psi=1"],
        "--set psi=1: a pid set has no psi",
    ),
    (["tune", "--t1", "1e9"], "--t1 1e9: must be in (0, 100000] s at dt = 0.002"),
    # a number is echoed as it was typed, not as argparse's float of it (-1.0, inf)
    (["tune", "--effort-weight=1e400"], "--effort-weight 1e400: must be finite"),
    (["tune", "--effort-weight", "-1"], "--effort-weight -1: must be >= 0"),
    (
        ["montecarlo", "--preset", "paper-case1", "--integrator", "adaptive", "--rtol", "0"],
        "--rtol 0: must be in [1.1e-14, 1)",
    ),
    (["simulate", "--preset", "paper-case1", "--set", "=1"], "--set '=1': expected KEY=VALUE"),
    (
        ["simulate", "--preset", "paper-case1", "--set", "controller=pid", "--set", "gains.kq=1"],
        "gains: unknown key(s) kq for pid",
    ),
]


@pytest.mark.parametrize("argv,needle", BAD_FLAGS, ids=[" ".join(a[1:]) for a, _ in BAD_FLAGS])
def test_bad_flags_are_refused_up_front_naming_the_flag(tmp_path, capsys, argv, needle):
    out = tmp_path / ("o.json" if argv[0] == "tune" and "--out" not in argv else "o")
    extra = [] if "--out" in argv or argv[0] == "bound" else ["--out", str(out)]
    start = time.perf_counter()
    refused(argv + extra, capsys, tmp_path, needle)
    assert time.perf_counter() - start < 20  # refused before any real work


# --- 4. non-finite results -----------------------------------------------------------------------


@pytest.mark.parametrize("override", ["beta=1e6", "fuzzy.width=1e-200", "x0=1e300,0"])
def test_non_finite_control_is_divergence_at_t0_with_finite_metrics(tmp_path, capsys, override):
    out = tmp_path / "o"
    rc, stdout, _ = call(
        [
            "simulate",
            "--preset",
            "paper-case1",
            "--set",
            override,
            "--t1",
            "0.5",
            "--out",
            str(out),
        ],
        capsys,
    )
    assert rc == 0
    m = strict_json(out / "metrics.json")["metrics"]
    assert m["status"] == "diverged" and m["diverged_at"] == 0.0
    assert all(np.isfinite(m[k]) for k in ("settling_time", "effort", "peak_u"))
    # the last good state is the first one: |x0|, never 0 (which would read as settled)
    x0 = [1e300, 0.0] if override.startswith("x0") else [0.5, 1.5]
    assert m["final_abs"] == x0 and m["tail_max"] == x0, m


def test_a_figure_that_cannot_be_drawn_loses_no_data(tmp_path, capsys, monkeypatch):
    from fxt_jax.report import figures

    def broken(*a, **k):
        raise OverflowError("axis limits out of range")

    monkeypatch.setattr(figures, "trajectory_figure", broken)
    out = tmp_path / "o"
    with pytest.warns(UserWarning, match="trajectory.png not drawn.*axis limits out of range"):
        rc, stdout, _ = call(
            ["simulate", "--preset", "paper-case1", "--t1", "0.5", "--out", str(out)], capsys
        )
    assert rc == 0 and (out / "metrics.json").exists() and (out / "trajectory.npz").exists()
    assert not (out / "trajectory.png").exists()


# --- 5. outputs ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "command",
    [
        ["simulate", "--preset", "paper-case1", "--t1", "0.2"],
        ["montecarlo", "--preset", "paper-case1-damped", "--n", "3", "--t1", "0.2"],
    ],
)
def test_existing_output_is_refused_and_force_replaces_it_whole(tmp_path, capsys, command):
    out = tmp_path / "o"
    out.mkdir()
    (out / "stale.txt").write_text("old")
    rc, _, err = call([*command, "--out", str(out)], capsys)
    assert rc == 2 and "--force" in err and (out / "stale.txt").read_text() == "old"
    rc, _, _ = call([*command, "--out", str(out), "--force"], capsys)
    written = {"simulate": "metrics.json", "montecarlo": "summary.json"}[command[0]]
    assert rc == 0 and not (out / "stale.txt").exists() and (out / written).exists()
    mode = stat.S_IMODE(os.stat(next(out.iterdir())).st_mode)
    umask = os.umask(0)
    os.umask(umask)
    assert mode == 0o666 & ~umask  # the user's normal permissions, not mkstemp's 0600
    assert not [p for p in os.listdir(tmp_path) if p.startswith(".")]


def test_bad_output_paths_are_refused_before_the_run(tmp_path, capsys):
    afile = tmp_path / "block"
    afile.write_text("x")
    for target in (str(afile), str(afile / "sub"), ""):
        rc, _, err = call(["simulate", "--preset", "paper-case1", "--out", target], capsys)
        assert rc == 2 and "--out" in err and err.count("\n") == 1


def test_tune_into_a_new_folder_and_resume_without_checkpoint_keeps_the_force_guard(
    tmp_path, capsys
):
    """Also: tuned on a file's rows, the check says it ran on those rows, not held out."""
    out = tmp_path / "new" / "t.json"
    rows = tmp_path / "x0.csv"
    rows.write_text("1,0\n0,-1\n")
    tiny = ["tune", "--x0-file", str(rows), "--steps", "1", "--t1", "0.5", "--population", "0"]
    tiny += ["--selection", "0"]
    rc, stdout, err = call([*tiny, "--out", str(out)], capsys)
    assert rc == 0, err
    line = f"the 2 rows of {rows} (the training states, not held out)"
    assert f"check on {line}, 10 s" in stdout and "held-out" not in stdout, stdout
    checked = strict_json(out)["provenance"]["holdout"]
    assert checked["states"] == line and not checked["held_out"] and "seed" not in checked
    strict_json(tmp_path / "new" / "t.history.json")
    before = out.read_text()
    rc, _, err = call(
        [*tiny, "--out", str(out), "--resume"], capsys
    )  # no checkpoint: nothing to resume
    assert rc == 2 and "--force" in err and out.read_text() == before


# --- 7. signals ----------------------------------------------------------------------------------


def test_ctrl_c_exits_130_with_one_line_and_leaves_nothing(tmp_path):
    out = tmp_path / "rep"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "fxt_jax.cli", "reproduce", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    first = proc.stdout.readline()  # the first case has been simulated: work is in progress
    assert first.startswith("case 1")
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err.strip().endswith("interrupted") and "Traceback" not in err
    assert not out.exists() and not list(tmp_path.iterdir())


# --- the contract, property-based --------------------------------------------------------------

NUMBERS = st.sampled_from(
    ["0.01", "0.02", "-1", "0", "inf", "-inf", "nan", "abc", "1e400", "", "1e-3", "2e-3"]
)
KEYS = st.sampled_from(
    [
        "psi",
        "ell",
        "mu",
        "b",
        "beta",
        "gamma",
        "delta",
        "observer_damping",
        "chi_hat0",
        "x0",
        "fuzzy.width",
        "fuzzy.centers",
        "fuzzy.rules",
        "plant_constants.m",
        "controller",
        "zeta",
    ]
)
VALUES = st.one_of(
    NUMBERS,
    st.sampled_from(["1,2", "0.5,-0.5", "1,,2", "shared", "grid", "finite-time", "1e308,1"]),
)


@settings(
    max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(t1=NUMBERS, dt=NUMBERS, eps=NUMBERS, sets=st.lists(st.tuples(KEYS, VALUES), max_size=3))
def test_simulate_command_lines_keep_the_contract(tmp_path_factory, capsys, t1, dt, eps, sets):
    work = tmp_path_factory.mktemp("cmd")
    out = work / "o"
    argv = [
        "simulate",
        "--preset",
        "paper-case1-damped",
        "--t1",
        t1,
        "--dt",
        dt,
        "--eps",
        eps,
        "--out",
        str(out),
    ]
    for key, value in sets:
        argv += ["--set", f"{key}={value}"]
    rc, _, err = call(argv, capsys)
    assert rc in (0, 2), err
    if rc == 2:
        assert not out.exists() and err.count("\n") == 1
    else:
        strict_json(out / "metrics.json")
    assert not [p for p in os.listdir(work) if p.startswith(".")]


JSON_VALUES = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**30), 10**30),
    st.floats(allow_nan=False),
    st.text(max_size=5),
    st.lists(st.floats(-3, 3), max_size=3),
)


@settings(
    max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    changes=st.dictionaries(
        st.sampled_from(sorted(presets.as_dict("paper-case1"))), JSON_VALUES, max_size=3
    ),
    drop=st.sampled_from([None, "psi", "fuzzy", "x0"]),
)
def test_parameter_files_keep_the_contract(tmp_path_factory, capsys, changes, drop):
    work = tmp_path_factory.mktemp("json")
    d = {**presets.as_dict("paper-case1-damped"), **changes}
    if drop:
        d.pop(drop, None)
    f = work / "p.json"
    f.write_text(json.dumps(d))
    out = work / "o"
    rc, _, err = call(["simulate", "--params", str(f), "--t1", "0.01", "--out", str(out)], capsys)
    assert rc in (0, 2), err
    if rc == 2:
        assert not out.exists() and err.count("\n") == 1
    else:
        strict_json(out / "metrics.json")


# --- the second pass: one test per class ------------------------------------------------------
# (data loss, hangs, numbers that mean something else, errors that name the wrong thing,
# silent no-ops and guesses, tracebacks, where files go; docs/cli.md's contract)

LAUNCH = "from fxt_jax.cli import console; console()"


@pytest.mark.parametrize(
    "argv,needle",
    [
        (["--coordinator", "garbage"], "expected HOST:PORT"),
        (["--coordinator", "127.0.0.1:99999"], "port in 1..65535"),
        (["--coordinator", "127.0.0.1:0"], "port in 1..65535"),
        (["--coordinator", "127.0.0.1:"], "expected HOST:PORT"),
        (["--coordinator", ":123"], "expected HOST:PORT"),
        (["--coordinator", "127.0.0.1:1", "--join-timeout", "0"], "--join-timeout 0.0"),
        (["--coordinator", "127.0.0.1:1", "--join-timeout", "nan"], "--join-timeout nan"),
        (["--join-timeout", "5"], "only with --coordinator"),
        (["--coordinator", "127.0.0.1:1", "--num-processes", "2"], "go together"),
    ],
)
def test_joining_flags_are_checked_before_anything_is_joined(capsys, argv, needle):
    """Hangs: a bad address is one line at once, never a join that blocks."""
    if "--num-processes" not in argv and "--coordinator" in argv:
        argv = [*argv, "--num-processes", "2", "--process-id", "1"]
    start = time.perf_counter()
    rc, _, err = call([*argv, "bound", "--preset", "paper-case1"], capsys)
    assert rc == 2 and needle in err and err.count("\n") == 1, err
    assert time.perf_counter() - start < 5


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("process_id", ["0", "1"])
def test_a_peer_that_never_comes_is_one_line_after_the_join_timeout(tmp_path, process_id):
    """Hangs: process 1 with no coordinator, or process 0 with no peer, gives up after
    --join-timeout with one line and exit 2 (no XLA abort, no 5-minute block)."""
    argv = ["--coordinator", f"127.0.0.1:{_free_port()}", "--num-processes", "2"]
    argv += ["--process-id", process_id, "--join-timeout", "2"]
    argv += ["falsify", "--preset", "paper-case1", "--out", str(tmp_path / "o")]
    start = time.perf_counter()
    r = subprocess.run(
        [sys.executable, "-c", LAUNCH, *argv], capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 2, r.stderr
    assert "--join-timeout 2" in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert time.perf_counter() - start < 60 and not (tmp_path / "o").exists()


def test_ctrl_c_while_joining_exits_130_with_one_line(tmp_path):
    argv = ["--coordinator", f"127.0.0.1:{_free_port()}", "--num-processes", "2"]
    argv += ["--process-id", "1", "bound", "--preset", "paper-case1"]
    # the join announces itself on stdout (the command's stderr must stay one line): Ctrl-C
    # a second after it, while it waits for the coordinator (default deadline 60 s)
    marked = (
        "import jax.distributed as d\nreal = d.initialize\n"
        "def initialize(*a, **k):\n    print('joining', flush=True)\n    return real(*a, **k)\n"
        "d.initialize = initialize\n"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", marked + LAUNCH, *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout.readline() == "joining\n"
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130 and "interrupted" in err and err.count("\n") == 1, err


def test_ctrl_c_during_teardown_keeps_the_commands_status(tmp_path):
    """Tracebacks: a Ctrl-C that lands in an atexit handler after the command finished."""
    script = (
        "import atexit, os, signal, time\n"
        "import fxt_jax.cli as cli\n"
        "cli.main = lambda argv=None: 0\n"
        "def late():\n"
        "    os.kill(os.getpid(), signal.SIGINT)\n"
        "    time.sleep(2)\n"
        "atexit.register(late)\n"
        "cli.console()\n"
    )
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr


def test_sampled_data_state_beyond_the_bound_at_t0_diverges_at_t0(tmp_path, capsys):
    """Numbers: the sampled-data loop checks its initial state too."""
    out = tmp_path / "o"
    argv = ["simulate", "--preset", "paper-case1", "--set", "x0=1e300,0", "--t1", "0.1"]
    rc, _, err = call([*argv, "--control-period", "0.002", "--out", str(out)], capsys)
    assert rc == 0, err
    m = strict_json(out / "metrics.json")["metrics"]
    assert m["status"] == "diverged" and m["diverged_at"] == 0.0


def test_search_cases_carry_the_divergence_time_not_the_horizon():
    """Numbers: a diverged case says when (fxt simulate's time), not the horizon."""
    from fxt_jax.search.falsify import _record, describe
    from fxt_jax.sim.metrics import Status

    class Summary:
        status = np.array([int(Status.DIVERGED), int(Status.SETTLED), int(Status.NOT_SETTLED)])
        settling_time = np.array([1.0, 0.75, 1.0])
        t_fail = np.array([0.01, np.inf, np.inf])

    cases = [_record([3.0, 3.0], [], [], Summary, j, 0.0) for j in range(3)]
    assert cases[0]["diverged_at"] == 0.01 and describe(cases[0]) == "diverged at 0.010 s"
    assert cases[1]["diverged_at"] is None and describe(cases[1]) == "settled at 0.750 s"
    assert describe(cases[2]) == "not settled within 1.000 s"


def test_statistics_over_nothing_settled_are_null_and_csv_cells_empty():
    """Numbers: all_settled_radius is None when nothing settled inside the first failure; a
    sweep's front leaves missing statistics empty."""
    from fxt_jax.analysis.verdict import verdict
    from fxt_jax.sim.metrics import Status
    from tuning.outputs import front_csv

    class Summary:
        def __init__(self, status):
            self.status = np.asarray(status)
            self.settling_time = np.zeros(len(status))

    x0s = np.array([[0.1, 0.0], [1.0, 0.0], [2.0, 0.0]])
    d, s = int(Status.DIVERGED), int(Status.SETTLED)
    assert verdict(x0s, Summary([d, d, d]))["all_settled_radius"] is None
    assert verdict(x0s, Summary([d, s, s]))["all_settled_radius"] is None
    assert verdict(x0s, Summary([s, s, d]))["all_settled_radius"] == pytest.approx(2.0)
    assert verdict(x0s, Summary([s, s, s]))["all_settled_radius"] == pytest.approx(2.0)
    row = {"worst_settling_time": None, "median_effort": None, "settled": 0, "count": 8}
    line = front_csv([(1e-3, row, "t.json")]).splitlines()[1]
    assert line == "0.001,,,0,8,t.json" and "None" not in line


def test_sampling_and_norms_do_not_overflow():
    from fxt_jax.analysis.initial_states import Sampling, norms, sample_initial_states

    for kind in ("box", "ball", "grid"):
        for r in (1.7e308, 1e200, 1e-300):
            x = sample_initial_states(Sampling(kind, r, per_axis=3), 2, 50, 0)
            assert np.all(np.isfinite(x)) and 0 < np.abs(x).max() <= r, (kind, r)
            unit = norms(x / r)
            assert np.all(unit <= np.sqrt(2) * (1 + 1e-12)), (kind, r)
            # a norm is inf only where the true one is beyond the float range
            beyond = unit > np.finfo(np.float64).max / r
            assert np.all(np.isfinite(norms(x)) | beyond), (kind, r)
    assert norms([[1e200, 1e200]])[0] == pytest.approx(np.sqrt(2) * 1e200)
    assert norms([[1e-300, 1e-300]])[0] == pytest.approx(np.sqrt(2) * 1e-300)
    x = np.random.default_rng(0).normal(size=(20, 3))
    assert np.array_equal(norms(x), np.linalg.norm(x, axis=1))  # ordinary rows: to the bit
    # ordinary regions keep their exact numbers
    rng = np.random.default_rng(7)
    expected = rng.uniform(-3.0, 3.0, size=(5, 2))
    assert np.array_equal(sample_initial_states(Sampling("box", 3.0), 2, 5, 7), expected)


@pytest.mark.parametrize(
    "sets",
    [
        ["psi=1e-300", "ell=1e-300"],
        ["beta=1e300", "gamma=20,20"],
        ["beta=1e300"],
        ["psi=1e300", "gamma=20,20"],
        ["mu=1e-300", "gamma=20,20"],
        ["ell=1e300", "gamma=20,20"],
    ],
)
def test_bound_of_extreme_gains_is_a_report_not_an_overflow(capsys, sets):
    argv = ["bound", "--preset", "paper-case1", *[a for k in sets for a in ("--set", k)]]
    rc, out, err = call(argv, capsys)
    assert rc == 0 and ("T <=" in out or "No settling-time bound" in out), err
    rc, out, err = call([*argv, "--json"], capsys)
    assert rc == 0, err
    report = json.loads(out, parse_constant=lambda c: pytest.fail(f"{c} in JSON"))
    assert report["T"] is None or np.isfinite(report["T"])


def test_montecarlo_of_huge_states_reports_the_right_numbers(tmp_path, capsys):
    """States the user gives beyond the blow-up level (a region there is refused) are
    diverged at t0, and the failure radius is their norm, not inf."""
    out = tmp_path / "mc"
    rows = tmp_path / "x0.csv"
    rows.write_text("1e200,0\n0,-1e200\n7e199,7e199\n")
    argv = ["montecarlo", "--preset", "paper-case1", "--x0-file", str(rows)]
    rc, stdout, err = call([*argv, "--t1", "0.1", "--out", str(out)], capsys)
    assert rc == 0, err
    s = strict_json(out / "summary.json")["fixed-time"]
    assert s["counts"]["diverged"] == 3 and s["first_divergence_time"]["max"] == 0.0
    assert 0 < s["verdict"]["failure_radius"] <= 1e200  # not inf
    assert "= inf" not in stdout


SCENARIO_FILES = [  # (file text, what the one line must say)
    ('{"foo": 1}', 'key "foo" = 1: not a knob of plant'),
    ('{"omega": 1.0}', "not a knob of plant 'one-link-arm'"),  # another plant's constant
    ('{"m": {"uniform": [2, 1]}}', 'key "m" = [2, 1]: uniform range needs lo <= hi'),
    ('{"d2_omega": {"log_uniform": [0, 1]}}', 'key "d2_omega" = [0, 1]: log_uniform needs lo > 0'),
    ('{"m": NaN}', "NaN is not JSON"),
    ('{"m": {"uniform": [1, NaN]}}', "NaN is not JSON"),
    ('{"anti_windup": "yes", "u_max": 5}', 'key "anti_windup" = "yes": expected true or false'),
    ('{"anti_windup": false}', 'key "anti_windup" = false: has no effect without'),
    ('{"m": -1}', 'key "m" = -1: must be > 0 (m is positive)'),
    ('{"m": {"scale": [-1, 2]}}', "scale needs lo > 0"),
    ('{"M": {"uniform": [-1, 2]}}', "uniform needs lo >= 0 (M cannot be negative)"),
    ('{"u_max": {"uniform": [0, 2]}}', "uniform needs lo > 0"),
    ('{"disturbance_scale": -2}', "must be >= 0"),
    ('{"control_period": 0}', 'key "control_period" = 0.0: must be > 0'),
    ('{"control_period": 0.0015}', "whole multiple of dt"),
    ('{"m": 1.1, "m": 1.2}', 'key "m" appears twice'),
    ('{"noise": [0.1, 0.1, 0.1]}', "one sigma or one per state"),
    ("[1, 2]", "s.json: expected a JSON object with knob names as keys, got an array"),
    ('{"m": 1', "not a scenario JSON file"),
]


@pytest.mark.parametrize("text,needle", SCENARIO_FILES, ids=[t for t, _ in SCENARIO_FILES])
def test_scenario_file_errors_name_the_file_the_key_and_the_rule(tmp_path, capsys, text, needle):
    f = tmp_path / "s.json"
    f.write_text(text)
    out = tmp_path / "o"
    start = time.perf_counter()
    for command in (["simulate"], ["falsify", "--budget", "64"]):
        rc, _, err = call(
            [*command, "--preset", "paper-case1", "--scenario", str(f), "--out", str(out)], capsys
        )
        assert rc == 2 and needle in err and err.count("\n") == 1 and not out.exists(), err
        assert "--scenario" in err
    assert time.perf_counter() - start < 10  # before any work (a negative mass ran 14 s)


def test_a_knob_from_its_own_flag_names_the_flag_one_from_the_file_names_the_file(tmp_path, capsys):
    f = tmp_path / "s.json"
    f.write_text('{"u_max": -3}')
    base = ["simulate", "--preset", "paper-case1", "--out", str(tmp_path / "o")]
    rc, _, err = call([*base, "--scenario", str(f)], capsys)
    assert rc == 2 and f'--scenario {f}: key "u_max" = -3' in err, err
    rc, _, err = call([*base, "--scenario", str(f), "--u-max", "-1"], capsys)  # the flag wins
    assert rc == 2 and err.count("--u-max -1: must be > 0") == 1, err
    rc, _, err = call([*base, "--control-period", "0.0015"], capsys)
    assert rc == 2 and "--control-period 0.0015: must be a whole multiple" in err, err


def test_a_refused_resume_names_resume_and_what_changed(tmp_path):
    import jax.numpy as jnp

    from fxt_jax.cli.flags import flag_message
    from fxt_jax.errors import InputError
    from tuning import checkpoint

    path = str(tmp_path / "t.json.ckpt.npz")
    z, opt = {"psi": jnp.zeros(())}, {"m": jnp.zeros(())}
    old = {"start": {"psi": 0.0625}, "config": {"lr": 0.05, "seed": 0}}
    best = {"loss": 1.0, "step": 0, "z": z}
    checkpoint.save(path, old, 1, z, opt, [{"step": 0}], best, 0)
    assert checkpoint.load(path, old, z, opt)[0] == 1
    new = {"start": {"psi": 0.0625}, "config": {"lr": 0.1, "seed": 0}}
    with pytest.raises(InputError) as exc:
        checkpoint.load(path, new, z, opt)
    line = flag_message(exc.value)
    assert line.startswith(f"--resume {path}: ") and "config.lr 0.05 -> 0.1" in line, line
    assert "seed" not in line


def test_every_parser_refuses_abbreviations():
    from fxt_jax.cli import build_parser

    parser = build_parser()
    subparsers = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    commands = subparsers[0].choices
    assert {"simulate", "compare", "falsify", "region", "tune"} <= set(commands)
    assert not parser.allow_abbrev and not any(p.allow_abbrev for p in commands.values())


def test_duplicate_keys_are_refused_in_every_json_the_tool_reads(tmp_path, capsys):
    from fxt_jax.io.files import DuplicateKeyError, read_json_text

    with pytest.raises(DuplicateKeyError, match='"width"'):
        read_json_text('{"fuzzy": {"width": 1, "width": 2}}')
    with pytest.raises(ValueError, match="Infinity"):
        read_json_text('{"psi": Infinity}')
    f = tmp_path / "params.json"
    d = presets.as_dict("paper-case1")
    f.write_text(json.dumps(d).replace('"width": ', '"width": 9, "width": '))
    rc, _, err = call(["bound", "--params", str(f)], capsys)
    assert rc == 2 and 'key "width" appears twice' in err and err.count("\n") == 1, err


def test_resume_without_a_checkpoint_says_so_and_the_first_step_is_announced(
    tmp_path, capsys, monkeypatch
):
    import tuning.curriculum

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(tuning.curriculum, "tune_curriculum", interrupted)
    with pytest.warns(UserWarning, match="--resume: no checkpoint .* starting from step 1"):
        rc, out, err = call(["tune", "--resume", "--out", str(tmp_path / "t.json")], capsys)
    assert rc == 130 and "compiling the closed loop and its gradient (first step" in out
    assert err.strip().endswith("interrupted") and err.count("\n") == 1, err


def test_plant_files_are_guarded_and_imported_after_the_cheap_checks(tmp_path, capsys):
    marker = tmp_path / "imported"
    exits = tmp_path / "exits.py"
    exits.write_text(f"open({str(marker)!r}, 'w').close()\nimport sys\nsys.exit(0)\n")
    taken = tmp_path / "taken"
    taken.mkdir()
    (taken / "keep.txt").write_text("old")
    for argv in (
        ["simulate", "--preset", "paper-case1", "--out", str(taken)],
        ["simulate", "--preset", "paper-case1", "--dt", "-1", "--out", str(tmp_path / "o")],
        ["compare", "tuned-case1", "--n", "0", "--out", str(tmp_path / "o")],
        ["falsify", "--preset", "paper-case1", "--budget", "1", "--out", str(tmp_path / "o")],
        ["tune", "--out", "x.png"],
        # the checks that need no plant: sample counts, tuner steps, knobs, the export's flags
        ["montecarlo", "--preset", "paper-case1", "--n", "0", "--out", str(tmp_path / "o")],
        ["tune", "--steps", "0", "--out", str(tmp_path / "t.json")],
        ["simulate", "--preset", "paper-case1", "--u-max", "-1", "--out", str(tmp_path / "o")],
        ["export", "--preset", "tuned-case1", "--control-period", "0", "--out", str(taken)],
        ["export", "--preset", "tuned-case1", "--control-period", "0.01", "--out", str(taken)],
        ["export", "--preset", "tuned-case1", "--control-period", "0.01", "--prefix", "A"],
    ):
        rc, _, err = call([*argv, "--plant-file", str(exits)], capsys)
        assert rc == 2 and err.count("\n") == 1 and not marker.exists(), (argv, err)
    argv = ["simulate", "--preset", "paper-case1", "--out", str(tmp_path / "o")]
    rc, out, err = call([*argv, "--plant-file", str(exits)], capsys)
    assert rc == 2 and "called sys.exit(0) while being imported" in err, err
    assert err.count("\n") == 1 and not (tmp_path / "o").exists()
    broken = tmp_path / "broken.py"
    broken.write_text("raise RuntimeError('first line\\nsecond line')\n")
    rc, _, err = call([*argv, "--plant-file", str(broken)], capsys)
    assert rc == 2 and "RuntimeError: first line" in err and err.count("\n") == 1, err


# --- the second pass, property-based: scenario files, plant files, the newer commands ----------

KNOB_NAMES = st.sampled_from(
    ["m", "L", "M", "N", "g", "d2_omega", "disturbance_scale", "u_max", "control_period"]
    + ["anti_windup", "noise", "name", "omega", "kappa", ""]
)
KNOB_VALUES = st.one_of(
    st.sampled_from([0.0, -1.0, 1.0, 2.5, 1e308, 1e-300, 0.01, 0.002, 0.0015, True, "x", None]),
    st.lists(st.sampled_from([0.0, 1e-3, -1.0, 2.0]), max_size=3),
    st.fixed_dictionaries(
        {},
        optional={
            k: st.lists(st.sampled_from([-1.0, 0.0, 0.5, 1.0, 2.0, 1e300]), max_size=3)
            for k in ("uniform", "log_uniform", "scale", "normal")
        },
    ),
)


SANE_KNOBS = st.fixed_dictionaries(  # worlds that run, so both outcomes are exercised
    {},
    optional={
        "m": st.sampled_from([{"scale": [0.8, 1.2]}, 1.3, {"uniform": [0.5, 2.0]}]),
        "disturbance_scale": st.sampled_from([0.0, 2.0, {"uniform": [0.0, 3.0]}]),
        "d2_omega": st.sampled_from([{"log_uniform": [0.01, 2.0]}, 0.5]),
        "u_max": st.sampled_from([5.0, 1e-3, {"uniform": [1.0, 20.0]}]),
        "control_period": st.sampled_from([0.002, 0.004]),
        "noise": st.sampled_from([1e-3, [0.0, 0.01]]),
    },
)


def mostly(good, *bad):
    """``good`` four times in five, else one of ``bad``."""
    return st.sampled_from([good] * (4 * len(bad)) + list(bad))


@settings(
    max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(knobs=st.one_of(SANE_KNOBS, st.dictionaries(KNOB_NAMES, KNOB_VALUES, max_size=4)))
def test_scenario_files_keep_the_contract(tmp_path_factory, capsys, knobs):
    work = tmp_path_factory.mktemp("scenario")
    f = work / "s.json"
    f.write_text(json.dumps(knobs))
    out = work / "o"
    argv = ["simulate", "--preset", "paper-case1-damped", "--scenario", str(f), "--t1", "0.04"]
    rc, _, err = call([*argv, "--out", str(out)], capsys)
    event(f"exit {rc}")
    assert rc in (0, 2), err
    if rc == 2:
        assert not out.exists() and err.count("\n") == 1 and "--scenario" in err, err
    else:
        strict_json(out / "metrics.json")
    assert not [p for p in os.listdir(work) if p.startswith(".")]


PLANT_PREAMBLES = st.sampled_from(
    ["", "import sys\nsys.exit(0)\n", "import sys\nsys.exit('bye')\n", "raise ValueError('no')\n"]
    + ["def (:\n", "import no_such_module_anywhere\n", "x = 1 / 0\n"]
)
PLANT_DRIFTS = st.sampled_from(
    [
        "jnp.stack([0.0 * x[0], -c['k'] * jnp.sin(x[0])])",  # a fine pendulum
        "jnp.zeros(3)",  # wrong shape
        "x / 0.0",  # not finite at the origin
        "np.sin(x)",  # not JAX
        "jnp.stack([0.0 * x[0], c['nope'] * x[1]])",  # unknown constant
        "jnp.stack([x[0] ** 3, x[1]])",  # runs, may diverge
    ]
)


@settings(
    max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    preamble=st.one_of(st.just(""), PLANT_PREAMBLES),
    drift=PLANT_DRIFTS,
    n=mostly("2", "3", "0", "'2'"),
    constants=mostly("{'k': 2.0}", "{'k': float('nan')}", "{'u_max': 1.0}", "[]"),
)
def test_plant_files_keep_the_contract(tmp_path_factory, capsys, preamble, drift, n, constants):
    from fxt_jax.plants import registry

    work = tmp_path_factory.mktemp("plant")
    name = f"prop-{work.name}"
    f = work / "plant.py"
    f.write_text(
        preamble + "import numpy as np\nimport jax.numpy as jnp\nfrom fxt_jax import Plant\n"
        f"P = Plant(name={name!r}, n={n}, constants={constants}, drift=lambda x, c: {drift})\n"
    )
    out = work / "o"
    argv = ["simulate", "--preset", "paper-case1-damped", "--plant-file", str(f)]
    saved = dict(registry.PLANTS)
    try:
        rc, _, err = call(
            [*argv, "--set", f"plant={name}", "--t1", "0.04", "--out", str(out)], capsys
        )
    finally:
        registry.PLANTS.clear()
        registry.PLANTS.update(saved)
    event(f"exit {rc}")
    assert rc in (0, 2), err
    if rc == 2:
        assert not out.exists() and err.count("\n") == 1, err
    else:
        strict_json(out / "metrics.json")


@settings(
    max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    command=st.sampled_from(["falsify", "region", "compare"]),
    budget=mostly("8", "0", "1", "4", "-3", "1e9", "x", "nan"),
    starts=mostly("2", "0", "1", "8", "-3", "5000", "x"),
    region=mostly("0.5", "inf", "0", "-1", "1e308", "1e-300", "nan", "1e200"),
    tol=mostly("0.5", "0", "nan", "1e-30"),
    t1=mostly("0.04", "0", "-1", "nan", "0.03", "0.0405"),
)
def test_search_command_lines_keep_the_contract(
    tmp_path_factory, capsys, command, budget, starts, region, tol, t1
):
    work = tmp_path_factory.mktemp("search")
    out = work / "o"
    if command == "compare":
        argv = ["compare", "tuned-case1", "paper-case1-damped", "--n", starts, "--box", region]
        written = "compare.json"
    elif command == "falsify":
        argv = ["falsify", "--preset", "paper-case1", "--box", region]
        argv += ["--budget", budget, "--starts", starts]
        written = "falsify.json"
    else:
        argv = ["region", "--preset", "paper-case1", "--r-max", region, "--tol", tol]
        argv += ["--budget", budget, "--starts", starts]
        written = "region.json"
    rc, _, err = call([*argv, "--t1", t1, "--out", str(out)], capsys)
    event(f"exit {rc}")
    assert rc in (0, 2), err
    if rc == 2:
        assert not out.exists() and err.count("\n") == 1, err
    else:
        strict_json(out / written)
    assert not [p for p in os.listdir(work) if p.startswith(".")]


def test_a_reader_that_leaves_early_gets_no_traceback(tmp_path):
    """``fxt montecarlo ... | head -1``: the reader leaves after the first progress line; the
    command stops there like a program killed by SIGPIPE (status 141), without a traceback,
    and leaves no partial output."""
    import subprocess
    import sys

    out = tmp_path / "mc"
    command = (
        f'"{sys.executable}" -m fxt_jax.cli montecarlo --preset paper-case1-damped --box 1 '
        f'--n 4 --t1 0.5 --out "{out}" | head -1; echo "status=${{PIPESTATUS[0]}}" >&2'
    )
    done = subprocess.run(["bash", "-c", command], capture_output=True, text=True, timeout=300)
    assert done.stdout.startswith("fixed-time: 4 initial states")
    assert "Traceback" not in done.stderr and "status=141" in done.stderr, done.stderr
    assert not out.exists()


def test_force_never_replaces_the_current_folder_or_one_that_holds_it(
    tmp_path, capsys, monkeypatch
):
    inner = tmp_path / "work" / "inner"
    inner.mkdir(parents=True)
    (tmp_path / "work" / "keep.txt").write_text("x")
    monkeypatch.chdir(inner)
    for out in (".", "..", str(tmp_path)):
        rc, _, err = call(
            ["simulate", "--preset", "paper-case1", "--t1", "0.1", "--out", out, "--force"], capsys
        )
        assert rc == 2 and "holds it" in err and err.count("\n") == 1, err
    assert (tmp_path / "work" / "keep.txt").read_text() == "x" and inner.is_dir()


def test_seeds_beyond_64_bits_and_huge_gains_are_refused_or_reported(capsys):
    big = "99999999999999999999999"
    rc, _, err = call(
        ["simulate", "--preset", "paper-case1", "--seed", big, "--noise", "0.01"], capsys
    )
    assert rc == 2 and err.startswith("fxt simulate: error: --seed") and "Traceback" not in err
    rc, out, err = call(
        ["bound", "--preset", "paper-case1-damped", "--set", "gamma=1e308,1e308"], capsys
    )
    assert rc == 0 and "T <=" in out and "Traceback" not in err


def test_falsify_announces_its_budget_before_the_work(tmp_path, capsys, monkeypatch):
    """The budget line is out before the search starts: the search is replaced by one that
    reads what was printed by then (the search itself is tested in tests/test_falsify.py)."""
    from fxt_jax.search import falsify

    printed = []

    def search(*args, **kwargs):
        printed.append(capsys.readouterr().out)
        raise KeyboardInterrupt  # the work stops here: nothing else is computed

    monkeypatch.setattr(falsify, "falsify", search)
    argv = ["falsify", "--preset", "paper-case1-damped", "--t1", "0.2", "--budget", "16"]
    rc, _, err = call([*argv, "--starts", "2", "--out", str(tmp_path / "f")], capsys)
    assert rc == 130 and err.strip() == "fxt falsify: interrupted" and len(printed) == 1
    first = printed[0].splitlines()[0]
    assert first.startswith("falsify: 16 trajectory evaluations") and "2 starts" in first
    assert not (tmp_path / "f").exists()


# --- the third pass ----------------------------------------------------------------------------


def _fake_tune_result():
    from types import SimpleNamespace

    return SimpleNamespace(
        params=presets.get("paper-case1"),
        history=[{"step": 0}],
        holdout_results={},
        holdout=np.zeros((1, 2)),
        config={
            "holdout": {"t1": 1.0, "dt": 1e-3},
            "sampling": {"kind": "box", "r1": 3.0, "r0": 0.0, "per_axis": 0, "path": ""},
            "seed": 0,
        },
    )


@pytest.mark.parametrize("failure", [KeyboardInterrupt, OverflowError])
def test_a_tuned_set_its_history_and_its_figure_are_written_as_one(tmp_path, monkeypatch, failure):
    """Data loss: a write interrupted while the figure is drawn leaves the old three files;
    a figure that cannot be drawn leaves no old figure beside the new set."""
    from tuning import outputs

    old = {name: f"old {name}" for name in ("t.json", "t.history.json", "t.png")}
    for name, text in old.items():
        (tmp_path / name).write_text(text)

    def broken(*a, **k):
        raise failure("while drawing")

    monkeypatch.setattr(outputs, "provenance", lambda *a, **k: {})
    monkeypatch.setattr(outputs.figures, "settling_vs_norm_figure", broken)
    if failure is KeyboardInterrupt:
        with pytest.raises(KeyboardInterrupt):
            outputs.write_tuned(_fake_tune_result(), str(tmp_path / "t.json"), "preset x")
        assert {p.name: p.read_text() for p in tmp_path.iterdir()} == old
    else:
        with pytest.warns(UserWarning, match="t.png not drawn"):
            written = outputs.write_tuned(_fake_tune_result(), str(tmp_path / "t.json"), "x")
        assert sorted(p.name for p in tmp_path.iterdir()) == ["t.history.json", "t.json"]
        assert len(written) == 2 and "old" not in (tmp_path / "t.json").read_text()


def test_a_rejected_set_never_replaces_an_existing_file_without_force(tmp_path, capsys):
    """Data loss: the rejected set's file is guarded like --out, before any work."""
    rejected = tmp_path / "c.rejected.json"
    rejected.write_text("an earlier rejected set\n")
    start = time.perf_counter()
    rc, _, err = call([*TUNE_FAILS, "--out", str(tmp_path / "c.json")], capsys)
    assert rc == 2 and "c.rejected.json exists" in err and "--force" in err, err
    assert time.perf_counter() - start < 20 and rejected.read_text() == "an earlier rejected set\n"
    assert sorted(os.listdir(tmp_path)) == ["c.rejected.json"]
    rc, _, err = call([*TUNE_FAILS, "--out", str(tmp_path / "c.json"), "--resume"], capsys)
    assert rc == 2 and "no checkpoint" in err and "or --resume" not in err, err


INTERRUPT_DURING_IMPORT = """
import importlib.abc, os, signal, sys
class Interrupt(importlib.abc.MetaPathFinder):  # Ctrl-C while JAX imports
    def find_spec(self, name, path, target=None):
        if name == "jax._src.xla_bridge":
            os.kill(os.getpid(), signal.SIGINT)
sys.meta_path.insert(0, Interrupt())
sys.argv = ["fxt", "simulate", "--preset", "paper-case1", "--out", sys.argv[1]]
import fxt_launch
fxt_launch.main()
"""
INTERRUPT_IN_A_CALLBACK = """
import gc, os, signal, sys, time
import fxt_jax.cli as cli
def command(argv=None):
    def callback(phase, info):  # a Ctrl-C that lands in JAX's gc callback
        if phase == "start":
            gc.callbacks.remove(callback)
            raise KeyboardInterrupt
    gc.callbacks.append(callback)
    gc.collect()
    time.sleep(5)
    return 0
cli.main = command
cli.console()
"""
INTERRUPT_AS_IMPORT_ERROR = """
import os, signal
import fxt_jax.cli as cli
def command(argv=None):  # an import that a Ctrl-C cut short leaves a broken module behind
    try:
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(1000):
            pass
    except KeyboardInterrupt:
        raise ImportError("Encountered an error while initializing the extension.") from None
cli.main = command
cli.console()
"""


@pytest.mark.parametrize(
    "script", [INTERRUPT_DURING_IMPORT, INTERRUPT_IN_A_CALLBACK, INTERRUPT_AS_IMPORT_ERROR]
)
def test_ctrl_c_from_the_first_line_exits_130_with_one_line(tmp_path, script):
    """Tracebacks: a Ctrl-C while JAX imports, in a gc callback, or turned into an ImportError."""
    r = subprocess.run(
        [sys.executable, "-c", script, str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
    )
    assert r.returncode == 130 and r.stderr == "fxt: interrupted\n", r.stderr
    assert not list(tmp_path.iterdir())


def test_an_unwritable_out_is_refused_up_front_and_a_failed_write_is_one_line(
    tmp_path, capsys, monkeypatch
):
    """Tracebacks: os.access says yes to root in /proc; a disk that fills during the write."""
    argv = ["simulate", "--preset", "paper-case1", "--t1", "0.5"]  # compiled above
    rc, _, err = call([*argv, "--out", "/proc/fxt-out"], capsys)
    assert rc == 2 and "--out '/proc/fxt-out'" in err and err.count("\n") == 1, err

    def full(src, dst):
        raise OSError(28, "No space left on device", dst)

    monkeypatch.setattr(os, "replace", full)
    rc, _, err = call([*argv, "--out", str(tmp_path / "o")], capsys)
    assert rc == 1 and "failed:" in err and "No space left" in err and err.count("\n") == 1, err
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("key,value", [("mu", "1e-300"), ("psi", "1e-300"), ("beta", "1e300")])
def test_a_bound_beyond_the_float_range_names_the_gain_and_a_fix(capsys, key, value):
    """Wrong blame: a tiny mu (c_1) is named, not beta and psi, and the fixes say what to do."""
    argv = ["bound", "--preset", "paper-case1-damped", "--set", "gamma=6,6", "--set"]
    rc, out, err = call([*argv, f"{key}={value}"], capsys)
    assert rc == 0 and f"{key} = {float(value):g}" in out, out
    fixes = out.split("what would fix it:")[1]
    assert (f"raise {key}" if key != "beta" else "move beta into") in fixes, out


# --- the fourth pass ---------------------------------------------------------------------------

# the fields the library names that no flag sets (the command line fixes them, or they are
# arguments of a library call); every other field must map to a flag that exists
LIBRARY_ONLY = {
    "AdaptivePlan.grid",
    "AdaptivePlan.pair",
    "Falsify.lr",
    "Falsify.random_fraction",
    "Falsify.region",
    "Objective.checkpoint",
    "Plan.checkpoint",
    "Plan.delay_slots",
    "Plan.substeps",
    "Sampling.kind",
    "SimOptions.blowup",
    "SimOptions.h_min",
    "SimOptions.pair",
    "SimOptions.t0",
    "TuneConfig.clip",
    "World.*",
    "params.*",  # fxt export names the --set KEY=VALUE that gave it
    "plant_values",
    "plant_values.*",
    "segment",
    "soft",
    "worlds",
    "x0s",
}
_FIELD_ARGUMENT = {
    "InputError": 0,
    "require": 1,
    "finite_number": 0,
    "whole_number": 0,
    "choice": 0,
}


def _field_names(node, scope, loops) -> list:
    """The field name(s) an argument of an error call spells: a string, an f-string over a
    loop variable (one name per value of the loop's literal tuple, else ``*``), or a local
    variable assigned one of those in the same function."""
    import ast

    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return [node.value]
    if isinstance(node, ast.Name):
        for stmt in ast.walk(scope):
            if isinstance(stmt, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == node.id for t in stmt.targets
            ):
                return _field_names(stmt.value, scope, loops)
        return []  # a parameter of a helper: its callers name the field
    if not isinstance(node, ast.JoinedStr):
        return []
    head = "".join(v.value for v in node.values if isinstance(v, ast.Constant))
    names = [v.value.id for v in node.values if isinstance(v, ast.FormattedValue)]
    values = loops.get(names[0], ["*"]) if len(names) == 1 else ["*"]
    return [head + str(v) for v in values]


def library_fields(*roots) -> set:
    """Every field named by an InputError (or its helpers) under ``roots``."""
    import ast
    import pathlib

    found = set()

    def visit(node, scope, loops):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            scope = node
        if isinstance(node, (ast.For, ast.comprehension)) and isinstance(node.target, ast.Name):
            if isinstance(node.iter, (ast.Tuple, ast.List)):
                literal = [e.value for e in node.iter.elts if isinstance(e, ast.Constant)]
                loops = {**loops, node.target.id: literal}
        if isinstance(node, ast.Call):
            name = getattr(node.func, "id", getattr(node.func, "attr", None))
            i = _FIELD_ARGUMENT.get(name)
            if i is not None and len(node.args) > i:
                found.update(_field_names(node.args[i], scope, loops))
        for child in ast.iter_child_nodes(node):
            visit(child, scope, loops)

    for root in roots:
        for path in sorted(pathlib.Path(root).rglob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"))
            visit(tree, tree, {})
    return {f for f in found if f and not f.isupper()}  # SET: fxt compare's positional


def all_flags() -> set:
    """Every option string of ``fxt`` and of each of its commands."""
    from fxt_jax.cli import build_parser

    parser = build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    parsers = [parser, *commands.choices.values()]
    return {s for p in parsers for a in p._actions for s in a.option_strings}


def test_every_field_an_error_names_maps_to_a_flag_that_exists():
    """Messages that name what does not exist: each library field the command line can
    surface is said as a flag the user can type (found by reading the sources, so a new
    field is either mapped or declared library-only here)."""
    from fxt_jax.cli.flags import flag_for

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    fields = library_fields(os.path.join(root, "fxt_jax"), os.path.join(root, "tuning"))
    assert {"SimOptions.eps", "scenario.*", "TuneConfig.keep_damping_ratio"} <= fields
    assert LIBRARY_ONLY <= fields, sorted(LIBRARY_ONLY - fields)  # no stale entry
    flags = all_flags()
    unmapped = {f: flag_for(f) for f in sorted(fields - LIBRARY_ONLY) if flag_for(f) not in flags}
    assert not unmapped, unmapped


PLANT_FILE_FAULTS = {  # (the plant's keyword arguments, what the one line says)
    "complex drift": (
        "drift=lambda x, c: jnp.stack([0j * x[0], -x[0] + 0j])",
        "drift returned complex",
    ),
    "complex gain": (
        "drift=lambda x, c: 0.0 * x, input_gain=lambda c: 1 + 1j",
        "input_gain returned complex",
    ),
    "exit in drift": ("drift=lambda x, c: sys.exit(0)", "called sys.exit(0) under jax.jit"),
    "exit in disturbance": (
        "drift=lambda x, c: 0.0 * x, disturbance=lambda t, x, c: sys.exit(3)",
        "called sys.exit(3)",
    ),
}


@pytest.mark.parametrize("fault", sorted(PLANT_FILE_FAULTS))
def test_a_plant_file_whose_functions_misbehave_is_one_line_naming_the_file(
    tmp_path, capsys, fault
):
    """Tracebacks: a complex drift escaped as JAX's own error; a sys.exit() in a plant's
    function ended the command with status 0 and no output."""
    from fxt_jax.plants import registry

    code, needle = PLANT_FILE_FAULTS[fault]
    f = tmp_path / "faulty.py"
    name = f"faulty-{tmp_path.name}"
    f.write_text(
        "import sys\nimport jax.numpy as jnp\nfrom fxt_jax import Plant\n"
        f"P = Plant(name={name!r}, n=2, constants={{}}, {code})\n"
    )
    saved = dict(registry.PLANTS)
    try:
        rc, _, err = call(
            ["simulate", "--preset", "paper-case1", "--plant-file", str(f), "--set"]
            + [f"plant={name}", "--t1", "0.1", "--out", str(tmp_path / "o")],
            capsys,
        )
    finally:
        registry.PLANTS.clear()
        registry.PLANTS.update(saved)
    assert rc == 2 and err.count("\n") == 1 and needle in err, err
    assert f"--plant-file {f}: plant {name!r}" in err and not (tmp_path / "o").exists()


def _rewritten(path, meta=None, leaf=None):
    """The checkpoint at ``path`` rewritten with ``meta`` (a function of its meta record)
    and ``leaf`` (of its first array) applied."""
    with np.load(path) as data:
        arrays = {k: np.asarray(data[k]) for k in data.files}
    record = json.loads(str(arrays.pop("meta")))
    record = meta(record) if meta else record
    if leaf:
        arrays["leaf_0"] = leaf(arrays["leaf_0"])
    np.savez(path, meta=np.array(json.dumps(record)), **arrays)


CHECKPOINT_EDITS = {  # (edit of the meta record, of the first array; what the line says)
    "meta an array": (lambda m: [m], None, "is not a tuner checkpoint: expected an object"),
    "no fingerprint": (
        lambda m: {k: v for k, v in m.items() if k != "fingerprint"},
        None,
        "fingerprint: missing",
    ),
    "step a string": (lambda m: m | {"step": "1"}, None, "step: expected an integer, got a"),
    "history short": (lambda m: m | {"history": []}, None, "history: must hold one record"),
    "best_loss null": (lambda m: m | {"best_loss": None}, None, "best_loss: expected a finite"),
    "stale huge": (lambda m: m | {"stale": 10**30}, None, "stale: expected an integer"),
    "stale beyond": (lambda m: m | {"stale": 7}, None, "stale: must be in [0, 1]"),
    "a NaN array": (None, lambda a: np.full_like(a, np.nan), "holds values that are not finite"),
    "a text array": (None, lambda a: np.array(["x"]), "other shapes"),
}


@pytest.mark.parametrize("edit", sorted(CHECKPOINT_EDITS))
def test_an_edited_checkpoint_is_refused_naming_the_file_and_the_field(tmp_path, edit):
    """One schema for every file read back: a checkpoint's meta record and arrays are
    checked field by field (a list, a string step, a NaN array raised AttributeError,
    TypeError or ran on), and the refusal names --resume, the file and the field."""
    import jax.numpy as jnp

    from fxt_jax.cli.flags import flag_message
    from fxt_jax.errors import InputError
    from tuning import checkpoint

    path = str(tmp_path / "t.json.ckpt.npz")
    z, opt = {"psi": jnp.zeros(())}, {"m": jnp.zeros(())}
    stamp = {"start": {"psi": 0.0625}, "config": {"lr": 0.05}}
    checkpoint.save(path, stamp, 1, z, opt, [{"step": 0}], {"loss": 1.0, "step": 0, "z": z}, 0)
    meta, leaf, needle = CHECKPOINT_EDITS[edit]
    _rewritten(path, meta, leaf)
    with pytest.raises(InputError) as exc:
        checkpoint.load(path, stamp, z, opt)
    line = flag_message(exc.value)
    assert line.startswith(f"--resume {path}: ") and needle in line, line


def test_an_edited_stage_file_means_the_stage_runs_again(tmp_path):
    """A finished curriculum stage's file is a cache: edited, it is not read (it raised
    AttributeError for a list, ParamError for a set that is no longer valid)."""
    from fxt_jax.io.files import to_json
    from tuning.curriculum import _saved

    stamp = {"start": {"psi": 0.0625}}
    good = {
        "fingerprint": stamp,
        "params": presets.as_dict("paper-case1"),
        "summary": {"accepted": True},
        "next_horizon": 4.0,
        "grows": True,
    }
    path = tmp_path / "t.json.ckpt.npz.stage1.json"
    path.write_text(to_json(good))
    assert _saved(str(path), stamp)["start"].plant == "one-link-arm"
    for edited in (
        [good],
        good | {"params": {**good["params"], "psi": -1}},
        good | {"summary": {}},
        good | {"grows": "yes"},
    ):
        path.write_text(json.dumps(edited))
        assert _saved(str(path), stamp) is None, edited
    path.write_bytes(b"\x00\xff" * 10)
    assert _saved(str(path), stamp) is None


def _npy(array) -> bytes:
    import io

    buf = io.BytesIO()
    np.save(buf, array)
    return buf.getvalue()


_SET = presets.as_dict("paper-case1")
READ_BACK = {  # (flag, file name, its bytes, what the one line says)
    "set: provenance a number": (
        "--params",
        "p.json",
        json.dumps(_SET | {"provenance": 3}).encode(),
        "p.json: provenance: expected an object, got 3",
    ),
    "set: name an object": (
        "--params",
        "p.json",
        json.dumps(_SET | {"name": {"a": 1}}).encode(),
        "p.json: name: expected a string, got an object",
    ),
    "scenario: name a number": ("--scenario", "s.json", b'{"name": 3}', 'key "name" = 3'),
    "scenario: the key empty": ("--scenario", "s.json", b'{"": 1}', 's.json: key "" = 1: not a'),
    "scenario: over 1 MiB": ("--scenario", "s.json", b" " * 2**20 + b"{}", "larger than 1 MiB"),
    "x0: complex": ("--x0-file", "x.npy", _npy(np.ones((1, 2)) * 1j), "holds complex values"),
    "x0: true/false": ("--x0-file", "x.npy", _npy(np.ones((1, 2), bool)), "holds true/false"),
    "x0: text named .npy": ("--x0-file", "x.npy", b"1,2\n", "not a .npy array of numbers"),
}


@pytest.mark.parametrize("case", sorted(READ_BACK))
def test_an_edited_file_the_tool_reads_is_one_line_naming_the_file_and_the_field(
    tmp_path, capsys, case
):
    """One schema for every file read back: a set's provenance or name of another kind, a
    scenario's name, a key "" (shown as if it were the file), a scenario beyond 1 MiB (cut
    there and misread), a .npy of complex or true/false values (run, imaginary part
    dropped)."""
    flag, name, data, needle = READ_BACK[case]
    f = tmp_path / name
    f.write_bytes(data)
    source = [flag, str(f)] if flag == "--params" else ["--preset", "paper-case1", flag, str(f)]
    command = "montecarlo" if flag == "--x0-file" else "simulate"
    rc, _, err = call([command, *source, "--t1", "0.1", "--out", str(tmp_path / "o")], capsys)
    assert rc == 2 and err.count("\n") == 1 and needle in err and str(f) in err, err
    assert not (tmp_path / "o").exists()


# --- docs quote their sources --------------------------------------------------------------------

_MC = "benchmarks/results/montecarlo_1e5_box3_float64_summary.json"
_TUNED = "fxt_jax/params/data/tuned-case1.json"
_DEFAULT = "fxt_jax/params/data/tuned-default.json"
_DEFAULT_RA_NAME = "tuned-default-robust-arm"
_DEFAULT_RA = f"fxt_jax/params/data/{_DEFAULT_RA_NAME}.json"
_VERIFY = "benchmarks/results/bench_verify_independent.json"
_BASELINES = "benchmarks/results/bench_baselines.json"
# rows of the side-by-side benchmark (benchmarks/baselines.py's CONTROLLERS)
_RA_DEFAULT = "fixed-time, default tune under robust-arm"
_NOMINAL_DEFAULT = "fixed-time, default tune"
_PID_RA = "PID, tuned under robust-arm"
_STA_RA = "super-twisting, tuned under robust-arm"
_FRONT = "benchmarks/results/tuned_front.csv"
_TUNE_WALL = "benchmarks/results/bench_tune_wall.json"


def _row(controller: str, condition: str, key: str) -> tuple:
    """The path of ``key`` in bench_baselines.json's row of ``controller`` under ``condition``."""
    return ("rows", {"controller": controller, "condition": condition}, key)


# (markdown file, the text quoted with {} for each number, [(source, path in it, format)])
QUOTES = [
    (
        "README.md",
        "**`fxt tune --scenario robust-arm`, nothing else, settles {} / 400 held-out robust-arm "
        "draws, worst {} s, p95 {} s** (3.5 minutes on 2 cores, 1.5 on a faster host; the shipped "
        "preset `tuned-default-robust-arm`), and {} / 64 states and draws of an unseen seed in the "
        "independent numpy/scipy loops of tests/ (worst {} s, p95 {} s; nominal plant under the "
        "same limit, period and noise, worst {} s;",
        [
            (_DEFAULT_RA, ("provenance", "holdout_after_scenario", "settled"), "d"),
            (_DEFAULT_RA, ("provenance", "holdout_after_scenario", "worst_settling_time"), ".2f"),
            (_DEFAULT_RA, ("provenance", "holdout_after_scenario", "p95_settling_time"), ".2f"),
            (_VERIFY, ("results", _DEFAULT_RA_NAME, "scenario", "settled"), "d"),
            (_VERIFY, ("results", _DEFAULT_RA_NAME, "scenario", "worst_settling_time"), ".2f"),
            (_VERIFY, ("results", _DEFAULT_RA_NAME, "scenario", "p95_settling_time"), ".2f"),
            (_VERIFY, ("results", _DEFAULT_RA_NAME, "nominal", "worst_settling_time"), ".2f"),
        ],
    ),
    (
        "README.md",
        "**`fxt tune` settles {} / 400 held-out states of [-3, 3]^2, worst {} s**, median "
        "effort {} (the shipped preset `tuned-default`), where the paper's gains",
        [
            (_DEFAULT, ("provenance", "holdout_after", "settled"), "d"),
            (_DEFAULT, ("provenance", "holdout_after", "worst_settling_time"), ".2f"),
            (_DEFAULT, ("provenance", "holdout_after", "median_effort"), ".1f"),
        ],
    ),
    (
        "README.md",
        "{} on 10^5 states of the box",
        [(_MC, ("fixed-time", "verdict", "failure_radius"), ".2f")],
    ),
    (
        "README.md",
        "settle {} / 400 (it checks both on its 400 held-out states over 10 s); the shipped "
        "preset `tuned-case1`, tuned by gradient descent alone, settles {} / 400, worst {} s, "
        "median effort {}.",
        [
            (_TUNED, ("provenance", "holdout_before", "settled"), "d"),
            (_TUNED, ("provenance", "holdout_after", "settled"), "d"),
            (_TUNED, ("provenance", "holdout_after", "worst_settling_time"), ".2f"),
            (_TUNED, ("provenance", "holdout_after", "median_effort"), ".1f"),
        ],
    ),
    (
        "README.md",
        "400 / 400 draws with worst {} s, p95 {} s (super-twisting {} / 400, {} s, p95 {} s; PID "
        "{} / 400, {} s, p95 {} s; ADRC {} / 400), and the same set is the fastest nominally "
        "({} s; PID {} s) at a higher median effort ({} against PID's {}).",
        [
            (_BASELINES, _row(_RA_DEFAULT, "robust-arm", "worst_settling_time"), ".2f"),
            (_BASELINES, _row(_RA_DEFAULT, "robust-arm", "p95_settling_time"), ".2f"),
            (_BASELINES, _row(_STA_RA, "robust-arm", "settled"), "d"),
            (_BASELINES, _row(_STA_RA, "robust-arm", "worst_settling_time"), ".2f"),
            (_BASELINES, _row(_STA_RA, "robust-arm", "p95_settling_time"), ".2f"),
            (_BASELINES, _row(_PID_RA, "robust-arm", "settled"), "d"),
            (_BASELINES, _row(_PID_RA, "robust-arm", "worst_settling_time"), ".2f"),
            (_BASELINES, _row(_PID_RA, "robust-arm", "p95_settling_time"), ".2f"),
            (_BASELINES, _row("ADRC, tuned under robust-arm", "robust-arm", "settled"), "d"),
            (_BASELINES, _row(_RA_DEFAULT, "nominal", "worst_settling_time"), ".2f"),
            (_BASELINES, _row("PID, tuned", "nominal", "worst_settling_time"), ".2f"),
            (_BASELINES, _row(_RA_DEFAULT, "nominal", "median_effort"), ".0f"),
            (_BASELINES, _row("PID, tuned", "nominal", "median_effort"), ".0f"),
        ],
    ),
    (
        "README.md",
        "nothing else, loses nominally**: worst {} s at median effort {}, slower than every "
        "nominally tuned baseline (PID {} s at {}), and it settles {} / 400 robust-arm draws.",
        [
            (_BASELINES, _row(_NOMINAL_DEFAULT, "nominal", "worst_settling_time"), ".2f"),
            (_BASELINES, _row(_NOMINAL_DEFAULT, "nominal", "median_effort"), ".1f"),
            (_BASELINES, _row("PID, tuned", "nominal", "worst_settling_time"), ".2f"),
            (_BASELINES, _row("PID, tuned", "nominal", "median_effort"), ".0f"),
            (_BASELINES, _row(_NOMINAL_DEFAULT, "robust-arm", "settled"), "d"),
        ],
    ),
    (
        "docs/tuning.md",
        "tuned by gradient descent alone from the paper's gains (400 / 400, worst {} s, median "
        "effort {};",
        [
            (_TUNED, ("provenance", "holdout_after", "worst_settling_time"), ".2f"),
            (_TUNED, ("provenance", "holdout_after", "median_effort"), ".1f"),
        ],
    ),
    (
        "docs/benchmarks.md",
        "**{} s** from a cold start, **{} s** when the compiled programs are cached from an "
        "earlier run; {}/400, worst {} s, median effort {}. Measured on a slow spell",
        [
            (_TUNE_WALL, ("records", 0, "seconds"), ".1f"),
            (_TUNE_WALL, ("records", 1, "seconds"), ".1f"),
            (_TUNE_WALL, ("records", 0, "settled"), "d"),
            (_TUNE_WALL, ("records", 0, "worst_settling_time"), ".3f"),
            (_TUNE_WALL, ("records", 0, "median_effort"), ".1f"),
        ],
    ),
    (
        "docs/findings.md",
        "| `tuned-case1`, the shipped preset (psi {}, ell {}, b {}, delta [{}, {}], k [{}, {}]) | "
        "**{} / 400** | {} | **{} s** | {} s | **{}** |",
        [
            (_TUNED, ("psi",), ".2g"),
            (_TUNED, ("ell",), ".3f"),
            (_TUNED, ("b",), ".3f"),
            (_TUNED, ("delta", 0), ".3f"),
            (_TUNED, ("delta", 1), ".1f"),
            (_TUNED, ("observer_damping", 0), ".2f"),
            (_TUNED, ("observer_damping", 1), ".1f"),
            (_TUNED, ("provenance", "holdout_after", "settled"), "d"),
            (_TUNED, ("provenance", "holdout_after", "diverged"), "d"),
            (_TUNED, ("provenance", "holdout_after", "worst_settling_time"), ".2f"),
            (_TUNED, ("provenance", "holdout_after", "median_settling_time"), ".2f"),
            (_TUNED, ("provenance", "holdout_after", "median_effort"), ".1f"),
        ],
    ),
    *[
        (
            "docs/tuning.md",
            f"| {label} | {{}} s | {{}} |",
            [
                (_FRONT, (weight, "worst_settling_time"), ".2f"),
                (_FRONT, (weight, "median_effort"), ".1f"),
            ],
        )
        for weight, label in (
            ("0.0001", "1e-4"),
            ("0.001", "1e-3 (`tuned-case1`'s)"),
            ("0.01", "1e-2 (the default `auto` on the nominal plant; 6e-3 under ranged draws)"),
        )
    ],
]


def _quoted(root: str, source: str, path: tuple):
    """The value at ``path`` of a result file: JSON keys (a dict picks the first row of a list
    whose fields match it), or for a CSV (first column's value, column name)."""
    full = os.path.join(root, source)
    if source.endswith(".csv"):
        import csv

        with open(full, encoding="utf-8") as fh:
            rows = {r[next(iter(r))]: r for r in csv.DictReader(fh)}
        return float(rows[path[0]][path[1]])
    value = json.loads(open(full, encoding="utf-8").read())
    for key in path:
        if isinstance(key, dict):
            value = next(r for r in value if all(r[k] == v for k, v in key.items()))
        else:
            value = value[key]
    return value


@pytest.mark.parametrize("doc,text,sources", QUOTES, ids=[f"{d}: {t[:40]}" for d, t, _ in QUOTES])
def test_the_docs_quote_their_sources(doc, text, sources):
    """README and docs numbers that come from a result file in the repository say what that
    file says (the README credited fxt tune with the preset's 2.08 s; a sweep row was
    labelled the default)."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    prose = " ".join(open(os.path.join(root, doc), encoding="utf-8").read().split())
    numbers = [format(_quoted(root, src, path), fmt) for src, path, fmt in sources]
    quote = " ".join(text.format(*numbers).split())
    assert quote in prose, f"{doc} should say: {quote}"
