"""The contract with a user who types something wrong: exit 0 or 2, one line, no traceback,
no NaN or Infinity in any JSON written, nothing written on exit 2, nothing lost."""

import json
import os
import signal
import stat
import subprocess
import sys
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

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
    (["simulate", "--preset", "paper-case1", "--t1", "1e9"], "--dt"),
    (["simulate", "--preset", "paper-case1", "--eps", "nan"], "--eps"),
    (["simulate", "--preset", "paper-case1", "--set", "x0=1,,2"], "x0"),
    (["simulate", "--preset", "paper-case1", "--set", "psi=1", "--set", "psi=2"], "twice"),
    (["simulate", "--preset", "paper-case1", "--set", "plant_constants.m=-1"], "m > 0"),
    (["simulate", "--preset", "paper-case1", "--set", "plant_constants.L=0"], "L > 0"),
    (["montecarlo", "--preset", "paper-case1", "--n", "1000000000"], "--n"),
    (["montecarlo", "--preset", "paper-case1", "--grid", "3,100000"], "--n"),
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
    (["bound", "--preset", "paper-case1", "--eta0", "nan"], "--eta0"),
]


@pytest.mark.parametrize("argv,needle", BAD_FLAGS, ids=[" ".join(a[1:]) for a, _ in BAD_FLAGS])
def test_bad_flags_are_refused_up_front_naming_the_flag(tmp_path, capsys, argv, needle):
    out = tmp_path / ("o.json" if argv[0] == "tune" and "--out" not in argv else "o")
    extra = [] if "--out" in argv or argv[0] == "bound" else ["--out", str(out)]
    start = time.perf_counter()
    refused(argv + extra, capsys, tmp_path, needle)
    assert time.perf_counter() - start < 20  # refused before any real work


# --- 4. non-finite results -----------------------------------------------------------------------


@pytest.mark.parametrize("override", ["beta=1e6", "fuzzy.width=1e-200"])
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
    out = tmp_path / "new" / "t.json"
    tiny = ["tune", "--box", "1", "--n", "2", "--steps", "1", "--t1", "0.5", "--holdout-n", "2"]
    tiny += ["--population", "0"]
    rc, _, err = call([*tiny, "--out", str(out)], capsys)
    assert rc == 0, err
    strict_json(out)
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
    max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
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
    max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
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
